"""Random scenarios in the scenario format, run and scored against the issue's bars.

Each scenario is drawn from its own seed: the camera anywhere around the robot (azimuth
uniform over the full circle, 2.0-2.6 m from the arm, 1.1-1.8 m high), a light push (8-12 N
cap: relax expected) and then a strong one (30-40 N: abort expected), each on a link drawn
from the candidate links that have a body to push (those whose mesh is at least 8 cm long),
at a point drawn on the link's long axis, from a horizontal direction within 35 degrees of
either side of the arm. Nothing here is tuned to the built-in scenarios: it measures how far
the system's settings carry to cells nobody looked at. Each scenario's TOML file is written
beside its outputs (``coexist run DIR/scenario.toml`` replays it).

    python examples/random_scenarios.py --n 12 --out sweep/            # LWR4+
    python examples/random_scenarios.py --n 12 --robot panda --out sweep_panda/
    python examples/random_scenarios.py --n 12 --box --out sweep_box/  # the box pushes hard
    python examples/random_scenarios.py --n 12 --mass-spread 0.05 --identify-s 20 --out sweep_mm/
    python examples/random_scenarios.py --n 12 --mass-spread 0.05 --identify-s 20 \
        --inertia-uncertainty 0.1 --out sweep_mm_iu/

The results of seeds 0-11 (and what falls short of the bars) are in ``docs/scenarios.md``.
"""

# ruff: noqa: I001  (coexist is imported before mujoco: it picks the offscreen GL backend)
from __future__ import annotations

import argparse
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import coexist  # noqa: F401
import numpy as np

from coexist.control import ControllerConfig
from coexist.experiments.metrics import BARS, meets_bar
from coexist.experiments.run import run
from coexist.robot import load_description
from coexist.robot.model import RobotModel
from coexist.sim.scenario import parse_scenario
from coexist.experiments.runner import make_trajectory, start_posture

# the robot, its start posture guess and task, as in the built-in scenarios
ROBOTS: dict[str, dict[str, Any]] = {
    "lwr4p": {
        "robot": {"name": "lwr4p", "q_guess": [0.0, 0.5, -0.6, -1.5, 0.0, 0.9, 0.0]},
        "task": {"type": "hexagon", "center": [-0.55, 0.0, 0.5], "radius": 0.15, "speed": 0.2},
        "target": [-0.3, 0.0, 0.45],
        "observer": {"gain": 50.0, "calibration_s": 6.0, "force_gain": 100.0},
        "controller": {"max_contact_speed": 0.25},
    },
    "panda": {
        "robot": {"name": "panda", "q_guess": [0.0, 0.2, 0.0, -1.9, 0.0, 2.1, 0.8]},
        "task": {"type": "hexagon", "center": [0.5, 0.0, 0.45], "radius": 0.12, "speed": 0.15},
        "target": [0.3, 0.0, 0.45],
        "observer": {"calibration_s": 4.0},
        "controller": {"max_acceleration": [15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0]},
    },
}
# when each push leaves, touches, lets go and is back [s] (calibration runs before t = 0)
PUSH_TIMES = ((0.5, 3.0, 6.0, 7.5), (8.5, 11.0, 13.0, 14.5))
DURATION_S = 17.0


