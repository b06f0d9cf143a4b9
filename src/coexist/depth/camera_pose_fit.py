"""Camera pose from views of the robot: the virtual robot rendered and compared with what the
camera sees, the pose moved until they agree (render-and-compare).

The localisation needs the camera's pose in the robot's world (SPEC eq. 8: "the calibrated
camera pose"): a pose a few centimetres off leaves robot pixels in the filtered image, as
obstacles, and puts contact points on the wrong link. :func:`fit_camera_pose` refines a rough
pose (measured with a tape, or from a CAD drawing of the cell) from a few views of the robot at
known configurations:

- depth frames (:class:`~coexist.depth.frame.DepthFrame`): the robot's real surface is rendered
  at each configuration and its depth compared with the measured one pixel by pixel, the
  difference truncated at ``depth_tol`` so that what is not the robot (the scene behind it, an
  occluder) costs a bounded amount and no more. No model of the scene is needed: where the
  render lands off the robot it meets the background, at another depth.
- robot masks ((H, W) bool, e.g. an image segmentation of an RGB camera's frames): one minus
  the intersection over union of the rendered and the given silhouettes.

The pose is searched by Nelder-Mead (derivative free: both costs are sums over pixels) from the
coarsest image level to the full image, a perturbation ``exp([w]) , t`` in the camera frame
(rotation about the optical centre [rad], translation along the camera's axes [m]).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from coexist.depth.backends import Backend
from coexist.depth.camera import Camera, Intrinsics
from coexist.depth.frame import DepthFrame
from coexist.depth.sync import JointHistory
from coexist.depth.virtual import VirtualRenderer
from coexist.errors import InputError, StaleDataError
from coexist.robot.description import LinkGeometry, RobotDescription
from coexist.robot.model import RobotModel

__all__ = [
    "CameraPoseFit",
    "PoseViews",
    "fit_camera_pose",
    "load_pose_views",
    "perturb_pose",
    "pose_distance",
]

# fewer robot pixels than this in a view at a trial pose: the view costs its maximum (1)
_MIN_PIXELS = 20


@dataclass(frozen=True, eq=False)
class CameraPoseFit:
    """The result of :func:`fit_camera_pose`.

    Attributes:
        camera: the camera with the fitted pose (the initial camera's intrinsics and name).
        pose: (4, 4) fitted camera-to-world transform, OpenCV axes [m].
        cost: mean cost over the views at the fitted pose, full resolution [-]: depth views
            ``mean(min(|d_r - d_v|, depth_tol)) / depth_tol`` over the rendered robot pixels
            with data, mask views ``1 - IoU``; 1 for a view with the robot out of sight.
        initial_cost: the same at the initial pose [-].
        view_costs: (N,) each view's cost at the fitted pose [-].
        depth_rms: (N,) RMS of ``d_r - d_v`` over the rendered robot pixels within
            ``depth_tol`` of the measured depth [m]; NaN for mask views.
        iou: (N,) intersection over union of the rendered silhouette and the robot's: the
            mask's, or for a depth view the pixels within ``depth_tol`` of the render against
            all rendered ones with data [-].
        evaluations: cost evaluations made (each renders every view once).
        seconds: wall time of the fit [s].
    """

    camera: Camera
    pose: np.ndarray  # (4, 4) [m]
    cost: float
    initial_cost: float
    view_costs: np.ndarray  # (N,)
    depth_rms: np.ndarray  # (N,) [m]
    iou: np.ndarray  # (N,)
    evaluations: int
    seconds: float

    def shift_from(self, pose: np.ndarray) -> tuple[float, float]:
        """``(distance [m], angle [rad])`` between the fitted pose and ``pose`` (4, 4)."""
        return pose_distance(self.pose, pose)


def pose_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """``(distance [m], angle [rad])`` between the origins and the orientations of two (4, 4)
    poses."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    dR = a[:3, :3].T @ b[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(dR) - 1.0) / 2.0, -1.0, 1.0)))
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])), angle


class _View:
    """One observation at one image level: a depth image [m] (0: no data) or a mask."""

    def __init__(self, q: np.ndarray, depth: np.ndarray | None, mask: np.ndarray | None):
        self.q, self.depth, self.mask = q, depth, mask

    def cost(self, virtual: np.ndarray, tol: float) -> tuple[float, float, float]:
        """``(cost, depth rms [m], iou)`` against the rendered depth ``virtual`` (inf: none)."""
        robot = np.isfinite(virtual)
        if self.mask is not None:
            union = np.count_nonzero(robot | self.mask)
            iou = np.count_nonzero(robot & self.mask) / union if union else 0.0
            return 1.0 - iou, float("nan"), iou
        assert self.depth is not None
        seen = robot & (self.depth > 0)
        n = np.count_nonzero(seen)
        if n < _MIN_PIXELS:
            return 1.0, float("nan"), 0.0
        diff = np.abs(self.depth[seen] - virtual[seen])
        inside = diff < tol
        rms = float(np.sqrt(np.mean(diff[inside] ** 2))) if inside.any() else float("nan")
        return float(np.minimum(diff, tol).mean() / tol), rms, float(inside.mean())


