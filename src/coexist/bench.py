"""``coexist bench``: timings as min/median/max with the machine they ran on.

Every figure has a dotted name (``model.dynamics_us``); a figure may name a ``reference`` timed in
the same run, and the report prints the ratio. Stages register their benchmarks with
:func:`register`; ``coexist bench [NAME-PREFIX ...]`` runs them.
"""

from __future__ import annotations

import importlib
import json
import os
import platform
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Figure:
    """One timing. ``samples`` are per-call times in ``unit``; ``target`` is the issue's bar."""

    name: str
    unit: str
    samples: np.ndarray
    reference: str | None = None
    target: float | None = None
    note: str = ""

    @property
    def min(self) -> float:
        return float(np.min(self.samples))

    @property
    def median(self) -> float:
        return float(np.median(self.samples))

    @property
    def max(self) -> float:
        return float(np.max(self.samples))


BenchFn = Callable[[], list[Figure]]
_REGISTRY: dict[str, BenchFn] = {}


def register(group: str) -> Callable[[BenchFn], BenchFn]:
    """Decorator: add a benchmark function producing figures under ``group``."""

    def deco(fn: BenchFn) -> BenchFn:
        _REGISTRY[group] = fn
        return fn

    return deco


def time_call(
    fn: Callable[[], object], unit: str = "us", repeat: int = 200, number: int = 0
) -> np.ndarray:
    """Per-call wall time of ``fn`` [``unit``: s, ms or us], ``repeat`` samples.

    Each sample averages ``number`` calls (chosen so a sample lasts >= 0.2 ms when 0).
    """
    scale = {"s": 1.0, "ms": 1e3, "us": 1e6}[unit]
    fn()  # warm up (JIT, caches)
    if number <= 0:
        t0 = time.perf_counter()
        fn()
        one = max(time.perf_counter() - t0, 1e-7)
        number = max(1, int(2e-4 / one))
    out = np.empty(repeat)
    for i in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        out[i] = (time.perf_counter() - t0) / number * scale
    return out


def machine_info() -> dict[str, object]:
    """What the figures ran on."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    info: dict[str, object] = {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "machine": platform.machine(),
        "system": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
    }
    # a GPU machine replaying kernels (coexist.depth.kernel_replay) has neither
    for name in ("pinocchio", "mujoco"):
        try:
            info[name] = importlib.import_module(name).__version__
        except ImportError:
            info[name] = None
    return info


def _load_all() -> None:
    # importing a stage's bench module registers its benchmarks
    import coexist.control.bench  # noqa: F401
    import coexist.depth.bench  # noqa: F401
    import coexist.observer.bench  # noqa: F401
    import coexist.robot.bench  # noqa: F401
    import coexist.sim.bench  # noqa: F401


def groups() -> tuple[str, ...]:
    """The registered benchmark groups (``contact``, ``control``, ...): the prefixes to name."""
    _load_all()
    return tuple(sorted(_REGISTRY))


def run(prefixes: Sequence[str] = ()) -> tuple[list[Figure], dict[str, object]]:
    """Run the registered benchmarks whose group or figure names start with a prefix."""
    _load_all()
    figures: list[Figure] = []
    for group, fn in _REGISTRY.items():
        if prefixes and not any(group.startswith(p) or p.startswith(group) for p in prefixes):
            continue
        figures += [
            f
            for f in fn()
            if not prefixes
            or any(f.name.startswith(p) for p in prefixes)
            or any(group.startswith(p) for p in prefixes)
        ]
    return figures, machine_info()


def format_table(figures: Sequence[Figure], machine: dict[str, object]) -> str:
    by_name = {f.name: f for f in figures}
    rows = [f"machine: {machine['cpu']} ({machine['cores']} cores), {machine['system']}"]
    rows.append(
        f"{'figure':34s} {'min':>10s} {'median':>10s} {'max':>10s}  unit  target  vs reference"
    )
    for f in figures:
        ref = ""
        if f.reference and f.reference in by_name:
            ratio = by_name[f.reference].median / f.median
            ref = f"ref/this = {ratio:.2f} ({f.reference})"
        tgt = f"<= {f.target:g}" if f.target is not None else ""
        rows.append(
            f"{f.name:34s} {f.min:10.3f} {f.median:10.3f} {f.max:10.3f}  {f.unit:4s}  "
            f"{tgt:7s} {ref}"
        )
    return "\n".join(rows)


def to_json(figures: Sequence[Figure], machine: dict[str, object]) -> dict[str, object]:
    by_name = {f.name: f for f in figures}
    out: dict[str, object] = {"machine": machine}
    for f in figures:
        entry: dict[str, object] = {
            "min": f.min,
            "median": f.median,
            "max": f.max,
            "unit": f.unit,
            "samples": int(f.samples.size),
            "machine": machine["cpu"],
        }
        if f.target is not None:
            entry["target"] = f.target
        if f.reference and f.reference in by_name:
            entry["reference"] = f.reference
            # > 1: this figure is faster than its reference
            entry["speedup_vs_reference"] = by_name[f.reference].median / f.median
        if f.note:
            entry["note"] = f.note
        out[f.name] = entry
    return out


def write_json(path: str | Path, figures: Sequence[Figure], machine: dict[str, object]) -> None:
    Path(path).write_text(json.dumps(to_json(figures, machine), indent=2))
