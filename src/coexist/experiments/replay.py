"""Replaying the residual refinement on a run's log, off the closed loop.

A change to the refiner (its residual noise, its prior) changes how the arm yields in a closed
loop run, and so where the next pushes land: two runs then differ in what they measure, not
only in how well. Replayed on a logged run, the refiner sees the same configurations,
residuals and camera points for every setting, and the settings compare on equal terms. This
is how the runner's ``sigma_r`` was chosen (see ``docs/scenarios.md``).

A log holds the priors the run's refinement started from (``cand_point``, ``cand_link``: the
camera's isolated candidate and its nearest others), and the replay starts from the same ones;
a log written before they were recorded gives the isolated candidate alone (``point_depth``,
``link_depth``), one prior per tick. Errors are measured against the force-weighted mean of
the true contacts and the link taking most of the force (``point_true``, ``link_true``):
stricter than the run's metrics, which accept any touched link and the nearest touch.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from coexist.errors import InputError
from coexist.experiments.runner import camera_prior_costs, camera_prior_stds, make_refiner
from coexist.observer import ContactRefiner, LinkSwitchTest
from coexist.robot import RobotModel, load_description
from coexist.sim.scenario import Scenario
from coexist.sim.world import WorldConfig

#: the log signals a replay reads
REPLAY_KEYS = (
    "t",
    "q",
    "r",
    "detected",
    "force_true",
    "point_depth",
    "link_depth",
    "point_true",
    "link_true",
)


class ReplayResult(NamedTuple):
    """Result of :func:`replay_refinement` (medians over the replayed ticks).

    Attributes:
        error_m_median: refined point to the true contact point [m].
        link_accuracy: fraction of ticks whose refined link is the true one [-].
        depth_error_m_median: the camera's point to the true contact point [m].
        depth_link_accuracy: the same for the camera's link [-].
        samples: ticks measured.
        seconds: wall time of the replay [s].
        ticks: (samples,) the measured ticks' indices in the log.
        points: (samples, 3) their refined points (the camera's where none), world [m].
        links: their refined links (the camera's where none).
    """

    error_m_median: float
    link_accuracy: float
    depth_error_m_median: float
    depth_link_accuracy: float
    samples: int
    seconds: float
    ticks: np.ndarray  # (samples,)
    points: np.ndarray  # (samples, 3) [m]
    links: tuple[str, ...]


def scenario_refiner(sc: Scenario, **overrides: Any) -> ContactRefiner:
    """The refiner a run of ``sc`` builds (the world's robot base, the scenario's links and
    ``[localization]`` settings), with ``overrides`` of its arguments (e.g. the run's
    ``residual_std_nm`` from its ``metrics.json`` key ``refine_residual_std_nm``)."""
    desc = load_description(sc.robot.name, package_dirs=sc.robot.package_dirs)
    return make_refiner(sc, RobotModel(desc, WorldConfig().base_pose()), **overrides)


def replay_refinement(
    log: Mapping[str, np.ndarray],
    refiner: ContactRefiner,
    step: int = 1,
    min_force_n: float = 1.0,
    switch_test: LinkSwitchTest | None = None,
    camera_std_m: float = 0.0,
    prior_gap_scale: float = 0.0,
) -> ReplayResult:
    """Refine the camera's point of every ``step``-th logged tick with a detected contact and
    a true force over ``min_force_n`` [N], and measure both points against the truth.

    With a ``switch_test`` (e.g. :func:`~coexist.experiments.runner.make_switch_test` of the
    run's scenario) every tick the run refined is replayed, in order, as the run did (the test
    is sequential; reset where the detection ends), and the eligible ones are measured.

    Args:
        log: a run's signals (``np.load(".../log.npz")``); needs :data:`REPLAY_KEYS`.
        refiner: the refiner to replay (e.g. :func:`scenario_refiner`); its robot must be the
            logged one, placed as in the run's world.
        step: replay every ``step``-th eligible tick (>= 1; 1 with a ``switch_test``).
        min_force_n: smallest true contact force a tick needs [N].
        switch_test: the link test to replay with (None: the cheapest link every tick).
        camera_std_m: the camera's evidence as prior costs (the scenario's
            ``[localization] refine_camera_std``; :func:`~coexist.experiments.runner.
            camera_prior_costs`) from the logged ``cand_distance`` [m]; 0, or a log without
            it: none.
        prior_gap_scale: each prior's spread grows with the distance its obstacle stays from
            it (the scenario's ``[localization] refine_prior_gap_scale``;
            :func:`~coexist.experiments.runner.camera_prior_stds` of the refiner's
            ``prior_std_m``) from the logged ``cand_distance``; 0, or a log without it: the
            refiner's ``prior_std_m`` for every prior.

    Raises:
        InputError: missing signals, a log of another robot, ``step < 1`` (or > 1 with a
            switch test), or no eligible tick.
    """
    t0 = time.perf_counter()
    missing = [k for k in REPLAY_KEYS if k not in log]
    if missing:
        raise InputError(
            f"log lacks {', '.join(missing)}; a replay needs {', '.join(REPLAY_KEYS)} "
            "(the log.npz of `coexist run`)"
        )
    if int(step) < 1:
        raise InputError(f"step must be >= 1, got {step}")
    if switch_test is not None and int(step) != 1:
        raise InputError(
            f"a switch test replays every refined tick in order: step must be 1, got {step}"
        )
    q = np.asarray(log["q"], dtype=float)
    if q.ndim != 2 or q.shape[1] != refiner.robot.n:
        raise InputError(
            f"log configurations have shape {q.shape}, the refiner's robot "
            f"{refiner.robot.name} has {refiner.robot.n} joints"
        )
    depth = np.asarray(log["point_depth"], dtype=float)
    f_true = np.linalg.norm(np.asarray(log["force_true"], dtype=float), axis=1)
    detected = np.asarray(log["detected"]).astype(bool)
    refined = detected & ~np.isnan(depth[:, 0])  # the ticks the run refined
    eligible = refined & (f_true > min_force_n)
    ticks = np.flatnonzero(eligible)[:: int(step)]
    if ticks.size == 0:
        raise InputError("no logged tick has a detected contact, a camera point and a true force")
    r = np.asarray(log["r"], dtype=float)
    truth = np.asarray(log["point_true"], dtype=float)
    priors = "cand_point" in log and "cand_link" in log
    cam_d = np.asarray(log["cand_distance"], dtype=float) if "cand_distance" in log else None
    out_ticks: list[int] = []
    out_points: list[np.ndarray] = []
    out_links: list[str] = []  # "": no link
    if switch_test is not None:  # every refined tick, in order; the test reset between contacts
        switch_test.reset()
        measured = set(ticks.tolist())
        ticks = np.flatnonzero(refined | ~detected)
    for k in ticks:
        if switch_test is not None and not detected[k]:
            switch_test.reset()
            continue
        link_d = str(log["link_depth"][k]) or None
        if priors:  # the run's own priors (NaN rows: fewer candidates that tick)
            pts = np.asarray(log["cand_point"][k], dtype=float)
            keep = ~np.isnan(pts[:, 0])
            links = [str(x) or None for x in np.asarray(log["cand_link"][k])[keep]]
            costs = stds = None
            if cam_d is not None:  # (0 for either setting: the plain priors, as in the run)
                dk = cam_d[k][keep]
                costs = list(camera_prior_costs(dk[:, 0], dk[:, 1], camera_std_m))
                std = refiner.prior_std_m
                stds = list(camera_prior_stds(dk[:, 0], dk[:, 1], std, prior_gap_scale))
            ref = refiner.refine_any(
                q[k],
                r[k],
                list(pts[keep]),
                links,
                switch_test=switch_test,
                prior_costs=costs,
                prior_stds_m=stds,
            )
        else:
            ref = refiner.refine_any(q[k], r[k], [depth[k]], [link_d], switch_test=switch_test)
        if switch_test is not None and k not in measured:
            continue
        point, link = (depth[k], link_d) if ref is None else (ref.position, ref.link)
        out_ticks.append(int(k))
        out_points.append(np.asarray(point, dtype=float))
        out_links.append(link or "")
    idx = np.array(out_ticks, dtype=int)
    points = np.array(out_points).reshape(-1, 3)
    true_links = [str(x) for x in log["link_true"][idx]]
    depth_links = [str(x) for x in log["link_depth"][idx]]

    def right(links: list[str]) -> float:
        return float(np.mean([x != "" and x == t for x, t in zip(links, true_links, strict=True)]))

    return ReplayResult(
        float(np.median(np.linalg.norm(points - truth[idx], axis=1))),
        right(out_links),
        float(np.median(np.linalg.norm(depth[idx] - truth[idx], axis=1))),
        right(depth_links),
        int(idx.size),
        time.perf_counter() - t0,
        idx,
        points,
        tuple(out_links),
    )
