"""Scenario files (TOML): robot, cameras, task, noise, model mismatch, controller, obstacles.

A scenario says everything a simulated run needs; :func:`load_scenario` validates it and names
the bad key in every error (``pushers[1].pushes[0].link: unknown link 'link9' ...``). The format
is documented in ``docs/scenarios.md`` and by the built-in scenarios in
``coexist/experiments/scenarios/``. All values are SI: [m], [s], [N], [rad].

Pushers (a person's hand and forearm, a box) are compliant: each push moves the pusher's
spring target from a stand-off point through the link point to ``depth`` past it, along
``direction``; the force arises from the contact, capped at ``max_force`` (optionally ramping
to ``max_force_end``). The link point is taken on the moving robot when the push starts.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from coexist.errors import ConfigError, InputError


def _fields(cls: type) -> dict[str, dataclasses.Field[Any]]:
    return {f.name: f for f in dataclasses.fields(cls)}


def _convert(value: Any, tp: Any, where: str) -> Any:
    """Check and convert a TOML value to the annotated type ``tp``."""
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _convert(value, a, where)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError(errors[0] if errors else f"{where}: bad value {value!r}")
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return _build(tp, value, where)  # type: ignore[arg-type]
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}: {value}")
        return tuple(
            _convert(v, a, f"{where}[{i}]")
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{where}: expected a table, got {value!r}")
        return dict(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        if not math.isfinite(value):  # TOML spells nan and inf; no key here means either
            raise ConfigError(f"{where}: must be a finite number, got {value}")
        return float(value)
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true or false, got {value!r}")
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{where}: expected a string, got {value!r}")
        return value
    return value


def _build(cls: type, data: dict[str, Any], where: str) -> Any:
    fields = _fields(cls)
    unknown = [k for k in data if k not in fields]
    if unknown:
        raise ConfigError(
            f"{where + '.' if where else ''}{unknown[0]}: unknown key; valid keys here: "
            f"{', '.join(fields)}"
        )
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for name in fields:
        if name in data:
            kwargs[name] = _convert(
                data[name], hints[name], f"{where + '.' if where else ''}{name}"
            )
    try:
        return cls(**kwargs)
    except TypeError as exc:
        missing = [
            n
            for n, f in fields.items()
            if n not in data
            and f.default is dataclasses.MISSING
            and f.default_factory is dataclasses.MISSING
        ]
        raise ConfigError(
            f"{where or 'scenario'}: missing required key(s) {', '.join(missing)}"
        ) from exc


@dataclass(frozen=True)
class RobotConfig:
    """``[robot]``: which arm and where it starts."""

    name: str = "lwr4p"  # built-in name or URDF path
    q0: tuple[float, ...] | None = None  # start posture [rad]; default: IK to the task start
    q_guess: tuple[float, ...] | None = None  # posture the IK starts from (elbow up, etc.)
    package_dirs: tuple[str, ...] = ()
    contact_links: tuple[str, ...] | None = None  # links reported in contact


@dataclass(frozen=True)
class CameraConfig:
    """``[[cameras]]``: a depth camera looking at the scene."""

    name: str = "kinect"
    preset: str = "kinect_v2"
    eye: tuple[float, float, float] = (2.2, 0.0, 0.9)  # position [m]
    target: tuple[float, float, float] = (-0.2, 0.0, 0.55)  # point looked at [m]
    # the world direction the image's top points towards (not along eye -> target) [-]
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    # the camera-to-world pose (4 rows of 4, OpenCV axes [m]), e.g. from `coexist fit-camera`;
    # when given, eye and target are not used
    pose: tuple[tuple[float, ...], ...] | None = None
    width: int | None = None  # override the preset's resolution [px]
    height: int | None = None
    rate_hz: float = 30.0
    # calibration error: the pose the localisation believes is the true one moved by this,
    # a rotation vector [rad] about the optical centre then a shift [m], in the camera frame
    pose_error: tuple[float, float, float, float, float, float] = (0.0,) * 6
    fit_pose: bool = False  # refine the believed pose from views of the robot before the run
    fit_views: int = 8  # configurations the robot is shown in for the fit


@dataclass(frozen=True)
class TaskConfig:
    """``[task]``: the end-effector path (``hexagon``, ``waypoints``, ``point_to_point``)."""

    type: str = "hexagon"
    center: tuple[float, float, float] = (-0.55, 0.0, 0.5)  # hexagon centre [m]
    radius: float = 0.15  # hexagon circumradius [m]
    speed: float = 0.2  # [m/s]
    points: tuple[tuple[float, float, float], ...] = ()  # waypoints / [start, goal] [m]
    duration: float = 5.0  # point_to_point duration [s]
    closed: bool = False  # waypoints loop


@dataclass(frozen=True)
class NoiseConfig:
    """``[noise]``: sensor noise (joint sensors and depth camera)."""

    q_std: float = 2e-5  # [rad]
    dq_std: float = 1e-3  # [rad/s]
    tau_std: float = 0.05  # [Nm]
    tau_bias: float = 0.0  # [Nm]
    depth: bool = True  # Kinect noise model on the depth frames


@dataclass(frozen=True)
class ObserverConfig:
    """``[observer]``: momentum observer gains and detection thresholds."""

    gain: float = 50.0  # K_I [1/s]
    # beyond the paper: K_I [1/s] of a second observer whose residual gives the force
    # estimate (SPEC eq. 5) at the contact point that the first one's residual and the camera
    # found (None: the first one's); the detection and the point want a residual with little
    # noise, the force a short lag (docs/scenarios.md has the measurements)
    force_gain: float | None = None
    thresholds: tuple[float, ...] | None = None  # r_low [Nm]; None: calibrate first
    calibration_s: float = 6.0  # contact-free run of the task used to calibrate [s]
    margin: float = 2.0  # r_low = margin * max |r| + floor on that run
    floor: float = 0.1  # [Nm]
    # beyond the paper: the force's part eq. 5 cannot observe, from the refined contact point's
    # surface normal ("normal", coexist.observer.complete_along_normal), or left zero ("none":
    # eq. 5, the paper's); docs/scenarios.md has the measurements behind this default
    force_prior: str = "normal"
    # with force_prior "normal": fill in only where the camera saw the touch, a candidate
    # within force_prior_gap [m] of the refined point whose depth-space distance is within it
    # too (0: everywhere); a normal at a point the camera did not see is a guess
    force_prior_gap: float = 0.03
    # beyond the paper: before the calibration, move the arm contact-free through an
    # excitation about the start posture for identify_s [s] (0: off) and fit the observer's
    # model to it (coexist.robot.identification: inertial parameters towards the model's,
    # with a relative spread identify_prior, friction and torque offsets); the joints swing
    # up to identify_amplitude [rad] (docs/scenarios.md has the measurements under
    # mass_spread)
    identify_s: float = 0.0
    identify_amplitude: float = 0.3
    identify_prior: float = 0.1
    # beyond the paper: the relative size of the observer model's inertia error (0: the
    # paper's fixed thresholds); the detector's thresholds grow by the residual that error can
    # explain while the arm accelerates (coexist.observer.InertiaErrorBound)
    inertia_uncertainty: float = 0.0


@dataclass(frozen=True)
class LocalizationConfig:
    """``[localization]``: depth-space contact localisation."""

    rate_hz: float = 200.0  # contact point estimation rate (paper: about 170 Hz)
    # when the contact point is estimated: "contact" while the residual detects a contact (all
    # that the controller and the force estimate use), "always" at every tick of rate_hz (also
    # the robot-obstacle distance before a touch; about twice the main loop's vision cost)
    when: str = "contact"
    rho: float = 0.10  # surveillance cube half-size [m]
    padding: float = 0.03  # enlargement of the virtual robot [m]
    cell: float = 0.02  # vertex-clustering cell of the rendered padded meshes [m] (0: full)
    backend: str = "auto"
    # the contact point estimation on a thread of its own beside the control loop, one
    # control period behind it (coexist.experiments.contact_worker); false: in the control
    # loop's thread, with the same latency and the same results, only slower
    threaded: bool = True
    background: bool = True  # model the empty scene so table/walls are not obstacles
    # the camera's own tie-break of candidates of two links at the nearest distance (filtered
    # again with the robot padded by tie_padding [m]; ContactLocalizer); off in runs by
    # default: the residual ranks the candidates there (the `paper` metrics are the same with
    # it, at about 1 ms more per localisation)
    tie_break: bool = False
    tie_padding: float = 0.01
    # beyond the paper: refine the depth-space point with the residual (ContactRefiner)
    residual_refine: bool = True
    refine_prior_std: float = 0.05  # spread of the depth point around the contact [m]
    refine_radius: float = 0.45  # search radius around the depth point [m] (docs/scenarios.md)
    # the residual's noise sigma_r [Nm], one value or one per joint; None: the calibration
    # run's residual spread (RMS over the joints) times refine_residual_scale
    refine_residual_std: float | tuple[float, ...] | None = None
    refine_residual_scale: float = 2.0  # [-]
    # smallest cosine between a candidate point's force and its inward normal [-] (the
    # refiner's own default is -0.2; 0.6 measured better in closed loop, docs/scenarios.md)
    refine_min_push_cos: float = 0.6
    # spread of that angle [rad] (0: no such prior)
    refine_push_std: float = 0.0
    refine_spacing: float = 0.02  # the refiner's coarse surface samples, this far apart [m]
    # what a point on another link than its prior's costs the refinement [-] (the refiner's
    # own default is 4; docs/scenarios.md)
    refine_other_link_cost: float = 0.5
    # what leaving the link of the same contact a tick ago costs the refinement [-]
    refine_switch_cost: float = 0.0
    # how far the same contact's refined point may move per refinement [m] (0: no such prior)
    refine_track_std: float = 0.0
    # cumulative cost advantage another link needs before a contact moves to it
    # (LinkSwitchTest) [-]; 0: the cheapest link at every refinement
    refine_switch_evidence: float = 0.0
    # how much cheaper another link's best point must be than the coarse pass's link's to
    # replace it (ContactRefiner.relink_margin) [-]; -1: off (only the coarse pass's cheapest
    # sample is fine-searched, as before 2026-12-18)
    refine_relink_margin: float = 4.0
    # the camera's evidence for each of its candidates as a prior cost [m] (0: off): a
    # candidate pays (d^2 + (d_direct - min d_direct)^2) / std^2, d its depth-space distance,
    # d_direct the one without the occlusion rule (docs/scenarios.md)
    refine_camera_std: float = 0.03
    # each camera candidate a prior of spread sqrt(refine_prior_std^2 + (scale * gap)^2), the
    # gap the distance its obstacle stays from it (a hidden touch may lie that much further;
    # coexist.experiments.runner.camera_prior_stds) [-]; 0: refine_prior_std for all
    refine_prior_gap_scale: float = 2.0


@dataclass(frozen=True)
class PushConfig:
    """``[[pushers.pushes]]``: one push of a pusher on a robot link."""

    link: str
    start: float  # leaves its parking place [s]
    contact: float  # reaches the link surface about then [s]
    release: float  # starts pulling back [s]
    end: float | None = None  # back at the parking place [s] (default release + 1)
    point: tuple[float, float, float] = (0.0, 0.0, 0.1)  # on the link, link frame [m]
    direction: tuple[float, float, float] = (0.0, 1.0, 0.0)  # push direction, world
    depth: float = 0.08  # how far past the link point the target goes [m]
    max_force: float | None = None  # force cap during this push [N]
    max_force_end: float | None = None  # cap at release (linear ramp from max_force) [N]
    follow: bool = False  # keep tracking the link point while pushing
    hold_depth: float | None = None  # after the shove to ``depth``, hold here [m] (None: depth)


@dataclass(frozen=True)
class PusherConfig:
    """``[[pushers]]``: a scripted compliant obstacle."""

    name: str
    shape: str = "capsule"  # sphere | capsule | box
    size: tuple[float, ...] = (0.04, 0.08)  # sphere (r), capsule (r, half-length), box (half-ext)
    axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    park: tuple[float, float, float] = (-0.6, 0.9, 0.3)  # where it waits [m]
    mass: float = 0.3  # driven carriage [kg]
    stiffness: float = 400.0  # spring towards the target [N/m]
    damping: float = 40.0  # [N s/m]
    max_force: float = 30.0  # [N]
    compliance: float = 300.0  # soft mount of the contact body (a hand's softness) [N/m]
    contact_mass: float = 0.05  # [kg]
    friction: float = 1.0  # sliding friction of its contacts [-] (docs/scenarios.md)
    contact_timeconst: float = 0.025  # time constant of its contacts (softness) [s]
    kind: str = "hand"  # hand | box | object (labels in plots)
    pushes: tuple[PushConfig, ...] = ()


@dataclass(frozen=True)
class Scenario:
    """A whole simulated experiment. See the module docstring and docs/scenarios.md."""

    name: str = "unnamed"
    description: str = ""
    duration: float = 20.0  # [s]
    seed: int = 0
    robot: RobotConfig = field(default_factory=RobotConfig)
    cameras: tuple[CameraConfig, ...] = (CameraConfig(),)
    task: TaskConfig = field(default_factory=TaskConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    mass_spread: float = 0.0  # model mismatch: world link masses x (1 + U(-s, s))
    observer: ObserverConfig = field(default_factory=ObserverConfig)
    localization: LocalizationConfig = field(default_factory=LocalizationConfig)
    controller: dict[str, Any] = field(default_factory=dict)  # ControllerConfig fields
    pushers: tuple[PusherConfig, ...] = ()
    source: str = ""

    def with_(self, **changes: Any) -> Scenario:
        """A copy with ``changes`` (field names), validated as a file's would be.

        Raises:
            ConfigError: a changed value is out of range (e.g. a negative seed).
        """
        sc = dataclasses.replace(self, **changes)
        _validate(sc)
        return sc


TASK_TYPES = ("hexagon", "waypoints", "point_to_point")
SHAPES = ("sphere", "capsule", "box")
LOCALIZE_WHEN = ("contact", "always")
FORCE_PRIORS = ("none", "normal")


def check_duration(duration: float, where: str = "duration") -> float:
    """``duration`` [s] as a float, or a ConfigError naming ``where``: it must be finite and
    > 0 (an infinite one would never end, and TOML can spell ``inf``)."""
    d = float(duration)
    if not (math.isfinite(d) and d > 0):
        raise ConfigError(f"{where}: must be a finite time > 0 [s], got {duration}")
    return d


def _validate(sc: Scenario) -> None:
    check_duration(sc.duration)
    # NumPy's generators (noise, pushers, masses) take integers >= 0 only; a bool is no seed
    if isinstance(sc.seed, bool) or not isinstance(sc.seed, int) or sc.seed < 0:
        raise ConfigError(f"seed: must be an integer >= 0, got {sc.seed!r}")
    if sc.task.type not in TASK_TYPES:
        raise ConfigError(f"task.type: {sc.task.type!r} unknown; choose from {TASK_TYPES}")
    if sc.task.type != "hexagon" and len(sc.task.points) < 2:
        raise ConfigError(f"task.points: a {sc.task.type} task needs at least 2 points")
    names = [c.name for c in sc.cameras]
    if len(set(names)) != len(names):
        raise ConfigError(f"cameras: names must be unique, got {names}")
    if not sc.cameras:
        raise ConfigError("cameras: at least one camera is needed for contact localisation")
    for i, c in enumerate(sc.cameras):
        if c.preset != "kinect_v2":
            raise ConfigError(f"cameras[{i}].preset: {c.preset!r} unknown; choose from kinect_v2")
        if (c.width is None) != (c.height is None):
            raise ConfigError(f"cameras[{i}]: give both width and height, or neither")
        if not c.rate_hz > 0:
            raise ConfigError(f"cameras[{i}].rate_hz: must be > 0, got {c.rate_hz}")
        if c.width is not None and not (c.width > 0 and (c.height or 0) > 0):
            raise ConfigError(
                f"cameras[{i}]: width and height must be > 0 [px], got {c.width}, {c.height}"
            )
        if c.pose is not None:
            import numpy as np

            from coexist.depth.camera import check_rigid

            if len(c.pose) != 4 or any(len(row) != 4 for row in c.pose):
                raise ConfigError(f"cameras[{i}].pose: expected 4 rows of 4 numbers")
            try:
                check_rigid(np.array(c.pose, dtype=float), f"cameras[{i}].pose")
            except InputError as exc:
                raise ConfigError(str(exc)) from exc
        else:
            from coexist.depth.camera import look_at

            try:
                look_at(c.eye, c.target, c.up)
            except InputError as exc:  # e.g. a camera straight above its target needs an up
                raise ConfigError(f"cameras[{i}] (eye, target, up): {exc}") from exc
        if not all(math.isfinite(v) for v in c.pose_error):
            raise ConfigError(f"cameras[{i}].pose_error: must be finite, got {c.pose_error}")
        if c.fit_views < 1:
            raise ConfigError(f"cameras[{i}].fit_views: must be >= 1, got {c.fit_views}")
    if not 0 <= sc.mass_spread < 0.5:
        raise ConfigError(f"mass_spread: must be in [0, 0.5), got {sc.mass_spread}")
    ob = sc.observer
    if not ob.gain > 0:
        raise ConfigError(f"observer.gain: must be a gain > 0 [1/s], got {ob.gain}")
    if ob.thresholds is None and not ob.calibration_s >= 1.0:
        raise ConfigError(
            f"observer.calibration_s: must be >= 1 [s] (the contact-free stretch of the task "
            f"the thresholds come from), got {ob.calibration_s}"
        )
    if ob.thresholds is not None and not all(v > 0 for v in ob.thresholds):
        raise ConfigError(f"observer.thresholds: must be > 0 [Nm], got {list(ob.thresholds)}")
    if not (ob.margin > 0 and ob.floor >= 0):
        raise ConfigError(
            f"observer.margin must be > 0 and observer.floor >= 0 [Nm], got {ob.margin}, {ob.floor}"
        )
    if not (math.isfinite(ob.identify_s) and (ob.identify_s == 0 or ob.identify_s >= 2)):
        raise ConfigError(
            f"observer.identify_s: must be 0 (off) or a finite time >= 2 [s] (the excitation "
            f"the model is fitted to), got {ob.identify_s}"
        )
    if not 0 < ob.identify_amplitude <= 1.5:
        raise ConfigError(
            f"observer.identify_amplitude: must be in (0, 1.5] [rad], got {ob.identify_amplitude}"
        )
    if not (math.isfinite(ob.identify_prior) and ob.identify_prior > 0):
        raise ConfigError(
            f"observer.identify_prior: must be a relative error > 0 [-], got {ob.identify_prior}"
        )
    if not 0 <= ob.inertia_uncertainty < 1:
        raise ConfigError(
            f"observer.inertia_uncertainty: must be a relative size in [0, 1) (0.05: the "
            f"observer's inertia known to 5 %; 0: off), got {ob.inertia_uncertainty}"
        )
    for key, unit in (("q_std", "rad"), ("dq_std", "rad/s"), ("tau_std", "Nm")):
        if not getattr(sc.noise, key) >= 0:
            raise ConfigError(
                f"noise.{key}: must be a standard deviation >= 0 [{unit}], got "
                f"{getattr(sc.noise, key)}"
            )
    fg = sc.observer.force_gain
    if fg is not None and not (math.isfinite(fg) and fg > 0):
        raise ConfigError(f"observer.force_gain: must be a gain > 0 [1/s], got {fg}")
    if sc.observer.force_prior not in FORCE_PRIORS:
        raise ConfigError(
            f"observer.force_prior: {sc.observer.force_prior!r} unknown; choose from "
            f"{', '.join(FORCE_PRIORS)}"
        )
    gap = sc.observer.force_prior_gap
    if not (math.isfinite(gap) and gap >= 0):
        raise ConfigError(
            f"observer.force_prior_gap: must be a finite length >= 0 [m] (0: the prior "
            f"everywhere), got {gap}"
        )
    if not sc.localization.rate_hz > 0:
        raise ConfigError("localization.rate_hz: must be > 0")
    if not sc.localization.rho > 0:
        raise ConfigError(f"localization.rho: must be > 0 [m], got {sc.localization.rho}")
    if not sc.localization.padding >= 0:
        raise ConfigError(f"localization.padding: must be >= 0 [m], got {sc.localization.padding}")
    if not sc.localization.tie_padding >= 0:
        raise ConfigError(
            f"localization.tie_padding: must be >= 0 [m], got {sc.localization.tie_padding}"
        )
    from coexist.depth.backends import backend_names

    backends = ("auto", *backend_names())
    if sc.localization.backend not in backends:
        raise ConfigError(
            f"localization.backend: {sc.localization.backend!r} unknown; choose from "
            f"{', '.join(backends)}"
        )
    if sc.localization.when not in LOCALIZE_WHEN:
        raise ConfigError(
            f"localization.when: {sc.localization.when!r} unknown; choose from {LOCALIZE_WHEN}"
        )
    for key in ("refine_prior_std", "refine_radius", "refine_spacing"):
        if not getattr(sc.localization, key) > 0:
            raise ConfigError(f"localization.{key}: must be > 0 [m]")
    if not -1.0 <= sc.localization.refine_min_push_cos <= 1.0:
        raise ConfigError(
            "localization.refine_min_push_cos: must be a cosine in [-1, 1], got "
            f"{sc.localization.refine_min_push_cos}"
        )
    # the refiner's optional terms: 0 turns each off
    for key, what in (
        ("refine_push_std", "an angle >= 0 [rad] (0: off)"),
        ("refine_track_std", "a finite length >= 0 [m] (0: off)"),
        ("refine_switch_cost", "a finite number >= 0"),
        ("refine_other_link_cost", "a finite number >= 0"),
        ("refine_switch_evidence", "a finite number >= 0 (0: off)"),
        ("refine_camera_std", "a finite length >= 0 [m] (0: off)"),
        ("refine_prior_gap_scale", "a finite number >= 0 (0: off)"),
    ):
        value = getattr(sc.localization, key)
        if not (math.isfinite(value) and value >= 0):
            raise ConfigError(f"localization.{key}: must be {what}, got {value}")
    relink = sc.localization.refine_relink_margin
    if not (relink >= 0 or relink == -1):
        raise ConfigError(
            f"localization.refine_relink_margin: must be a number >= 0, or -1 (off), got {relink}"
        )
    if not 0 <= sc.localization.cell < sc.localization.padding + 0.02:
        raise ConfigError(
            f"localization.cell: must be >= 0 [m] (0: the full meshes) and small against the "
            f"padding ({sc.localization.padding} m), got {sc.localization.cell}"
        )
    rstd = sc.localization.refine_residual_std
    if rstd is not None:
        vals = (rstd,) if isinstance(rstd, float) else rstd
        if not vals or not all(v > 0 for v in vals):
            raise ConfigError(
                f"localization.refine_residual_std: must be > 0 [Nm] (one value or one per "
                f"joint), got {rstd}"
            )
    if not sc.localization.refine_residual_scale > 0:
        raise ConfigError("localization.refine_residual_scale: must be > 0")
    from coexist.control.controller_config import ControllerConfig

    valid = {f.name for f in dataclasses.fields(ControllerConfig)}
    for key in sc.controller:
        if key not in valid:
            raise ConfigError(
                f"controller.{key}: unknown key; valid keys: {', '.join(sorted(valid))}"
            )
    pnames = [p.name for p in sc.pushers]
    if len(set(pnames)) != len(pnames):
        raise ConfigError(f"pushers: names must be unique, got {pnames}")
    for i, p in enumerate(sc.pushers):
        where = f"pushers[{i}]"
        if p.shape not in SHAPES:
            raise ConfigError(f"{where}.shape: {p.shape!r} unknown; choose from {SHAPES}")
        need = {"sphere": 1, "capsule": 2, "box": 3}[p.shape]
        if len(p.size) != need or min(p.size) <= 0:
            raise ConfigError(f"{where}.size: a {p.shape} needs {need} positive values [m]")
        if not (math.isfinite(p.friction) and p.friction >= 0):
            raise ConfigError(
                f"{where}.friction: must be a finite coefficient >= 0, got {p.friction}"
            )
        for key, unit in (
            ("mass", "kg"),
            ("stiffness", "N/m"),
            ("damping", "N s/m"),
            ("max_force", "N"),
            ("compliance", "N/m"),
            ("contact_mass", "kg"),
            ("contact_timeconst", "s"),
        ):
            if not getattr(p, key) > 0:
                raise ConfigError(f"{where}.{key}: must be > 0 [{unit}], got {getattr(p, key)}")
        if sum(v * v for v in p.axis) < 1e-12:
            raise ConfigError(f"{where}.axis: must be a non-zero vector")
        last = -1.0
        for j, push in enumerate(p.pushes):
            w = f"{where}.pushes[{j}]"
            end = push.end if push.end is not None else push.release + 1.0
            if not push.start < push.contact <= push.release < end:
                raise ConfigError(
                    f"{w}: need start < contact <= release < end, got {push.start}, "
                    f"{push.contact}, {push.release}, {end}"
                )
            if push.start < last:
                raise ConfigError(f"{w}.start: pushes of one pusher must not overlap in time")
            last = end
            if sum(v * v for v in push.direction) < 1e-12:
                raise ConfigError(f"{w}.direction: must be a non-zero vector")
            for key in ("max_force", "max_force_end"):
                value = getattr(push, key)
                if value is not None and not value > 0:
                    raise ConfigError(f"{w}.{key}: must be > 0 [N], got {value}")


def parse_scenario(data: dict[str, Any], source: str = "<dict>") -> Scenario:
    """A :class:`Scenario` from a parsed TOML table, validated."""
    data = dict(data)
    data.setdefault("source", source)
    sc = _build(Scenario, data, "")
    _validate(sc)
    return sc


BUILTIN_DIR = Path(__file__).resolve().parent.parent / "experiments" / "scenarios"


def builtin_scenarios() -> list[str]:
    """Names of the scenarios shipped with coexist."""
    return sorted(p.stem for p in BUILTIN_DIR.glob("*.toml"))


def load_scenario(name_or_path: str | Path) -> Scenario:
    """A built-in scenario by name (``paper``, ...) or a TOML file."""
    key = str(name_or_path)
    path = BUILTIN_DIR / f"{key}.toml" if key in builtin_scenarios() else Path(key)
    if not path.is_file():
        raise ConfigError(
            f"scenario {key!r} is neither a built-in ({', '.join(builtin_scenarios())}) nor an "
            "existing TOML file"
        )
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from exc
    return parse_scenario(data, str(path))
