"""The runner builds every compiled kernel before its timed loop: a real-time loop must not stop
for numba's first build (tens of seconds after installing), and ``timing.realtime_factor``
measures the system, not the compiler. Checked in a fresh process, where no other test has
compiled anything: the kernels' signatures when the loop starts are all it ever uses."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

pytest.importorskip("numba")

SCRIPT = r"""
import gc, json
import numpy as np
from numba.core.registry import CPUDispatcher
import coexist.experiments.runner as R
from coexist.sim.scenario import load_scenario

def signatures():
    out = {}
    for d in gc.get_objects():
        if isinstance(d, CPUDispatcher) and d.py_func.__module__.startswith("coexist"):
            key = d.py_func.__module__ + "." + d.py_func.__qualname__
            out[key] = sorted(str(s) for s in d.signatures)
    return out

at_start = {}

class Progress(R.Progress):  # made right before the timed loop starts
    def __init__(self, *args, **kwargs):
        at_start.update(signatures())
        super().__init__(*args, **kwargs)

R.Progress = Progress
res = R.run_scenario(load_scenario("paper"), duration=3.5, progress=False)
print(json.dumps({
    "at_start": at_start,
    "at_end": signatures(),
    "localized": int(np.count_nonzero(res.log["link_est"] != "")),
    "warm_up_s": res.warm_up_s,
}))
"""


def test_no_kernel_is_compiled_inside_the_timed_loop() -> None:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-3000:]
    got = json.loads(out.stdout.strip().splitlines()[-1])
    # the run reached the first touch (2.99 s): localisation and refinement ran in the loop
    assert got["localized"] > 50
    used = {k: v for k, v in got["at_end"].items() if v}
    # the stages' kernels: render, noise, filter, distances, regions, surface point, refiner
    for name in (
        "coexist.sim._render_kernels.linearize_depth",
        "coexist.sim._noise_kernels.apply_noise",
        "coexist.depth._numba_kernels._rasterize",
        "coexist.depth._numba_kernels._label",
        "coexist.depth._numba_kernels.region_minima",
        "coexist.depth._numba_kernels.closest_on_mesh",
        "coexist.observer._refiner_kernels.search_link",
    ):
        assert name in used, f"{name} not used: {sorted(used)}"
    new = {k: sorted(set(v) - set(got["at_start"].get(k, []))) for k, v in used.items()}
    assert not {k: v for k, v in new.items() if v}, "compiled inside the timed loop"
    assert got["warm_up_s"] > 0
