"""The exceptions of coexist: one base class, one subclass per kind of mistake.

Every exception the library raises on purpose is a :class:`CoexistError`, so a caller can catch
them all at once; each message says what was wrong and how to fix it.
"""

from __future__ import annotations

from collections.abc import Iterable


class CoexistError(Exception):
    """Base class of every error raised by coexist."""


class InputError(CoexistError, ValueError):
    """An argument has the wrong shape, dtype or a non-finite value."""


class UnknownNameError(CoexistError, KeyError):
    """A link, joint, robot, backend or scenario name that does not exist.

    Attributes:
        kind: what was looked up (``"link"``, ``"robot"``, ...).
        name: the name asked for.
        available: the valid names.
    """

    def __init__(self, kind: str, name: str, available: Iterable[str]) -> None:
        self.kind = kind
        self.name = name
        self.available = tuple(available)
        super().__init__(
            f"unknown {kind} {name!r}; available {kind}s: {', '.join(self.available) or '(none)'}"
        )

    def __str__(self) -> str:  # KeyError would quote the whole message
        return str(self.args[0])


class DescriptionError(CoexistError):
    """A robot description (URDF/MJCF) that cannot be used: missing file, mesh, bad joint."""


class MeshError(DescriptionError):
    """A mesh file that is missing, unreadable, open or wrongly oriented."""


class LogError(CoexistError):
    """A recorded joint log that is missing, malformed or lacks a required signal."""


class ConfigError(CoexistError):
    """A configuration or scenario value that is invalid; the message names the key."""


class SimulationError(CoexistError):
    """The simulated world cannot be built or has diverged."""


class RenderError(CoexistError):
    """No OpenGL backend for offscreen rendering, or a rendering failure."""


class BackendError(CoexistError):
    """A requested compute backend is not installed; the message names the extra to install."""


class StaleDataError(CoexistError):
    """Data asked for at a time the buffer no longer (or does not yet) hold, e.g. a depth frame
    older than the joint history; the message gives the time asked for and the span held."""
