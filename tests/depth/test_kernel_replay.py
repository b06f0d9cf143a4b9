"""kernel_replay: a localisation's kernel calls recorded on the NumPy reference and replayed on
another backend, as on a GPU machine that has neither Pinocchio nor MuJoCo."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

import coexist  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
from coexist.depth.backends import get_backend
from coexist.depth.kernel_replay import (
    KERNELS,
    compare,
    load_calls,
    main,
    record_localization,
    recording_backend,
    replay,
    save_calls,
)
from coexist.errors import InputError

_SRC = os.path.join(os.path.dirname(__file__), "..", "..", "src")


@pytest.fixture(scope="module")
def calls():
    # a small image (no contact survives the filter at this size: the kernels run all the same)
    return record_localization(96, 80, require_contact=False)


def test_a_localisation_calls_every_kernel(calls):
    assert {c.kernel for c in calls} == set(KERNELS)
    # the robot rendered at the frame's configuration for the filter, then at the current one
    assert [c.kernel for c in calls] == ["render", "robot_filter", "render", "distances"]
    assert calls[0].result[0].shape == (80, 96)


def test_replays_agree_with_the_reference(calls):
    pytest.importorskip("numba")
    for backend in ("numpy", "numba"):
        rows = replay(calls, backend, repeat=2)
        assert [r.kernel for r in rows] == [c.kernel for c in calls]
        assert all(r.ok for r in rows), [(r.kernel, r.error) for r in rows]
        assert all(r.ms.shape == (2,) and np.all(r.ms > 0) for r in rows)


def test_compare_finds_wrong_results(calls):
    render, filt, _, dist = calls
    d, ids = render.result
    assert compare("render", render.result, (d.copy(), ids.copy()))[0]
    worse = d.copy()
    worse[np.isfinite(worse)] += 1e-4
    assert not compare("render", render.result, (worse, ids))[0]
    lost = d.copy()
    lost[np.isfinite(lost).nonzero()[0][0], np.isfinite(lost).nonzero()[1][0]] = np.inf
    assert "finite in one result only" in compare("render", render.result, (lost, ids))[1]
    labels = filt.result[1].copy()
    labels[0, 0] += 1
    assert not compare("robot_filter", filt.result, (filt.result[0], labels))[0]
    near = np.full((4, 5), np.inf, np.float32)  # (no obstacle near the robot in this scene)
    near[1:3, 1:4] = 0.05
    nearest = np.zeros((4, 5), np.int64)
    assert compare("distances", (near, nearest), (near + 1e-7, nearest))[0]
    assert not compare("distances", (near, nearest), (near + 1e-3, nearest))[0]
    assert "shapes" in compare("distances", dist.result, (near, dist.result[1]))[1]


def test_save_and_load(calls, tmp_path):
    path = tmp_path / "k.npz"
    save_calls(path, calls, {"width": 96, "height": 80})
    back, meta = load_calls(path)
    assert meta == {"width": 96, "height": 80}
    assert len(back) == len(calls)
    for a, b in zip(calls, back, strict=True):
        assert a.kernel == b.kernel and len(a.args) == len(b.args)
        for x, y in zip(a.args, b.args, strict=True):
            assert np.array_equal(np.asarray(x), np.asarray(y))
        for u, v in zip(a.result, b.result, strict=True):
            assert np.array_equal(u, v, equal_nan=True)


def test_bad_input(tmp_path):
    with pytest.raises(InputError, match="export"):
        load_calls(tmp_path / "none.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InputError, match="no recorded kernel calls"):
        load_calls(tmp_path / "other.npz")
    with pytest.raises(InputError, match="no kernels_"):
        main(["check", str(tmp_path)])
    with pytest.raises(SystemExit):
        main(["export", str(tmp_path), "--sizes", "512-424"])
    rec = recording_backend(get_backend("numpy"), [])
    with pytest.raises(InputError, match="positional"):
        rec.render(np.zeros((0, 3)), found=[])


def test_the_check_runs_without_pinocchio_or_mujoco(tmp_path):
    # what a GPU machine has: numpy and numba, the package's source, the recorded calls
    pytest.importorskip("numba")
    assert main(["export", str(tmp_path), "--sizes", "512x424"]) == 0
    report = tmp_path / "report.json"
    code = (
        "import sys, runpy; sys.modules['pinocchio'] = None; sys.modules['mujoco'] = None; "
        f"sys.argv = ['kr', 'check', {str(tmp_path)!r}, '--backends', 'numba', '--repeat', '2', "
        f"'--json', {str(report)!r}]; "
        "runpy.run_module('coexist.depth.kernel_replay', run_name='__main__')"
    )
    env = dict(os.environ, PYTHONPATH=os.path.abspath(_SRC))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "every result agrees with the reference" in out.stdout
    r = json.loads(report.read_text())
    rows = r["sizes"]["512x424"]["numba"]["calls"]
    assert [x["kernel"] for x in rows] == ["render", "robot_filter", "render", "distances"]
    assert all(x["ok"] for x in rows)
    assert r["machine"]["cores"] == os.cpu_count()
