"""Output folders: made before the work that fills them, so that a bad path fails at once."""

from __future__ import annotations

from pathlib import Path

from coexist.errors import InputError


def output_dir(path: str | Path) -> Path:
    """The folder ``path``, made with its parents if missing.

    Raises:
        InputError: ``path`` is an existing file, or the folder cannot be made (permissions, a
            parent that is a file): said before a run whose results would have nowhere to go.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError(f"output folder {p} is an existing file; give a folder (made if missing)")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"cannot make the output folder {p}: {exc.strerror or exc}") from exc
    return p


def output_file(path: str | Path) -> Path:
    """The file ``path`` to be written, its folder made if missing.

    Raises:
        InputError: ``path`` is an existing folder, or its folder cannot be made.
    """
    p = Path(path)
    if p.is_dir():
        raise InputError(f"output file {p} is an existing folder; give a file name")
    output_dir(p.parent)
    return p


def missing_file(path: Path) -> str:
    """Why ``path``, which ``is_file()`` rejected, is not a readable file: for the messages of
    the loaders (a folder given where a file was meant is the usual slip)."""
    if path.is_dir():
        return "is a folder, not a file"
    if path.exists():
        return "is not a regular file"
    return "does not exist"
