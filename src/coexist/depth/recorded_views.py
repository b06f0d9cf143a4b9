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


class ViewLocalization(NamedTuple):
    """The localisation of one recorded frame."""

    name: str  # the frame's file stem
    q: np.ndarray  # (n,) joint angles it was taken at [rad]
    frame: DepthFrame  # the frame, with the camera's pose
    result: Localization


def localize_views(
    localizer: ContactLocalizer,
    views: PoseViews,
    camera_pose: np.ndarray,
    background: Sequence[str] = (),
    camera_name: str = "camera",
) -> tuple[ViewLocalization, ...]:
    """Localise the contacts of every depth view that is not a background view.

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
        InputError: mask views instead of depth, a pose that is not a rigid transform, a
            background name that is not a view (the message lists the views), or no view left
            to localise.
    """
    if any(not isinstance(o, DepthFrame) for o in views.observations):
        raise InputError("localize_views needs depth views (depth/<name>.png), got masks")
    if len(views.qs) != len(views.names):
        raise InputError(f"{len(views.names)} views but {len(views.qs)} joint vectors")
    camera = Camera(views.intrinsics, check_rigid(camera_pose, "camera pose"), camera_name)
    times = views.times if views.times is not None else np.zeros(len(views.names))
    frames = {
        name: DepthFrame(float(t), obs.depth, camera)
        for name, obs, t in zip(views.names, views.observations, times, strict=True)
        if isinstance(obs, DepthFrame)
    }
    qs = dict(zip(views.names, np.asarray(views.qs, dtype=float), strict=True))
    unknown = [b for b in background if b not in frames]
    if unknown:
        raise InputError(
            f"background view(s) {', '.join(unknown)} not among the views: {', '.join(frames)}"
        )
    todo = [n for n in views.names if n not in set(background)]
    if not todo:
        raise InputError("every view is a background view: none is left to localise")
    if background:
        virtual = [localizer.renderer.render(qs[b], camera, surface=False) for b in background]
        model = BackgroundModel.from_frames([frames[b] for b in background], virtual)
        localizer.filter_.set_background(model)
    # q_frames: each frame at its own angles, whatever history the localizer may hold
    return tuple(
        ViewLocalization(n, qs[n], frames[n], localizer.localize(qs[n], frames[n], qs[n]))
        for n in todo
    )


def plot_views(results: Sequence[ViewLocalization], path: str | Path) -> Path:
    """One panel per frame: its depth, the obstacle pixels the filter left (red) over the
    robot's (blue), and the contact point (a yellow circle) with its link; writes ``path``
    (PNG) and returns it."""
    from coexist._plotting import panel_grid, pyplot
    from coexist.depth.filter import Label

    if not results:
        raise InputError("plot_views: no localisation to draw")
    plt = pyplot()
    fig, axes = panel_grid(len(results))
    for ax, r in zip(axes, results, strict=True):
        res = r.result
        title = f"{r.name}: {res.status}"
        d = r.frame.depth
        valid = d[d > 0]
        lo, hi = np.percentile(valid, [1, 99]) if valid.size else (0.0, 1.0)
        ax.imshow(np.where(d > 0, d, hi), cmap="gray", vmin=lo, vmax=hi)  # near: dark
        if res.distances:
            di = res.distances[0]
            overlay = np.zeros((*di.shape, 4))
            overlay[di.filtered.labels == Label.ROBOT] = (0.2, 0.4, 1.0, 0.6)
            overlay[di.filtered.labels == Label.OBSTACLE] = (1.0, 0.1, 0.1, 0.8)
            ax.imshow(overlay)
        c = res.contact
        if c is not None:
            ax.plot(*c.pixel, "o", ms=10, mfc="none", mec="yellow", mew=2)
            title += f"\n{c.link}, d = {c.distance * 100:.1f} cm"
        ax.set_title(title, fontsize=9)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=80)
    plt.close(fig)
    return out
