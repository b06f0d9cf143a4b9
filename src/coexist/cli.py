"""The ``coexist`` command: a thin layer over the library."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from coexist._paths import output_file
from coexist.errors import CoexistError, ConfigError

if TYPE_CHECKING:
    import numpy as np

    from coexist.depth.camera_pose_fit import PoseViews
    from coexist.depth.localizer import ContactPoint
    from coexist.logs import JointLog
    from coexist.robot.identification import Identification
    from coexist.robot.model import RobotModel


def _parse_keys(pairs: Sequence[str]) -> dict[str, str]:
    out = {}
    for p in pairs:
        if "=" not in p:
            raise CoexistError(f"--key takes SIGNAL=NAME (e.g. q=joint_pos), got {p!r}")
        k, v = p.split("=", 1)
        out[k] = v
    return out


def _robot(args: argparse.Namespace, **kwargs: object) -> RobotModel:
    """The ``--robot`` model (a built-in name or a URDF/MJCF path, its ``package://`` meshes
    looked up in the ``--package-dir`` folders); ``kwargs`` go to :class:`RobotModel`."""
    from coexist.robot import load_robot

    return load_robot(args.robot, package_dirs=args.package_dir, **kwargs)


def _identified(
    args: argparse.Namespace, robot: RobotModel
) -> tuple[RobotModel, Identification | None]:
    """``robot`` with the inertial parameters and friction of ``--identified FILE`` (from
    ``coexist identify``), and that fit; ``robot`` itself and None without it."""
    if not getattr(args, "identified", None):
        return robot, None
    from coexist.robot import Identification

    ident = Identification.load(args.identified, robot)
    return ident.apply(robot), ident


def _write_json(path: str | None, payload: dict[str, object]) -> None:
    if path:  # checked, its folder made, by main() before the command ran
        Path(path).write_text(json.dumps(payload, indent=2))


def cmd_check_model(args: argparse.Namespace) -> int:
    from coexist.robot.check import check_model

    robot = _robot(args, friction=None if args.no_friction else "default")
    log = _load_log(args, robot)
    robot, ident = _identified(args, robot)
    if ident is not None:
        from dataclasses import replace

        log = replace(log, tau=log.tau - ident.torque_offset)  # the fit's sensor bias
    res = check_model(robot, log, with_friction=not args.no_friction)
    print(
        f"{log.source}: {log.n_samples} samples, robot {robot.name}, friction "
        f"{'on' if res.friction else 'off'}, accelerations "
        f"{'derived from velocities' if res.ddq_derived else 'from the log'}"
    )
    print(f"{'joint':>14s} {'RMS err [Nm]':>13s} {'RMS meas [Nm]':>14s} {'mean err [Nm]':>14s}")
    for j, name in enumerate(robot.joint_names):
        print(
            f"{name:>14s} {res.rms_nm[j]:13.3f} {res.rms_measured_nm[j]:14.3f} "
            f"{res.mean_error_nm[j]:14.3f}"
        )
    _write_json(args.json, {"robot": robot.name, "log": log.source, **res.as_dict()})
    return 0


def cmd_calibrate(args: argparse.Namespace) -> int:
    from coexist.observer import calibrate

    robot = _robot(args)
    log = _load_log(args, robot)
    robot, _ = _identified(args, robot)
    th = calibrate(robot, log, gains=args.gain, margin=args.margin, floor=args.floor)
    print(
        f"{log.source}: {log.n_samples} contact-free samples, K_I = {args.gain} 1/s, "
        f"r_low = {args.margin} x max|r - mean| + {args.floor} Nm"
    )
    print(
        f"{'joint':>14s} {'r_low [Nm]':>11s} {'max|r| [Nm]':>12s} {'std r [Nm]':>11s} "
        f"{'offset [Nm]':>12s}"
    )
    for j, name in enumerate(robot.joint_names):
        print(
            f"{name:>14s} {th.r_low[j]:11.3f} {th.residual_max[j]:12.3f} "
            f"{th.residual_std[j]:11.3f} {th.torque_offset[j]:12.3f}"
        )
    if args.json:
        th.save(args.json)
    return 0


def cmd_identify(args: argparse.Namespace) -> int:
    from coexist.robot import identify_inertial_parameters

    robot = _robot(args)
    log = _load_log(args, robot)
    ident = identify_inertial_parameters(
        robot,
        log.q,
        log.dq,
        log.ddq,
        log.tau,
        prior_rel=args.prior,
        fit_friction=not args.no_friction_fit,
        every=args.every,
    )
    print(
        f"{log.source}: {ident.samples} contact-free samples (every {args.every}), prior "
        f"{args.prior:g} of each parameter, fitted in {ident.seconds:.2f} s"
    )
    print(
        f"{'joint':>14s} {'RMS model [Nm]':>15s} {'RMS fit [Nm]':>13s} {'offset [Nm]':>12s} "
        f"{'viscous [Nm s]':>15s} {'Coulomb [Nm]':>13s}"
    )
    fr = ident.friction
    for j, name in enumerate(robot.joint_names):
        visc = f"{fr.viscous[j]:15.3f}" if fr is not None else f"{'-':>15s}"
        coul = f"{fr.coulomb[j]:13.3f}" if fr is not None else f"{'-':>13s}"
        print(
            f"{name:>14s} {ident.rms_before_nm[j]:15.3f} {ident.rms_after_nm[j]:13.3f} "
            f"{ident.torque_offset[j]:12.3f} {visc} {coul}"
        )
    if args.json:
        ident.save(args.json, robot=robot.name, source=log.source)
    return 0


def cmd_detect(args: argparse.Namespace) -> int:
    from coexist.observer import (
        CollisionDetector,
        InertiaErrorBound,
        MomentumObserver,
        Thresholds,
        detect_events,
    )

    robot = _robot(args)
    th = Thresholds.load(args.thresholds, n_joints=robot.n, robot=robot.name)
    log = _load_log(args, robot)
    robot, _ = _identified(args, robot)
    obs = MomentumObserver(robot, th.gains, torque_offset=th.torque_offset)
    r = obs.run(log.t, log.q, log.dq, log.tau)
    t = log.t - log.t[0]
    extra = None
    if args.inertia_uncertainty:
        bound = InertiaErrorBound(robot, args.inertia_uncertainty, th.gains)
        extra = bound.run(log.t, log.q, log.dq)
    events = detect_events(t, r, CollisionDetector(th.r_low), extra)
    print(f"{log.source}: {len(events)} contact event(s) in {t[-1]:.2f} s")
    for e in events:
        print(f"  {e.start:9.3f} s .. {e.end:9.3f} s")
    _write_json(
        args.json,
        {
            "log": log.source,
            "robot": robot.name,
            "thresholds": str(args.thresholds),
            "inertia_uncertainty": args.inertia_uncertainty,
            "count": len(events),
            "time_origin_s": float(log.t[0]),
            "events": [{"start": e.start, "end": e.end} for e in events],
        },
    )
    return 0


def cmd_bench(args: argparse.Namespace) -> int:
    from coexist import bench

    figures, machine = bench.run(args.names)
    if not figures:
        print(
            f"no benchmark matches {args.names}; groups: {', '.join(bench.groups())} (a "
            "group or the start of a figure's name, e.g. contact.frame_ms)",
            file=sys.stderr,
        )
        return 2
    print(bench.format_table(figures, machine))
    if args.json:
        bench.write_json(args.json, figures, machine)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from coexist.sim.demo import run_demo

    out = run_demo(
        Path(args.out), robot=args.robot, duration_s=args.duration, package_dirs=args.package_dir
    )
    print(f"wrote {', '.join(str(p) for p in out)}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from coexist.experiments.run import run

    progress = True if args.progress else None  # else: shown on a terminal only
    if args.seeds is not None:
        return _run_seeds(args, progress)
    metrics = run(
        args.scenario, args.out, seed=args.seed, duration=args.duration, progress=progress
    )
    keys = [k for k in metrics if "." in k]
    for k in keys:
        v = metrics[k]
        if isinstance(v, dict):  # e.g. per link
            v = " ".join(f"{name}={x:.4g}" for name, x in v.items())
        print(f"{k:32s} {v:.4g}" if isinstance(v, float) else f"{k:32s} {v}")
    print("states: " + " -> ".join(f"{s['state']}@{s['t']:.2f}s" for s in metrics["states"]))
    _print_touches(metrics.get("touches", []))
    print(f"wrote {args.out}/metrics.json, log.npz, fig5.png, snapshots.png")
    if "stopped_at_s" in metrics:
        print(
            f"stopped (Ctrl-C) at t = {metrics['stopped_at_s']:.2f} s: the outputs are of the "
            "part simulated",
            file=sys.stderr,
        )
        return 130  # a shell's code for an interrupted command
    return 0


def _print_touches(touches: list[dict]) -> None:
    """One line per true contact event of a run (``metrics.json``'s ``touches``)."""
    if not touches:
        return

    def num(v: float | None, scale: float, spec: str) -> str:
        return "  n/a" if v is None else format(scale * v, spec)

    print(
        "touches: t [s], main links (ticks), states, true force median [N], localisation "
        "median [cm], camera saw it [%], link right [%], force error median [%] (eq. 5 / at "
        "the true contact / the residual's)"
    )
    for e in touches:
        links = ",".join(f"{k}:{v}" for k, v in e["links"].items()) or "-"
        pct = [
            num(e[k], 100, "5.1f")
            for k in (
                "localization.camera_fraction",
                "localization.link_accuracy",
                "force.rel_error_median",
                "force.rel_error_eq5_median",
                "force.rel_error_true_point_median",
                "force.residual_rel_error_median",
            )
        ]
        print(
            f"  {e['t_start_s']:7.2f}-{e['t_end_s']:7.2f}  {links:28s} "
            f"{'>'.join(e['states']):20s} {num(e['force_n_median'], 1, '5.1f')}  "
            f"{num(e['localization.error_m_median'], 100, '5.2f')} {pct[0]} {pct[1]}  "
            f"{pct[2]} ({pct[3]} / {pct[4]} / {pct[5]})" + ("" if e["detected"] else "  missed")
        )


def _run_seeds(args: argparse.Namespace, progress: bool | None) -> int:
    from coexist.experiments.run import SUMMARY_KEYS, parse_seeds, run_seeds

    if args.seed is not None:
        raise ConfigError("give --seed or --seeds, not both")
    summary = run_seeds(
        args.scenario,
        args.out,
        parse_seeds(args.seeds),
        duration=args.duration,
        progress=progress,
    )
    for r in summary["runs"]:
        met = (
            "every bar"
            if r["meets_every_bar"]
            else "misses " + ", ".join(k for k, ok in r["bars_met"].items() if not ok)
        )
        print(f"seed {r['seed']}: {' -> '.join(r['states'])}; {met}")
    width = max(len(k) for k in SUMMARY_KEYS)
    print(f"{'':{width}s} {'min':>9s} {'median':>9s} {'max':>9s}  seeds at the bar")
    for k in SUMMARY_KEYS:
        sp = summary["spread"][k]
        cells = " ".join(
            "      n/a" if sp[x] is None else f"{sp[x]:9.4g}" for x in ("min", "median", "max")
        )
        at = (
            f"  {sp['seeds_meeting_bar']} of {len(summary['runs'])}"
            if "seeds_meeting_bar" in sp
            else ""
        )
        print(f"{k:{width}s} {cells}{at}")
    n = len(summary["runs"])
    print(
        f"{summary['seeds_meeting_every_bar']} of {n} seeds meet every bar; the same state "
        f"sequence in all: {'yes' if summary['same_state_sequence'] else 'no'}"
    )
    print(f"wrote {args.out}/seed_N/ (one run each) and {args.out}/summary.json")
    stopped = any("stopped_at_s" in r for r in summary["runs"])
    return 130 if stopped else 0


def _read_joint_positions(
    args: argparse.Namespace, robot: RobotModel
) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, q)`` of the ``--log`` (within ``robot``'s limits), None without one."""
    from coexist.logs import check_joint_range, load_joint_positions

    if not args.log:
        return None
    t, q = load_joint_positions(args.log, keys=_parse_keys(args.key), n_joints=robot.n)
    check_joint_range(q, robot.q_min, robot.q_max, robot.name, args.log, "sample")
    return t, q


def _read_views(
    args: argparse.Namespace,
    robot: RobotModel,
    names: list[str] | None,
    kind: str | None,
    folder: str,
    joints: tuple[np.ndarray, np.ndarray] | None,
) -> PoseViews:
    """The views of ``folder`` (fit-camera's layout), their joint angles checked; with
    ``joints`` (:func:`_read_joint_positions`), the angles are the log's at each view's time
    (``--times``)."""
    from coexist.depth.camera_pose_fit import load_pose_views
    from coexist.logs import check_joint_range

    views = load_pose_views(
        folder, robot.n, names, kind, args.intrinsics, joints=joints, times=args.times
    )
    # another arm's (or degrees') qpos would only end in "the robot is out of sight"
    check_joint_range(
        views.qs, robot.q_min, robot.q_max, robot.name, folder, "view", labels=views.names
    )
    return views


def _read_pose(file: str, camera_from_base: bool, what: str) -> np.ndarray:
    """The camera-to-world pose of ``file`` (inverted with ``camera_from_base``), checked
    to be a rigid transform."""
    import numpy as np

    from coexist.depth.camera import check_rigid

    path = Path(file)
    if not path.is_file():
        raise CoexistError(f"no {what} file {path} (a 4 x 4 text matrix)")
    pose = check_rigid(np.loadtxt(path), f"{what} in {path}")
    return np.linalg.inv(pose) if camera_from_base else pose


def _floats(a: np.ndarray | Sequence[float]) -> list[float | None]:
    """``a`` flattened, as JSON numbers (None where not finite)."""
    import numpy as np

    return [None if not np.isfinite(v) else float(v) for v in np.ravel(a)]


def cmd_fit_camera(args: argparse.Namespace) -> int:
    import numpy as np

    from coexist.depth.camera import Camera
    from coexist.depth.camera_pose_fit import fit_camera_pose

    robot = _robot(args)
    frames = args.frames.split(",") if args.frames else None
    views = _read_views(
        args, robot, frames, args.kind, args.folder, _read_joint_positions(args, robot)
    )
    pose = _read_pose(args.pose, args.camera_from_base, "initial pose")
    fit = fit_camera_pose(
        robot,
        views.observations,
        views.qs,
        Camera(views.intrinsics, pose, "camera"),
        depth_tol=args.depth_tol,
    )
    dist, angle = fit.shift_from(pose)
    print(
        f"{args.folder}: {len(views.names)} views, robot {robot.name}; cost "
        f"{fit.initial_cost:.4f} -> {fit.cost:.4f} in {fit.evaluations} evaluations, "
        f"{fit.seconds:.1f} s; moved {dist * 100:.2f} cm, {np.degrees(angle):.2f} deg"
    )
    print(f"{'view':>12s} {'cost':>7s} {'IoU':>6s} {'depth RMS [mm]':>15s}")
    for i, name in enumerate(views.names):
        print(
            f"{name:>12s} {fit.view_costs[i]:7.4f} {fit.iou[i]:6.3f} {fit.depth_rms[i] * 1e3:15.2f}"
        )
    print("camera-to-world pose (OpenCV axes) [m]:")
    print(np.array2string(fit.pose, precision=6, suppress_small=True))

    _write_json(
        args.json,
        {
            "folder": str(args.folder),
            "robot": robot.name,
            "views": list(views.names),
            "pose": fit.pose.tolist(),
            "camera_from_base": np.linalg.inv(fit.pose).tolist(),
            "cost": fit.cost,
            "initial_cost": fit.initial_cost,
            "view_costs": _floats(fit.view_costs),
            "iou": _floats(fit.iou),
            "depth_rms_m": _floats(fit.depth_rms),
            "moved_m": dist,
            "moved_rad": angle,
            "evaluations": fit.evaluations,
            "seconds": fit.seconds,
        },
    )
    return 0


def _point_dict(c: ContactPoint) -> dict[str, object]:
    return {
        "link": c.link,
        "position_m": [float(v) for v in c.position],
        "distance_m": float(c.distance),
        "surface_distance_m": float(c.surface_distance),
        "direct_distance_m": float(c.direct_distance),
        "pixel": [int(c.pixel[0]), int(c.pixel[1])],
        "camera": c.camera,
        "obstacle_position_m": [float(v) for v in c.obstacle_position],
    }


def cmd_localize(args: argparse.Namespace) -> int:
    from coexist.depth.distances import DEFAULT_RHO
    from coexist.depth.localizer import DEFAULT_TIE_PADDING, ContactLocalizer
    from coexist.depth.recorded_views import CameraViews, localize_camera_views, plot_views
    from coexist.depth.virtual import DEFAULT_PADDING

    plot = output_file(args.plot) if args.plot else None  # a bad path said before the work
    robot = _robot(args)
    frames = args.frames.split(",") if args.frames else None
    background = args.background.split(",") if args.background else []
    # the background views are read with the others (one check of names and files)
    names = None if frames is None else list(dict.fromkeys(frames + background))
    if len(args.pose) != len(args.folder):
        raise CoexistError(
            f"{len(args.folder)} folder(s) but {len(args.pose)} --pose: give one per folder, "
            "in the same order"
        )
    if args.times and len(args.folder) > 1:
        raise CoexistError(
            "--times takes one camera's file: with several folders each one's times.txt is read"
        )
    joints = _read_joint_positions(args, robot)  # once for every camera
    cameras: list[CameraViews] = []
    for i, (folder, pose_file) in enumerate(zip(args.folder, args.pose, strict=True)):
        views = _read_views(args, robot, names, "depth", folder, joints)
        pose = _read_pose(pose_file, args.camera_from_base, "camera pose")
        name = Path(folder).resolve().name or f"camera{i}"
        if name in {c.name for c in cameras}:
            name = f"{name}_{i}"
        cameras.append(CameraViews(views, pose, name))
    links = args.links.split(",") if args.links else None
    tie = DEFAULT_TIE_PADDING if args.tie_padding is None else args.tie_padding
    loc = ContactLocalizer(
        robot,
        candidate_links=links,
        padding=DEFAULT_PADDING if args.padding is None else args.padding,
        rho=DEFAULT_RHO if args.rho is None else args.rho,
        tie_padding=None if tie < 0 else tie,
    )
    results = localize_camera_views(loc, cameras, background)
    print(
        f"{', '.join(args.folder)}: {len(results)} frame(s), robot {robot.name}, candidate links "
        f"{', '.join(loc.candidate_links)}"
        + (f", background from {', '.join(background)}" if background else "")
    )
    print(f"{'frame':>12s} {'link':>12s} {'distance [cm]':>14s} {'point [m]':>26s}  status")
    for r in results:
        c = r.result.contact
        if c is None:
            print(f"{r.name:>12s} {'-':>12s} {'-':>14s} {'-':>26s}  {r.result.status}")
            continue
        xyz = " ".join(f"{v:7.3f}" for v in c.position)
        print(f"{r.name:>12s} {c.link:>12s} {c.distance * 100:14.2f} {xyz:>26s}  ok")
    if plot is not None:
        print(f"wrote {plot_views(results, plot)}")
    _write_json(
        args.json,
        {
            "folders": list(args.folder),
            "robot": robot.name,
            "cameras": {c.name: c.pose.tolist() for c in cameras},
            "candidate_links": list(loc.candidate_links),
            "background": background,
            "frames": [
                {
                    "name": r.name,
                    "q_rad": [float(v) for v in r.q],
                    "status": r.result.status,
                    "min_distance_m": _floats([r.result.min_distance])[0],
                    "points": [_point_dict(c) for c in r.result.points],
                    "seconds": r.result.timings.total,
                }
                for r in results
            ],
        },
    )
    return 0


def _robot_arguments(c: argparse.ArgumentParser, default: str | None = None) -> None:
    """``--robot`` and ``--package-dir``, for every command that loads a robot."""
    c.add_argument(
        "--robot",
        required=default is None,
        default=default,
        help="lwr4p, panda, panda_hand or a URDF/MJCF path"
        + (f" (default {default})" if default else ""),
    )
    c.add_argument(
        "--package-dir",
        action="append",
        default=[],
        metavar="DIR",
        help="a folder holding the packages of the URDF's package:// meshes; repeatable",
    )


def _view_arguments(
    c: argparse.ArgumentParser,
    folder_help: str,
    pose_help: str,
    frames_help: str,
    many: bool = False,
) -> None:
    """The arguments of the commands that read a folder of views of the robot: the folder, the
    robot, the camera pose, the frames, the camera matrix file, and a joint log for the views'
    angles (``--log``, ``--times``, ``--key``); ``many``: one folder and one ``--pose`` per
    camera."""
    c.add_argument("folder", nargs="+" if many else None, help=folder_help)
    _robot_arguments(c)
    c.add_argument("--pose", required=True, action="append" if many else "store", help=pose_help)
    c.add_argument(
        "--camera-from-base",
        action="store_true",
        help="the pose file holds the inverse (camera frame from robot base frame)",
    )
    c.add_argument("--frames", help=frames_help)
    c.add_argument("--intrinsics", help="camera matrix file (default FOLDER/K.txt)")
    c.add_argument(
        "--log",
        help="a joint log (.npz/.csv, t and q): each frame's angles at its time, for qpos/",
    )
    c.add_argument("--times", help="with --log: lines '<name> <t [s]>' (default FOLDER/times.txt)")
    c.add_argument(
        "--key",
        action="append",
        default=[],
        metavar="SIGNAL=NAME",
        help="with --log: map a signal (t, q) to the log's key; repeatable",
    )


def _log_arguments(c: argparse.ArgumentParser, json_help: str) -> None:
    """The arguments every command that reads a joint log takes."""
    c.add_argument("log", help=".npz or .csv joint log")
    _robot_arguments(c)
    c.add_argument("--json", help=json_help)
    c.add_argument(
        "--key",
        action="append",
        default=[],
        metavar="SIGNAL=NAME",
        help="map a signal (t, q, dq, ddq, tau) to the log's key; repeatable",
    )


def _identified_argument(c: argparse.ArgumentParser) -> None:
    c.add_argument(
        "--identified",
        metavar="FILE",
        help="use the robot model fitted by coexist identify (its JSON file)",
    )


def _load_log(args: argparse.Namespace, robot: RobotModel) -> JointLog:
    """The log named on the command line, mapped with --key and cut with --samples, its joint
    positions within ``robot``'s limits."""
    from coexist.logs import load_joint_log

    log = load_joint_log(args.log, keys=_parse_keys(args.key), n_joints=robot.n)
    log.check_for(robot)  # detect's thresholds come from a file: checked here too
    if getattr(args, "samples", None):
        a, sep, b = args.samples.partition(":")
        try:
            start, stop = int(a or 0), int(b or log.n_samples)
        except ValueError:
            start = stop = -1
        if not sep or start < 0:
            raise CoexistError(
                f"--samples takes START:STOP, sample indices >= 0 (e.g. 0:2000, or 500: to the "
                f"end), got {args.samples!r}"
            )
        log = log.slice(start, stop)
    return log


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="coexist", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    c = sub.add_parser("check-model", help="inverse dynamics of a recorded motion vs its torques")
    _log_arguments(c, "write the per-joint RMS (key rms_nm) to this file")
    c.add_argument("--no-friction", action="store_true", help="leave the friction model out")
    _identified_argument(c)
    c.set_defaults(fn=cmd_check_model)

    c = sub.add_parser(
        "identify", help="inertial parameters, friction and torque offsets from a contact-free log"
    )
    _log_arguments(c, "write the fit to this file (for --identified of the other commands)")
    c.add_argument("--samples", metavar="START:STOP", help="use only these samples")
    c.add_argument(
        "--prior",
        type=float,
        default=0.1,
        help="the model's expected relative error of each parameter (default 0.1)",
    )
    c.add_argument("--every", type=int, default=2, help="use every N-th sample (default 2)")
    c.add_argument(
        "--no-friction-fit", action="store_true", help="fit no viscous and Coulomb friction"
    )
    c.set_defaults(fn=cmd_identify)

    for name, fn, helptext in (
        ("calibrate", cmd_calibrate, "detection thresholds from a contact-free log"),
        ("detect", cmd_detect, "contact events in a log, with thresholds from calibrate"),
    ):
        c = sub.add_parser(name, help=helptext)
        _log_arguments(c, "write the result to this file")
        c.add_argument("--samples", metavar="START:STOP", help="use only these samples")
        if name == "calibrate":
            c.add_argument("--gain", type=float, default=50.0, help="observer gain K_I [1/s]")
            c.add_argument("--margin", type=float, default=1.5, help="threshold / max residual")
            c.add_argument("--floor", type=float, default=0.05, help="added to thresholds [Nm]")
        else:
            c.add_argument("--thresholds", required=True, help="JSON file from calibrate")
            c.add_argument(
                "--inertia-uncertainty",
                type=float,
                default=0.0,
                metavar="EPS",
                help="raise the thresholds by what an inertia error of relative size EPS "
                "explains while the arm accelerates (0.1: known to 10 %%; 0: off)",
            )
        _identified_argument(c)
        c.set_defaults(fn=fn)

    b = sub.add_parser("bench", help="timings (min/median/max) with the machine recorded")
    b.add_argument("names", nargs="*", help="only figures/groups starting with these")
    b.add_argument("--json", help="write the figures to this file")
    b.set_defaults(fn=cmd_bench)

    r = sub.add_parser("run", help="simulate a scenario: metrics, log, Fig. 5, snapshots")
    r.add_argument("scenario", help="a built-in name (paper, ...) or a TOML file")
    r.add_argument("--out", required=True, help="output folder")
    r.add_argument("--seed", type=int, help="override the scenario's seed")
    r.add_argument(
        "--seeds",
        help="run once per seed ('0-4', '0,3,7') into OUT/seed_N, with OUT/summary.json: the "
        "metrics' min/median/max and the bars met over the seeds",
    )
    r.add_argument("--duration", type=float, help="simulate only this long [s]")
    r.add_argument(
        "--progress",
        action="store_true",
        help="show the progress bar on stderr even when it is not a terminal",
    )
    r.set_defaults(fn=cmd_run)

    f = sub.add_parser(
        "fit-camera", help="the camera's pose from views of the robot (depth images or masks)"
    )
    _view_arguments(
        f,
        "qpos/NAME.txt with mask/NAME.png or depth/NAME.png, K.txt",
        "initial camera-to-world pose, 4 x 4 text",
        "comma-separated names to use (default: all)",
    )
    f.add_argument("--kind", choices=("mask", "depth"), help="default: depth when present")
    f.add_argument("--depth-tol", type=float, default=0.05, help="depth truncation [m]")
    f.add_argument("--json", help="write the fitted pose and figures to this file")
    f.set_defaults(fn=cmd_fit_camera)

    c = sub.add_parser(
        "localize", help="contact points in recorded depth frames of the robot (no simulator)"
    )
    _view_arguments(
        c,
        "qpos/NAME.txt with depth/NAME.png (uint16 mm), K.txt; several folders: one per "
        "camera, frames matched by name, candidates fused",
        "camera-to-world pose, 4 x 4 text (what fit-camera writes); one per folder",
        "comma-separated names to localise (default: all)",
        many=True,
    )
    c.add_argument(
        "--background", help="comma-separated names of frames with no obstacle (walls, table)"
    )
    c.add_argument("--links", help="comma-separated candidate links (default: the robot's)")
    c.add_argument("--padding", type=float, help="link padding [m] (default 0.03)")
    c.add_argument("--rho", type=float, help="surveillance cube's half-side [m] (default 0.1)")
    c.add_argument(
        "--tie-padding",
        type=float,
        help="padding of the tie-break of links tied at the nearest distance [m] (default "
        "0.01; -1: no tie-break, the paper's ranking)",
    )
    c.add_argument("--json", help="write every frame's contact points to this file")
    c.add_argument("--plot", help="draw every frame's obstacles and contact point (PNG)")
    c.set_defaults(fn=cmd_localize)

    d = sub.add_parser("demo", help="a short simulated run in the MuJoCo world, with a picture")
    d.add_argument("--out", default="out/demo", help="output folder")
    _robot_arguments(d, default="lwr4p")
    d.add_argument("--duration", type=float, default=3.0, help="simulated time [s]")
    d.set_defaults(fn=cmd_demo)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if getattr(args, "json", None):  # a bad output path said before the work, not after;
            output_file(args.json)  # every command's --json is written to it as it is
        return int(args.fn(args))
    except CoexistError as exc:
        print(f"coexist {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # (a run stopped in its loop returns its outputs instead)
        print(f"\ncoexist {args.command}: interrupted; nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