def link_axes(robot: str) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Per candidate link with a body at least 8 cm long: its mesh's centre, long axis (unit)
    and half-length along it, in the link frame [m]."""
    desc = load_description(robot)
    verts: dict[str, list[np.ndarray]] = {}
    for g in desc.geometry:  # every mesh of a link together
        if g.link in desc.contact_links:
            verts.setdefault(g.link, []).append(g.mesh.transformed(g.placement).vertices)
    out = {}
    for link, parts in verts.items():
        v = np.concatenate(parts)
        c = v.mean(axis=0)
        _, _, vt = np.linalg.svd(v - c, full_matrices=False)
        s = (v - c) @ vt[0]
        if s.max() - s.min() >= 0.08:
            out[link] = (c + vt[0] * (s.max() + s.min()) / 2, vt[0], (s.max() - s.min()) / 2)
    return out


def draw_scenario(
    robot: str,
    seed: int,
    force_prior: str | None = None,
    box: bool = False,
    mass_spread: float = 0.0,
    identify_s: float = 0.0,
    inertia_uncertainty: float = 0.0,
) -> dict[str, Any]:
    """The scenario of ``seed`` as the dictionary its TOML file holds (``force_prior``: the
    ``[observer] force_prior`` to set, None: the default; ``box``: the strong push made with
    the paper's box, a 14 cm cube held by a person, instead of a hand; ``mass_spread``: the
    simulated links' masses that much off the model at random, ``identify_s``: the seconds of
    the identification before the calibration, ``[observer] identify_s``;
    ``inertia_uncertainty``: ``[observer] inertia_uncertainty``). The draw itself does not
    depend on the last four: the same seed gives the same camera and pushes."""
    rng = np.random.default_rng(seed)
    base = ROBOTS[robot]
    target = np.array(base["target"])
    az = rng.uniform(0, 2 * math.pi)
    dist, height = rng.uniform(2.0, 2.6), rng.uniform(1.1, 1.8)
    eye = target + [dist * math.cos(az), dist * math.sin(az), 0.0]
    eye[2] = height
    sc: dict[str, Any] = {
        "name": f"random_{robot}_{seed}",
        "description": f"random scenario {seed}: camera at azimuth {math.degrees(az):.0f} deg",
        "duration": DURATION_S,
        "seed": seed,
        "robot": dict(base["robot"]),
        "cameras": [{"name": "kinect", "eye": eye.round(3).tolist(), "target": base["target"]}],
        "task": dict(base["task"]),
        "observer": dict(base["observer"])
        | ({} if force_prior is None else {"force_prior": force_prior})
        | ({"identify_s": identify_s} if identify_s else {})
        | ({"inertia_uncertainty": inertia_uncertainty} if inertia_uncertainty else {}),
        "controller": dict(base["controller"]),
        "pushers": [],
    }
    if mass_spread:
        sc["mass_spread"] = mass_spread
    # the link points where the arm starts: the pushers park 0.8 m back from them
    parsed = parse_scenario({k: v for k, v in sc.items() if k != "pushers"})
    model = RobotModel(load_description(robot))
    q0 = start_posture(parsed, model, make_trajectory(parsed))
    axes = link_axes(robot)
    links = sorted(axes)
    for i, (cap, times) in enumerate(zip(((8.0, 12.0), (30.0, 40.0)), PUSH_TIMES, strict=True)):
        link = links[rng.integers(len(links))]
        centre, axis, half = axes[link]
        point = centre + axis * rng.uniform(-0.6, 0.6) * half
        side = rng.choice([-1.0, 1.0])
        ang = side * math.pi / 2 + rng.uniform(-1, 1) * math.radians(35)
        # the arm's plane turns with joint 1: "either side" is relative to it
        ang += float(q0[0])
        direction = np.array([math.cos(ang), math.sin(ang), 0.0])
        T = model.link_pose(q0, link)
        world_point = T[:3, :3] @ point + T[:3, 3]
        park = world_point - 0.8 * direction
        park[2] = max(park[2], 0.35)
        start, contact, release, end = times
        pusher: dict[str, Any] = {"name": f"hand{i + 1}", "kind": "hand", "shape": "capsule"}
        pusher["size"] = [0.045, 0.12]
        if box and i == 1:  # as `paper`'s box: as compliant as a hand that holds it
            pusher = {"name": "box", "kind": "box", "shape": "box", "size": [0.07, 0.07, 0.07]}
            pusher |= {"compliance": 300.0, "contact_mass": 0.1}
        sc["pushers"].append(
            pusher
            | {
                "axis": direction.round(4).tolist(),
                "park": park.round(3).tolist(),
                "mass": 0.3,
                "stiffness": 400.0,
                "damping": 40.0,
                "pushes": [
                    {
                        "link": link,
                        "point": point.round(4).tolist(),
                        "direction": direction.round(4).tolist(),
                        "start": start,
                        "contact": contact,
                        "release": release,
                        "end": end,
                        "depth": 0.3,
                        "max_force": round(float(rng.uniform(*cap)), 1),
                    }
                ],
            }
        )
    return sc


def to_toml(data: dict[str, Any]) -> str:
    """The scenario dictionary as TOML (tables and arrays of tables of plain values)."""

    def value(v: Any) -> str:
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, list | tuple):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)

    def table(d: dict[str, Any], prefix: str) -> list[str]:
        lines = [f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, dict | list)]
        lines += [f"{k} = {value(v)}" for k, v in d.items() if _plain_list(v)]
        for k, v in d.items():
            if isinstance(v, dict):
                lines += ["", f"[{prefix}{k}]", *table(v, f"{prefix}{k}.")]
            elif isinstance(v, list) and not _plain_list(v):
                for item in v:
                    lines += ["", f"[[{prefix}{k}]]", *table(item, f"{prefix}{k}.")]
        return lines

    return "\n".join(table(data, "")) + "\n"


def _plain_list(v: Any) -> bool:
    return isinstance(v, list) and not any(isinstance(x, dict) for x in v)


def expected_states(metrics: dict[str, Any]) -> tuple[bool, bool]:
    """Whether the arm was in relax during the light push and in abort during the strong one
    (from when each pusher leaves until half a second after it lets go)."""
    changes = [(s["t"], s["state"]) for s in metrics["states"]]

    def during(a: float, b: float) -> set[str]:
        before = [st for t, st in changes if t <= a]
        return set(before[-1:]) | {st for t, st in changes if a < t <= b}

    (s1, _, r1, _), (s2, _, r2, _) = PUSH_TIMES
    return "relax" in during(s1, r1 + 0.5), "abort" in during(s2, r2 + 0.5)


def strong_push_over_f_abort_s(log: Mapping[str, np.ndarray], f_abort: float) -> float:
    """How long the true contact force exceeded ``f_abort`` [N] while the strong push pressed
    (from its start until half a second after it lets go) [s]: a yielding arm can keep a push
    capped at 30-40 N under ``f_abort`` all along, and the abort is then not expected."""
    _, (s2, _, r2, _) = PUSH_TIMES
    t = log["t"]
    over = (np.linalg.norm(log["force_true"], axis=1) > f_abort) & (t >= s2) & (t <= r2 + 0.5)
    return float(np.sum(over)) * (float(t[1] - t[0]) if len(t) > 1 else 0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=12, help="number of scenarios")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--robot", choices=sorted(ROBOTS), default="lwr4p")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument(
        "--force-prior", choices=("none", "normal"), help="[observer] force_prior of every run"
    )
    ap.add_argument("--box", action="store_true", help="the strong push with the paper's box")
    ap.add_argument(
        "--mass-spread",
        type=float,
        default=0.0,
        help="the simulated links' masses this much off the model at random (e.g. 0.05)",
    )
    ap.add_argument(
        "--identify-s",
        type=float,
        default=0.0,
        help="[observer] identify_s: seconds of identification before the calibration",
    )
    ap.add_argument(
        "--inertia-uncertainty",
        type=float,
        default=0.0,
        help="[observer] inertia_uncertainty: the model's inertia error the thresholds allow for",
    )
    args = ap.parse_args()
    rows = []
    for seed in range(args.first_seed, args.first_seed + args.n):
        sc = draw_scenario(
            args.robot,
            seed,
            args.force_prior,
            args.box,
            args.mass_spread,
            args.identify_s,
            args.inertia_uncertainty,
        )
        folder = args.out / sc["name"]
        folder.mkdir(parents=True, exist_ok=True)
        text = to_toml(sc)
        (folder / "scenario.toml").write_text(text)
        m = run(folder / "scenario.toml", folder, progress=False)
        relax, abort = expected_states(m)
        with np.load(folder / "log.npz") as log:
            f_abort = sc.get("controller", {}).get("f_abort", ControllerConfig().f_abort)
            over_s = strong_push_over_f_abort_s(log, f_abort)  # reads only t and the force
        row = {
            "scenario": sc["name"],
            "camera_azimuth_deg": round(_camera_azimuth_deg(sc), 0),
            "pushes": [
                f"{p['pushes'][0]['link']} {p['pushes'][0]['max_force']} N" for p in sc["pushers"]
            ],
            "relax_in_light_push": relax,
            "abort_in_strong_push": abort,
            "strong_push_over_f_abort_s": over_s,
            "false_alarms": m["detection.false_alarms"],
            "missed": m["detection.missed"],
            **{k: m[k] for k in BARS},
            "localization.link_accuracy": m["localization.link_accuracy"],  # every tick
            "realtime_factor": m["timing.realtime_factor"],
        }
        row["meets_bars"] = all(meets_bar(row, k) for k in BARS) and (
            relax and abort and row["false_alarms"] == 0
        )
        rows.append(row)
        print(_line(row), flush=True)
    (args.out / "summary.json").write_text(json.dumps(rows, indent=1))
    ok = sum(r["meets_bars"] for r in rows)
    per_bar = ", ".join(f"{k} {sum(meets_bar(r, k) for r in rows)}" for k in BARS)
    print(
        f"{ok} of {len(rows)} scenarios meet every bar ({per_bar}); summary in "
        f"{args.out / 'summary.json'}"
    )


def _camera_azimuth_deg(sc: dict[str, Any]) -> float:
    """The camera's azimuth round its target [deg] (0: along +x)."""
    eye, target = sc["cameras"][0]["eye"], sc["cameras"][0]["target"]
    return math.degrees(math.atan2(eye[1] - target[1], eye[0] - target[0]))


def _line(r: dict[str, Any]) -> str:
    def f(key: str, scale: float, fmt: str) -> str:
        v = r.get(key)
        return "n/a" if v is None or not math.isfinite(v) else format(v * scale, fmt)

    return (
        f"{r['scenario']:18s} cam {r['camera_azimuth_deg']:5.0f} deg  {', '.join(r['pushes']):32s}"
        f" relax {'y' if r['relax_in_light_push'] else 'n'} abort "
        f"{'y' if r['abort_in_strong_push'] else 'n'} (true force over f_abort "
        f"{r['strong_push_over_f_abort_s']:.2f} s)  fa {r['false_alarms']} missed "
        f"{r['missed']}  loc {f('localization.error_m_median', 100, '5.2f')} cm  link "
        f"{f('localization.link_accuracy_candidates', 100, '5.1f')} % (every tick "
        f"{f('localization.link_accuracy', 100, '5.1f')} %)  force "
        f"{f('force.rel_error_median', 100, '5.1f')} %  relax task "
        f"{f('task.error_m_max_relax', 1e3, '5.2f')} mm  RTF {r['realtime_factor']:.2f}"
        f"  {'MEETS' if r['meets_bars'] else ''}"
    )


if __name__ == "__main__":
    main()