def _level_intrinsics(k: Intrinsics, f: int) -> Intrinsics:
    """The camera of an image subsampled by ``f`` (pixel ``i`` of it is the centre of the
    original block ``f i .. f i + f - 1``)."""
    if f == 1:
        return k
    return Intrinsics(
        k.width // f,
        k.height // f,
        k.fx / f,
        k.fy / f,
        (k.cx + 0.5) / f - 0.5,
        (k.cy + 0.5) / f - 0.5,
        k.near,
        k.far,
    )


def _subsample(view: _View, f: int) -> _View:
    if f == 1:
        return view
    if view.mask is not None:
        h, w = (s // f for s in view.mask.shape)
        blocks = view.mask[: h * f, : w * f].reshape(h, f, w, f)
        return _View(view.q, None, blocks.mean(axis=(1, 3)) > 0.5)
    assert view.depth is not None
    h, w = (s // f for s in view.depth.shape)
    # the block's centre pixel (depths are not averaged: an edge would mix robot and scene)
    return _View(view.q, view.depth[f // 2 : h * f : f, f // 2 : w * f : f].copy(), None)


def perturb_pose(pose: np.ndarray, x: np.ndarray, pivot: np.ndarray | None = None) -> np.ndarray:
    """(4, 4) ``pose`` moved in its own frame by ``x = (w, t)`` (6,): a rotation by the rotation
    vector ``w`` [rad] about ``pivot`` (3,) [m] (default the frame's origin, for a camera its
    optical centre), then a translation by ``t`` [m]. The fit turns about the robot rather than
    the optical centre: that keeps the two apart (a turn about the centre moves the robot's
    image as a sideways shift does), which the simplex search needs."""
    pose = np.asarray(pose, dtype=float)
    if pose.shape != (4, 4):
        raise InputError(f"pose must be a (4, 4) transform, got shape {pose.shape}")
    pivot = np.zeros(3) if pivot is None else np.asarray(pivot, dtype=float)
    x = np.asarray(x, dtype=float)
    if x.shape != (6,) or not np.isfinite(x).all():
        raise InputError(f"a pose change is 6 finite numbers (rotation vector, shift), got {x}")
    from scipy.spatial.transform import Rotation

    R = Rotation.from_rotvec(x[:3]).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = pivot - R @ pivot + x[3:]
    out = pose @ T
    # re-orthonormalise against rounding over many steps
    u, _, vt = np.linalg.svd(out[:3, :3])
    out[:3, :3] = u @ vt
    return out


def _robot_centre(depths: Sequence[np.ndarray], k: Intrinsics) -> np.ndarray:
    """(3,) mean of the rendered robot's surface points of the virtual ``depths`` (inf: none)
    over the views, camera frame [m]."""
    sums, n = np.zeros(3), 0
    for d in depths:
        ys, xs = np.nonzero(np.isfinite(d))
        z = d[ys, xs].astype(float)
        sums += [((xs - k.cx) * z / k.fx).sum(), ((ys - k.cy) * z / k.fy).sum(), z.sum()]
        n += len(z)
    return sums / max(n, 1)


def fit_camera_pose(
    robot: RobotModel | RobotDescription,
    observations: Sequence[DepthFrame | np.ndarray],
    qs: Sequence[np.ndarray] | np.ndarray,
    initial: Camera,
    *,
    depth_tol: float = 0.05,
    levels: Sequence[int] = (4, 2, 1, 1),
    step: tuple[float, float] = (0.05, 0.05),
    max_evaluations: int = 600,
    geometry: Sequence[LinkGeometry] | None = None,
    backend: str | Backend | None = None,
) -> CameraPoseFit:
    """Refine a camera's pose from views of the robot at known configurations.

    Args:
        robot: the robot model (its base pose is the robot's in the world) or description.
        observations: one per configuration: a :class:`DepthFrame` of the camera (any time
            stamp; its camera's intrinsics must be ``initial``'s, its pose is not used), or an
            (H, W) bool (or 0/1) robot mask of the image.
        qs: (N, n) the robot's configuration at each observation [rad].
        initial: the camera with its intrinsics and the rough pose to start from (within a few
            centimetres and degrees: the search is local).
        depth_tol: truncation of the depth difference [m]: larger differences (the scene
            behind the robot, occluders, flying pixels) all cost the same. Cover the initial
            error's depth effect and the sensor's noise; 5 cm suits a Kinect at 2 m.
        levels: image subsampling factors, coarse to fine, one search each (the last should
            be 1, the full image; the default searches it twice, the second time from the
            first's result with half the step: a simplex search stops short of the minimum
            of a long narrow valley, and a restart takes it the rest of the way).
        step: initial search step at the coarsest level: ``(rotation [rad], translation
            [m])``; halved at each finer level.
        max_evaluations: cost evaluations per level at most.
        geometry: link surfaces to render instead of the description's (e.g. CAD meshes).
        backend: render backend (None: the default, numba when installed).

    Returns:
        The fitted camera, its pose, the costs before and after, per-view figures, timings.

    Raises:
        InputError: observations and configurations that do not pair up, a mask or frame of
            the wrong size or another camera, a non-finite configuration, bad parameters, or
            a robot out of sight in every view at the initial pose.
    """
    from scipy.optimize import minimize

    t0 = time.perf_counter()
    if not isinstance(initial, Camera):
        raise InputError(f"initial must be a coexist Camera, got {type(initial).__name__}")
    if not (np.isfinite(depth_tol) and depth_tol > 0):
        raise InputError(f"depth_tol must be a positive length [m], got {depth_tol}")
    levels = [int(f) for f in levels]
    if not levels or min(levels) < 1:
        raise InputError(f"levels must be subsampling factors >= 1, got {levels}")
    if not (len(step) == 2 and all(np.isfinite(s) and s > 0 for s in step)):
        raise InputError(f"step must be (rotation [rad], translation [m]) > 0, got {step}")
    if max_evaluations < 1:
        raise InputError(f"max_evaluations must be >= 1, got {max_evaluations}")
    qs_list = list(np.asarray(qs, dtype=float)) if np.ndim(qs) == 2 else list(qs)
    if len(qs_list) != len(observations) or not observations:
        raise InputError(
            f"need one configuration per observation, got {len(observations)} observations and "
            f"{len(qs_list)} configurations"
        )
    renderer = VirtualRenderer(robot, padding=0.0, cell=0.0, geometry=geometry, backend=backend)
    k = initial.intrinsics
    views = []
    for i, (obs, q) in enumerate(zip(observations, qs_list, strict=True)):
        q = renderer.robot.check_q(q)
        if isinstance(obs, DepthFrame):
            if obs.camera.intrinsics != k:
                raise InputError(
                    f"observation {i}: its camera's intrinsics {obs.camera.intrinsics} are not "
                    f"the initial camera's {k}"
                )
            views.append(_View(q, obs.depth, None))
            continue
        m = np.asarray(obs)
        if m.shape != k.shape:
            raise InputError(
                f"observation {i}: a mask must have the image's shape {k.shape}, got {m.shape}"
            )
        if m.dtype != np.bool_:
            if not np.isin(m, (0, 1)).all():
                raise InputError(f"observation {i}: a mask must be bool or 0/1, got {m.dtype}")
            m = m.astype(bool)
        views.append(_View(q, None, m))
    tol = float(depth_tol)

    def renders(pose: np.ndarray, lk: Intrinsics, lviews: list[_View]) -> list[np.ndarray]:
        cam = Camera(lk, pose, initial.name)
        return [renderer.render(v.q, cam, surface=False).depth for v in lviews]

    def costs(lviews: list[_View], depths: list[np.ndarray]) -> np.ndarray:
        return np.array([v.cost(d, tol) for v, d in zip(lviews, depths, strict=True)])

    def evaluate(pose: np.ndarray, lk: Intrinsics, lviews: list[_View]) -> np.ndarray:
        return costs(lviews, renders(pose, lk, lviews))

    first = renders(initial.pose, k, views)  # the start's cost, and the robot's centre
    start = costs(views, first)
    if np.all(start[:, 2] == 0):
        raise InputError(
            "the robot is out of sight in every view at the initial pose (or, in depth frames, "
            "nowhere within depth_tol of its depth): check that the pose is camera-to-world "
            "with OpenCV axes (x right, y down, z forward), the robot's base pose, and the "
            "depth unit (metres, or uint16 millimetres); or raise depth_tol"
        )
    pose = initial.pose.copy()
    pivot = _robot_centre(first, k)
    evaluations = 1
    for j, f in enumerate(levels):
        lk = _level_intrinsics(k, f)
        lviews = [_subsample(v, f) for v in views]
        base = pose.copy()

        def cost(
            x: np.ndarray,
            base: np.ndarray = base,
            lk: Intrinsics = lk,
            lviews: list[_View] = lviews,
        ) -> float:
            return float(evaluate(perturb_pose(base, x, pivot), lk, lviews)[:, 0].mean())

        scale = 0.5**j
        simplex = np.vstack([np.zeros(6), np.diag([step[0] * scale] * 3 + [step[1] * scale] * 3)])
        res = minimize(
            cost,
            np.zeros(6),
            method="Nelder-Mead",
            options={
                "initial_simplex": simplex,
                "maxfev": int(max_evaluations),
                "xatol": 1e-5,
                "fatol": 1e-6,
            },
        )
        evaluations += int(res.nfev) + 1  # and the start's cost below
        if res.fun < cost(np.zeros(6)):
            pose = perturb_pose(base, res.x, pivot)
    final = evaluate(pose, k, views)
    return CameraPoseFit(
        Camera(k, pose, initial.name),
        pose,
        float(final[:, 0].mean()),
        float(start[:, 0].mean()),
        final[:, 0].copy(),
        final[:, 1].copy(),
        final[:, 2].copy(),
        evaluations + 1,
        time.perf_counter() - t0,
    )


class PoseViews(NamedTuple):
    """Views of the robot read by :func:`load_pose_views`, ready for :func:`fit_camera_pose`."""

    names: tuple[str, ...]  # each view's file stem
    observations: tuple[DepthFrame | np.ndarray, ...]  # depth frames or (H, W) bool masks
    qs: np.ndarray  # (N, n) [rad]
    intrinsics: Intrinsics
    times: np.ndarray | None = None  # (N,) each view's time [s] (from times.txt), or None


def _read_png(path: Path) -> np.ndarray:
    try:
        from PIL import Image
    except ImportError as exc:  # pragma: no cover - matplotlib depends on Pillow
        raise InputError(f"reading {path} needs Pillow: pip install pillow") from exc
    with Image.open(path) as im:
        return np.array(im)


def load_pose_views(
    folder: str | Path,
    n_joints: int,
    frames: Sequence[str] | None = None,
    kind: str | None = None,
    intrinsics: str | Path | None = None,
    near: float = 0.1,
    far: float = 10.0,
    joints: tuple[np.ndarray, np.ndarray] | None = None,
    times: str | Path | None = None,
) -> PoseViews:
    """Views of the robot from a folder, for :func:`fit_camera_pose`.

    The layout (EasyHeC's, with depth added): ``qpos/<name>.txt`` the joint angles [rad] (the
    first ``n_joints`` values are used; gripper values may follow), and for the same names
    ``mask/<name>.png`` (robot where non-zero) or ``depth/<name>.png`` (uint16 [mm]) or
    ``depth/<name>.npy`` (float [m]); 0 means no data. ``K.txt`` holds the (3, 3) camera
    matrix [px] (or ``intrinsics`` names the file). With ``joints``, a joint log's
    ``(t, q)``, the angles are instead the log's at each view's time, linearly interpolated
    (:class:`~coexist.depth.sync.JointHistory`): ``times.txt`` (or the file ``times``) holds a
    line ``<name> <t>`` per view, ``t`` [s] on the log's clock; no ``qpos/`` is needed.

    Args:
        folder: the folder.
        n_joints: the robot's joint count.
        frames: the names (file stems) to use; None: every name with both files.
        kind: ``"mask"`` or ``"depth"``; None: depth where the folder has it, else masks.
        intrinsics: the camera matrix file (default ``folder/K.txt``).
        near, far: the sensor's valid depth range [m] (depth views).

    Raises:
        InputError: a missing folder or file (the message lists what is there), a bad file.
    """
    root = Path(folder)
    if not root.is_dir():
        raise InputError(f"{root} is not a folder (it needs qpos/, mask/ or depth/, K.txt)")
    if kind is None:
        kind = "depth" if (root / "depth").is_dir() else "mask"
    if kind not in ("mask", "depth"):
        raise InputError(f"kind must be 'mask' or 'depth', got {kind!r}")
    for sub in ("qpos", kind) if joints is None else (kind,):
        if not (root / sub).is_dir():
            raise InputError(
                f"{root} has no {sub}/ folder; it has: {sorted(p.name for p in root.iterdir())}"
            )
    images = {p.stem: p for p in sorted((root / kind).iterdir()) if p.suffix in (".png", ".npy")}
    if joints is None:
        qfiles = {p.stem: p for p in sorted((root / "qpos").glob("*.txt"))}
        stamps: dict[str, float] = {}
        other = "qpos/{}.txt"
    else:
        qfiles = {}
        stamps = _read_times(Path(times) if times is not None else root / "times.txt")
        other = f"a line in {Path(times).name if times is not None else 'times.txt'} for {{}}"
    known = qfiles if joints is None else stamps
    both = sorted(set(images) & set(known))
    names = both if frames is None else list(frames)
    for name in names:
        if name not in images or name not in known:
            raise InputError(
                f"no {kind}/{name}.png|.npy and {other.format(name)} in {root}; names with "
                f"both: {', '.join(both) or '(none)'}"
            )
    if not names:
        raise InputError(f"{root}: no name has both {other.format('<name>')} and {kind}/<name>.png")
    kfile = Path(intrinsics) if intrinsics is not None else root / "K.txt"
    if not kfile.is_file():
        raise InputError(f"no camera matrix file {kfile} (a 3 x 3 text matrix [px])")
    K = np.loadtxt(kfile)
    if K.shape != (3, 3):
        raise InputError(f"{kfile}: expected a 3 x 3 camera matrix, got shape {K.shape}")
    qs, raw = [], []
    history = None if joints is None else _history(joints, n_joints)
    for name in names:
        if history is None:
            q = np.loadtxt(qfiles[name]).reshape(-1)
            if len(q) < n_joints:
                raise InputError(
                    f"{qfiles[name]}: {len(q)} values, the robot has {n_joints} joints"
                )
            if not np.isfinite(q[:n_joints]).all():
                raise InputError(f"{qfiles[name]}: joint angles not finite: {q.tolist()}")
        else:
            try:
                q = history.at(stamps[name])
            except StaleDataError as exc:
                raise InputError(f"view {name} at t = {stamps[name]} s: {exc}") from exc
        qs.append(q[:n_joints])
        path = images[name]
        raw.append(np.load(path) if path.suffix == ".npy" else _read_png(path))
    h, w = raw[0].shape[:2]
    k = Intrinsics(w, h, K[0, 0], K[1, 1], K[0, 2], K[1, 2], near, far)
    cam = Camera(k, np.eye(4), "camera")
    obs: list[DepthFrame | np.ndarray] = []
    for name, img in zip(names, raw, strict=True):
        if img.ndim != 2:
            raise InputError(f"{kind}/{name}: expected a one-channel image, got shape {img.shape}")
        if img.shape != (h, w):
            raise InputError(
                f"{kind}/{name}: {img.shape[1]}x{img.shape[0]} px, but {kind}/{names[0]} is "
                f"{w}x{h}: every view must come from the same camera"
            )
        try:
            obs.append(DepthFrame(0.0, img, cam) if kind == "depth" else img != 0)
        except InputError as exc:  # a dtype that is not depth: said with the file's name
            raise InputError(f"{kind}/{name}: {exc}") from exc
    ts = None if joints is None else np.array([stamps[n] for n in names])
    return PoseViews(tuple(names), tuple(obs), np.array(qs), k, ts)


def _read_times(path: Path) -> dict[str, float]:
    """``name -> t`` [s] from a file of ``<name> <t>`` lines (``#`` starts a comment)."""
    if not path.is_file():
        raise InputError(f"no frame times file {path} (a line '<name> <t [s]>' per frame)")
    out: dict[str, float] = {}
    for i, line in enumerate(path.read_text().splitlines(), 1):
        fields = line.split("#", 1)[0].split()
        if not fields:
            continue
        try:
            if len(fields) != 2:
                raise ValueError
            name, t = fields[0], float(fields[1])
        except ValueError:
            raise InputError(f"{path}:{i}: expected '<name> <t [s]>', got {line!r}") from None
        if not np.isfinite(t):
            raise InputError(f"{path}:{i}: time {fields[1]!r} is not finite")
        if name in out:
            raise InputError(f"{path}:{i}: {name} has a time already ({out[name]} s)")
        out[name] = t
    return out


def _history(joints: tuple[np.ndarray, np.ndarray], n_joints: int) -> JointHistory:
    """A :class:`JointHistory` holding the whole log ``(t, q)`` (no lead past its end)."""
    t, q = (np.asarray(a, dtype=float) for a in joints)
    if q.ndim != 2 or q.shape[0] != t.shape[0] or q.shape[1] < n_joints or t.size < 2:
        raise InputError(
            f"joints must be a log's (t (N,), q (N, >= {n_joints})) with N >= 2, got shapes "
            f"{t.shape}, {q.shape}"
        )
    history = JointHistory(q.shape[1], capacity=t.size, max_lead=0.0)
    for ti, qi in zip(t, q, strict=True):
        history.append(ti, qi)
    return history
