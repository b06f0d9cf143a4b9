"""localize_views: contact points in recorded depth frames of a robot, without a simulator.

The frames come as :func:`~coexist.depth.camera_pose_fit.load_pose_views` reads them (the
``coexist fit-camera`` layout: ``qpos/<name>.txt``, ``depth/<name>.png`` in uint16 [mm] or
``.npy`` in float [m], ``K.txt``), each with the joint angles the robot had when it was taken
(from ``qpos/``, or from a joint log at the frame's time in ``times.txt``: the robot is
removed from each frame where it was when the frame was taken, not where it was at the
nearest log sample), and the camera's pose in the robot's world (what ``fit-camera`` finds).
Frames of the scene without obstacles (the robot may be in them) can be named as the
background, so that walls and the table are not taken for obstacles
(:class:`~coexist.depth.filter.BackgroundModel`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from coexist.depth.camera import Camera, check_rigid
from coexist.depth.camera_pose_fit import PoseViews
from coexist.depth.filter import BackgroundModel
from coexist.depth.frame import DepthFrame
from coexist.depth.localizer import ContactLocalizer, Localization
from coexist.errors import InputError


class CameraViews(NamedTuple):
    """One camera's recorded views and its pose."""

    views: PoseViews  # depth views (``load_pose_views(..., kind="depth")``)
    pose: np.ndarray  # (4, 4) camera-to-world transform [m] (OpenCV axes)
    name: str = "camera"  # the camera's name in the results (unique among the cameras)


class ViewLocalization(NamedTuple):
    """The localisation of one recorded moment, seen by one camera or several."""

    name: str  # the frames' file stem
    q: np.ndarray  # (n,) joint angles the distances are measured at [rad] (the newest frame's)
    frames: tuple[DepthFrame, ...]  # the frame of each camera, with its pose and time
    result: Localization


def localize_views(
    localizer: ContactLocalizer,
    views: PoseViews,
    camera_pose: np.ndarray,
    background: Sequence[str] = (),
    camera_name: str = "camera",
) -> tuple[ViewLocalization, ...]:
    """Localise the contacts of every depth view of one camera that is not a background view.

    Args:
        localizer: the localizer (its robot, candidate links, padding, rho); its filter gets
            the background model of ``background`` for this camera.
        views: depth views (``load_pose_views(..., kind="depth")``).
        camera_pose: (4, 4) camera-to-world transform [m] (OpenCV axes), a rigid transform.
        background: names of views with no obstacle in sight (the robot may be): their
            per-pixel median, the robot's pixels left out, is the static scene.
        camera_name: the camera's name in the results.

    Returns:
        one :class:`ViewLocalization` per view not in ``background``, in the views' order.

    Raises:
        InputError: see :func:`localize_camera_views`.
    """
    return localize_camera_views(
        localizer, [CameraViews(views, camera_pose, camera_name)], background
    )


