"""One localisation's kernel calls, recorded and replayed on another backend (the GPU check).

The machines lent for GPU figures hold numpy and numba with its CUDA target but neither
Pinocchio nor MuJoCo, and nothing can be installed there beyond what travels with the working
tree (64 MiB; Pinocchio's wheels alone are larger). So the kernels' inputs are recorded here,
where the whole pipeline runs: the bench's localisation (``coexist bench contact``: a noisy
simulated Kinect frame of the LWR4+ with a hand touching link 4, the robot moved since the
frame) on the NumPy reference backend, every ``render``, ``robot_filter`` and ``distances`` call
with its arguments and the reference's results. A replay runs the same calls on another backend,
importing only the kernels, checks each result against the reference with the tolerances of
``tests/depth/test_backends.py``, and times them::

    python -m coexist.depth.kernel_replay export .devkit               # here (full install)
    PYTHONPATH=src python3 -m coexist.depth.kernel_replay check .devkit \\
        --backends cuda numba numpy --json $OUT/kernels.json          # on the device

The replay's kernel time is the GPU share of ``contact.frame_ms``; the rest of a localisation
(the contact point, its surface point and ``J_c``) runs on the CPU in every backend and is timed
by ``coexist bench contact`` (``benchmarks/README.md``).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from coexist.bench import machine_info, time_call
from coexist.depth.backends import Backend, get_backend
from coexist.errors import InputError

#: the kernels a backend provides and a localisation calls
KERNELS = ("render", "robot_filter", "distances")
#: the image sizes of ``coexist bench contact``'s figures [px]
SIZES = ((512, 424), (640, 480), (1280, 720))


class KernelCall(NamedTuple):
    """One recorded call: the kernel's name, its positional arguments, the reference's result."""

    kernel: str
    args: tuple[Any, ...]
    result: tuple[np.ndarray, np.ndarray]


class ReplayedCall(NamedTuple):
    """A recorded call run on a backend.

    Attributes:
        kernel: its name.
        ok: the result agrees with the reference (see :func:`compare`).
        error: the largest difference found [m for depths and distances], and what it is.
        ms: (repeat,) wall time of each run [ms], host arrays in and out (transfers included).
    """

    kernel: str
    ok: bool
    error: str
    ms: np.ndarray  # (repeat,) [ms]


def recording_backend(backend: Backend, calls: list[KernelCall]) -> Backend:
    """``backend`` with each kernel appending its call (copies of the arguments) and result to
    ``calls``. Only the positional arguments are recorded: give it a backend that gets no
    keyword arguments from the pipeline (``numpy``; the ``numba`` renderer's ``found``/``near``
    are its own)."""

    def wrap(name: str, fn: Any) -> Any:
        def call(*args: Any, **kwargs: Any) -> Any:
            if kwargs:
                raise InputError(
                    f"{name} got keyword arguments {sorted(kwargs)}: record the 'numpy' backend, "
                    "which the pipeline calls with positional arguments only"
                )
            out = fn(*args)
            kept = tuple(np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args)
            calls.append(KernelCall(name, kept, (np.array(out[0]), np.array(out[1]))))
            return out

        return call

    return backend._replace(
        render=wrap("render", backend.render),
        robot_filter=wrap("robot_filter", backend.robot_filter),
        distances=wrap("distances", backend.distances),
        render_many=None,
    )


def record_localization(width: int, height: int, require_contact: bool = True) -> list[KernelCall]:
    """The kernel calls of one localisation of ``coexist bench contact``'s scene at
    ``width`` x ``height`` [px], on the NumPy reference (needs the full install).

    Raises:
        InputError: ``require_contact`` and the localisation found no contact (under about
            200 x 170 px the hand is too few pixels to survive the filter's opening).
    """
    from coexist.depth import bench

    world, frames, bgs = bench._scene(width, height)
    calls: list[KernelCall] = []
    loc = bench._localizer(world, bgs, recording_backend(get_backend("numpy"), calls))
    res = loc.localize(bench._Q_NOW, frames[0], q_frames=bench._Q)
    if require_contact and res.contact is None:  # a touch: without one, no benchmark
        raise InputError(f"the bench scene at {width}x{height} gave no contact: {res.status}")
    return calls


def save_calls(path: str | Path, calls: Sequence[KernelCall], meta: dict[str, Any]) -> None:
    """Write ``calls`` and ``meta`` (JSON-able) to the ``.npz`` file ``path``."""
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for i, c in enumerate(calls):
        arrays[f"c{i}_kernel"] = np.array(c.kernel)
        arrays[f"c{i}_nargs"] = np.array(len(c.args))
        for j, a in enumerate(c.args):
            arrays[f"c{i}_a{j}"] = np.asarray(a)
        arrays[f"c{i}_r0"], arrays[f"c{i}_r1"] = c.result
    np.savez_compressed(path, **arrays)  # type: ignore[arg-type]


def load_calls(path: str | Path) -> tuple[list[KernelCall], dict[str, Any]]:
    """The calls and meta of a file :func:`save_calls` wrote.

    Raises:
        InputError: a missing file, or one that holds no recorded calls.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError(
            f"no recorded kernel calls at {p}: write them with `python -m "
            "coexist.depth.kernel_replay export DIR` on a machine with coexist "
            "installed"
        )
    with np.load(p, allow_pickle=False) as z:
        if "meta" not in z.files or "c0_kernel" not in z.files:
            raise InputError(f"{p} holds no recorded kernel calls (keys: {z.files[:5]} ...)")
        meta = json.loads(str(z["meta"]))
        calls = []
        i = 0
        while f"c{i}_kernel" in z.files:
            args = []
            for j in range(int(z[f"c{i}_nargs"])):
                a = z[f"c{i}_a{j}"]
                args.append(a.item() if a.ndim == 0 else a)
            calls.append(
                KernelCall(str(z[f"c{i}_kernel"]), tuple(args), (z[f"c{i}_r0"], z[f"c{i}_r1"]))
            )
            i += 1
    return calls, meta


def compare(
    kernel: str, ref: tuple[np.ndarray, np.ndarray], out: tuple[np.ndarray, np.ndarray]
) -> tuple[bool, str]:
    """Whether a backend's result ``out`` agrees with the reference's ``ref``, as the backends'
    tests require: renders the same pixels, depths within 2e-6 m, under 2 % of the link ids
    differing (faces at equal depth); filters the same labels and depths within 1e-6 m;
    distances within 1e-5 relative + 2e-6 m. Returns (ok, the largest difference)."""
    a0, a1 = np.asarray(ref[0]), np.asarray(ref[1])
    b0, b1 = np.asarray(out[0]), np.asarray(out[1])
    if a0.shape != b0.shape or a1.shape != b1.shape:
        return False, f"shapes {b0.shape}, {b1.shape} against {a0.shape}, {a1.shape}"
    fa, fb = np.isfinite(a0), np.isfinite(b0)
    if not np.array_equal(fa, fb):
        return False, f"{int(np.sum(fa != fb))} pixels finite in one result only"
    d = float(np.max(np.abs(a0[fa].astype(float) - b0[fa]))) if fa.any() else 0.0
    if kernel == "render":
        ids = float(np.mean(a1 != b1))
        return d < 2e-6 and ids < 0.02, f"depth {d:.2e} m, ids differ in {100 * ids:.2f} %"
    if kernel == "robot_filter":
        labels = int(np.sum(a1 != b1))
        return d < 1e-6 and labels == 0, f"depth {d:.2e} m, {labels} labels differ"
    ok = bool(np.allclose(a0[fa], b0[fa], rtol=1e-5, atol=2e-6))
    return ok, f"distance {d:.2e} m"


def replay(
    calls: Sequence[KernelCall], backend: str | Backend, repeat: int = 20
) -> list[ReplayedCall]:
    """Run each call on ``backend``: its first result checked against the reference, then
    ``repeat`` timed runs after an untimed one (:func:`coexist.bench.time_call`)."""
    be = get_backend(backend)
    out = []
    for c in calls:
        fn = getattr(be, c.kernel)
        ok, err = compare(c.kernel, c.result, fn(*c.args))
        ms = time_call(functools.partial(fn, *c.args), "ms", max(int(repeat), 1), 1)
        out.append(ReplayedCall(c.kernel, ok, err, ms))
    return out


def _machine() -> dict[str, Any]:
    """:func:`coexist.bench.machine_info` and the GPU numba's CUDA target sees."""
    info: dict[str, Any] = dict(machine_info())
    try:
        from numba import cuda

        if cuda.is_available():
            info["gpu"] = cuda.get_current_device().name.decode()
    except Exception as exc:  # no CUDA target: the CPU backends alone
        info["gpu"] = f"none ({type(exc).__name__})"
    return info


def _export(folder: Path, sizes: Sequence[tuple[int, int]]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for w, h in sizes:
        calls = record_localization(w, h)
        path = folder / f"kernels_{w}x{h}.npz"
        save_calls(path, calls, {"width": w, "height": h, "scene": "coexist bench contact"})
        print(
            f"wrote {path}: {', '.join(c.kernel for c in calls)} ({path.stat().st_size >> 10} kB)"
        )


def _check(folder: Path, backends: Sequence[str], repeat: int, json_path: Path | None) -> int:
    files = sorted(folder.glob("kernels_*.npz"), key=lambda f: f.stat().st_size)
    if not files:
        raise InputError(f"no kernels_*.npz in {folder}: write them with `export {folder}` first")
    report: dict[str, Any] = {"machine": _machine(), "repeat": repeat, "sizes": {}}
    all_ok = True
    for f in files:
        calls, meta = load_calls(f)
        size = f"{meta['width']}x{meta['height']}"
        per: dict[str, Any] = {}
        for name in backends:
            rows = replay(calls, name, repeat if name != "numpy" else max(1, repeat // 10))
            all_ok &= all(r.ok for r in rows)
            total = float(sum(np.median(r.ms) for r in rows))
            per[name] = {
                "total_ms_median": total,
                "calls": [
                    {
                        "kernel": r.kernel,
                        "ok": r.ok,
                        "error": r.error,
                        "ms": [float(r.ms.min()), float(np.median(r.ms)), float(r.ms.max())],
                    }
                    for r in rows
                ],
            }
            print(
                f"{size} {name:6s} kernels {total:8.3f} ms (sum of medians)  "
                + "  ".join(
                    f"{r.kernel} {np.median(r.ms):.3f}{'' if r.ok else ' WRONG'}" for r in rows
                )
            )
        if "numpy" in per:  # the reference timed in the same run
            for name in per:
                per[name]["ratio_to_numpy"] = per["numpy"]["total_ms_median"] / max(
                    per[name]["total_ms_median"], 1e-9
                )
        report["sizes"][size] = per
    if json_path is not None:
        json_path.write_text(json.dumps(report, indent=1))
        print(f"wrote {json_path}")
    print("every result agrees with the reference" if all_ok else "SOME RESULTS DISAGREE")
    return 0 if all_ok else 1


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m coexist.depth.kernel_replay", description=__doc__.split("\n")[0]
    )
    sub = ap.add_subparsers(dest="cmd", required=True)
    ex = sub.add_parser("export", help="record the bench localisation's kernel calls")
    ex.add_argument("folder", type=Path)
    ex.add_argument(
        "--sizes", nargs="+", default=[f"{w}x{h}" for w, h in SIZES], help="image sizes WxH [px]"
    )
    ck = sub.add_parser("check", help="replay them on backends, check and time")
    ck.add_argument("folder", type=Path)
    ck.add_argument("--backends", nargs="+", default=["cuda", "numba", "numpy"])
    ck.add_argument("--repeat", type=int, default=20)
    ck.add_argument("--json", type=Path, default=None)
    a = ap.parse_args(argv)
    if a.cmd == "export":
        sizes = []
        for s in a.sizes:
            try:
                w, h = (int(v) for v in s.lower().split("x"))
            except ValueError:
                ap.error(f"--sizes: {s!r} is not WxH, e.g. 512x424")
            sizes.append((w, h))
        _export(a.folder, sizes)
        return 0
    if a.repeat < 1:
        ap.error(f"--repeat must be >= 1, got {a.repeat}")
    return _check(a.folder, a.backends, a.repeat, a.json)


if __name__ == "__main__":
    sys.exit(main())
