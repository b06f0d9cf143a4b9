"""Press a box (or a hand) on the arm in random configurations and see where the camera alone,
and the camera with the residual, put the contact (issue 4's localisation check).

    python examples/press_trials.py --obstacle box --n 100 --seed 0

Each trial is a real press in the MuJoCo world (a compliant pusher, the observer on noisy
joint sensors, one noisy depth frame): see :mod:`coexist.experiments.press_trials`.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from coexist.experiments.press_trials import OBSTACLES, PressTrial, run_press_trials


def summary(trials: list[PressTrial]) -> dict[str, tuple[float, float, float]]:
    """(median [m], p95 [m], link right [-]) of the camera's point and of the refined one."""
    out = {}
    for name, err, right in (
        ("camera alone", [t.camera_error_m for t in trials], [t.camera_link_right for t in trials]),
        ("with the residual", [t.error_m for t in trials], [t.link_right for t in trials]),
    ):
        e = np.array(err)
        out[name] = (float(np.median(e)), float(np.percentile(e, 95)), float(np.mean(right)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--obstacle", choices=sorted(OBSTACLES), default="box")
    ap.add_argument("--n", type=int, default=100, help="trials")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", default="paper", help="robot, camera and settings from here")
    a = ap.parse_args()
    t0 = time.perf_counter()
    trials = run_press_trials(a.n, a.obstacle, a.scenario, seed=a.seed)
    print(f"{len(trials)} presses of a {a.obstacle} in {time.perf_counter() - t0:.0f} s")
    for name, (med, p95, right) in summary(trials).items():
        print(
            f"{name:>18}: median {med * 100:.2f} cm, p95 {p95 * 100:.2f} cm, "
            f"link right {right * 100:.1f} %"
        )


if __name__ == "__main__":
    main()