def localize_camera_views(
    localizer: ContactLocalizer,
    cameras: Sequence[CameraViews],
    background: Sequence[str] = (),
) -> tuple[ViewLocalization, ...]:
    """Localise the contacts of every moment seen by all ``cameras`` (views of the same name),
    their candidates fused across the cameras (the paper's Remark 3).

    Each camera's frame is filtered at its own joint angles; the distances are measured at the
    angles of the newest of them (the views' ``times``; without times, the first camera's).

    Args:
        localizer: the localizer; its filter gets each camera's background model.
        cameras: each camera's views, pose and name (names unique).
        background: names of views with no obstacle in sight (in every camera's folder).

    Returns:
        one :class:`ViewLocalization` per name that every camera has, not in ``background``,
        in the first camera's order.

    Raises:
        InputError: no camera, two of one name, mask views instead of depth, a pose that is not
            a rigid transform, a background name that is not a view (the message lists the
            views), or no view left to localise.
    """
    if not cameras:
        raise InputError("localize_camera_views needs at least one camera")
    names = [c.name for c in cameras]
    if len(set(names)) != len(names):
        raise InputError(f"camera names must be unique, got {names}")
    per_cam: list[dict[str, tuple[DepthFrame, np.ndarray]]] = []
    for cv in cameras:
        v = cv.views
        if any(not isinstance(o, DepthFrame) for o in v.observations):
            raise InputError(f"camera {cv.name}: depth views are needed, got masks")
        if len(v.qs) != len(v.names):
            raise InputError(f"camera {cv.name}: {len(v.names)} views, {len(v.qs)} joint vectors")
        camera = Camera(v.intrinsics, check_rigid(cv.pose, f"camera {cv.name}'s pose"), cv.name)
        times = v.times if v.times is not None else np.zeros(len(v.names))
        per_cam.append(
            {
                n: (DepthFrame(float(t), o.depth, camera), np.asarray(q, dtype=float))
                for n, o, t, q in zip(v.names, v.observations, times, v.qs, strict=True)
                if isinstance(o, DepthFrame)
            }
        )
        unknown = [b for b in background if b not in per_cam[-1]]
        if unknown:
            raise InputError(
                f"background view(s) {', '.join(unknown)} not among camera {cv.name}'s views: "
                f"{', '.join(per_cam[-1])}"
            )
    skip = set(background)
    todo = [n for n in per_cam[0] if n not in skip and all(n in c for c in per_cam)]
    if not todo:
        raise InputError(
            "no view is left to localise: every one is a background view"
            + (" or missing from a camera" if len(cameras) > 1 else "")
        )
    if background:
        for views in per_cam:
            virtual = [
                localizer.renderer.render(views[b][1], views[b][0].camera, surface=False)
                for b in background
            ]
            model = BackgroundModel.from_frames([views[b][0] for b in background], virtual)
            localizer.filter_.set_background(model)
    out = []
    for n in todo:
        frames = tuple(c[n][0] for c in per_cam)
        qs = [c[n][1] for c in per_cam]
        q = qs[int(np.argmax([f.t for f in frames]))]  # the first of equal times
        # q_frames: each frame at its own angles, whatever history the localizer may hold
        out.append(ViewLocalization(n, q, frames, localizer.localize(q, list(frames), qs)))
    return tuple(out)


def plot_views(results: Sequence[ViewLocalization], path: str | Path) -> Path:
    """One panel per frame and camera: its depth, the obstacle pixels the filter left (red)
    over the robot's (blue), and the contact point (a yellow circle) with its link; writes
    ``path`` (PNG) and returns it."""
    from coexist._plotting import panel_grid, pyplot
    from coexist.depth.filter import Label

    if not results:
        raise InputError("plot_views: no localisation to draw")
    plt = pyplot()
    panels = [(r, i) for r in results for i in range(len(r.frames))]
    fig, axes = panel_grid(len(panels))
    for ax, (r, i) in zip(axes, panels, strict=True):
        res, frame = r.result, r.frames[i]
        cam = frame.camera
        title = f"{r.name}" + (f" ({cam.name})" if len(r.frames) > 1 else "") + f": {res.status}"
        d = frame.depth
        valid = d[d > 0]
        lo, hi = np.percentile(valid, [1, 99]) if valid.size else (0.0, 1.0)
        ax.imshow(np.where(d > 0, d, hi), cmap="gray", vmin=lo, vmax=hi)  # near: dark
        di = next((x for x in res.distances if x.virtual.camera.name == cam.name), None)
        if di is not None:
            overlay = np.zeros((*di.shape, 4))
            overlay[di.filtered.labels == Label.ROBOT] = (0.2, 0.4, 1.0, 0.6)
            overlay[di.filtered.labels == Label.OBSTACLE] = (1.0, 0.1, 0.1, 0.8)
            ax.imshow(overlay)
        c = res.contact
        if c is not None:
            u, v, z = cam.project(c.position[None])[0]
            if z > 0:
                ax.plot(u, v, "o", ms=10, mfc="none", mec="yellow", mew=2)
            title += f"\n{c.link}, d = {c.distance * 100:.1f} cm"
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
