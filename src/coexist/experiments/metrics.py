"""Metrics of a run against the simulator's ground truth (the keys of ``metrics.json``).

Keys (stable; units in the names):
- ``detection.delay_ms_median``: median over true contact events of (first detection - true
  onset) [ms]; a true contact event is a stretch with ``|F_true| > contact_threshold_n`` lasting
  at least 20 ms (gaps under 0.1 s merged).
- ``detection.false_alarms``: detection onsets with no true contact within the preceding
  0.1 s or during the detection.
- ``detection.missed``: true contact events never detected while they last.
- ``localization.error_m_median``, ``localization.error_m_p95``: distance from the estimated
  contact point to the nearest of the true contacts [m] over ticks with a true contact that is
  detected and an estimated point (SPEC section 3: the contact point is taken when the residual
  detects a contact; a contact never detected counts in ``detection.missed``). One true
  contact: its position; a hand or a box on two links at once is one contact, Remark 2, and
  either touch point is right.
- ``localization.link_accuracy``: fraction of those ticks whose estimated link is touched.
- ``localization.link_accuracy_candidates``: the same over the ticks whose true contact's
  main link (``link_true``: the link most of its force is on) is one the localisation may
  report (``candidate_links``; the paper leaves out links 1-2, which cannot move the contact
  point away), with ``localization.non_candidate_fraction`` the share of the ticks left out;
  both null when the candidate links are not given.
- ``localization.depth_only_error_m_median``, ``localization.depth_only_link_accuracy``: the
  same for the depth-space point alone (the paper's), before the residual refines it
  (``[localization] residual_refine``; equal to the above when it is off).
- ``force.error_n_median``, ``force.rel_error_median``: ``|F_est - F_true|`` [N] and relative,
  over ticks where the contact is detected, a point is estimated and ``|F_true| > 2 N``.
- ``force.rel_error_observable_median``: the same between the parts of the estimated and the
  true force that the contact Jacobian can observe (projections on the observable subspace;
  SPEC section 2: only components outside the null space of ``J_c^T`` are observable, e.g. on
  the LWR4+'s link 3).
- ``force.rel_error_eq5_median``: ``force.rel_error_median`` of SPEC eq. 5's minimum-norm
  force at the estimated point, before the force prior (``[observer] force_prior``) fills in
  what it cannot observe; the same figure when there is no prior; null for older logs.
- ``force.rel_error_true_point_median``: the relative error of SPEC eq. 5 evaluated at the
  true contact (its main link and force-weighted point) with the same residual, on the same
  ticks: the share of the force error that no localisation removes (unobservable directions,
  the observer's lag and noise); null for logs without ``force_true_point``.
- ``force.residual_error_nm_median``, ``force.residual_rel_error_median``: the force's
  residual (``r_force``) against the true external joint torque ``sum J_c^T F`` of MuJoCo's
  contacts (``tau_ext_true``), ``|r - tau_ext|`` [Nm] and relative, on the same ticks: the
  share of the force error that is the observer's (its lag, the joint sensors' noise, the
  model), before any contact point or Jacobian; null for logs without ``tau_ext_true``.
- ``force.rel_error_full_rank_median``: ``force.rel_error_median`` over the ticks whose true
  contact Jacobian has full rank (3 observable force directions, as in the observer's
  validation on links 4-7), with ``force.full_rank_fraction`` the share of those ticks.
- ``force.rel_error_median_by_link``: ``force.rel_error_median`` per touched link (the true
  contact's main link), ``{link: median}``: the run's median mixes its contacts by their
  number of ticks, and the links differ (on the LWR4+'s link 3 eq. 5 cannot see the force
  along the line through the shoulder).
- ``touches``: one entry per true contact event (as ``detection.missed`` counts them), in time
  order, saying where a run's figures come from (a run's median mixes its touches by their
  number of ticks): ``t_start_s``, ``t_end_s``; ``links`` (``{link: ticks}`` of the true
  contact's main link over its ticks in contact); ``states`` (the controller states during
  it); ``detected``; ``force_n_median`` (the true force over its ticks in contact [N]); and over
  the event's ticks, selected as above,
  ``localization.error_m_median``, ``localization.link_accuracy``,
  ``force.rel_error_median``, ``force.rel_error_eq5_median``,
  ``force.rel_error_true_point_median`` and ``force.residual_rel_error_median`` (null where the
  event has no such tick, or the log lacks the signal).
- ``control.chatter_ticks``: control periods in which some joint's command reverses: its
  changes into and out of the period have opposite signs and both exceed
  :data:`CHATTER_RAD_S` (a 100 rad/s^2 swing each way at 200 Hz); 0 when the contact loop is
  stable (``[controller] force_filter_hz``).
- ``task.error_m_max_idle``, ``task.error_m_max_relax``: largest end-effector path error in
  those states [m], away from a resume (a return to idle) by 1 s: a relax that begins while
  the arm is still blending back onto its path after an abort inherits that path error (idle:
  also after the first second). ``task.error_m_max_relax_all``: the same over every relax
  tick.
- ``states``: list of ``{t, state}`` at each change of controller state.
- ``cameras`` (written by ``coexist run``): per camera, ``name``, ``fitted``, and the error of
  the pose the localisation used against the simulated camera's: ``initial_error_m``,
  ``initial_error_rad`` (the scenario's ``pose_error``), ``error_m``, ``error_rad`` (after
  ``fit_pose``'s fit, with its ``fit_iou`` and ``fit_seconds``; else the same).
- ``timing.contact_ms_median``, ``timing.control_ms_median``: wall time per call [ms] (a
  contact point estimate with its refinement, made while a contact is detected unless
  ``[localization] when = "always"``; a controller step);
  ``timing.realtime_factor``: simulated / wall time (of the timed loop: not the setup, nor
  ``timing.warm_up_s``, the seconds spent before it building the compiled kernels or loading
  them from numba's cache, tens of seconds on the first run after installing, else under
  one; written by ``coexist run``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from coexist.control.contact_controller import ControlState

STATES = list(ControlState)

#: the bars of the paper's experiment (issue 6, from the observer, localisation and controller
#: issues): upper bounds, except the link accuracy, a lower one. The link accuracy's bar is the
#: localisation issue's, for touches of the links the localisation may report (links 3-7 of
#: the LWR4+): ``localization.link_accuracy_candidates``, which leaves out the ticks whose
#: contact is mainly on a link the paper excludes (a box wedged on link 2 has no right answer
#: there); ``localization.link_accuracy`` counts every tick and stays in ``metrics.json``
BARS: dict[str, float] = {
    "localization.error_m_median": 0.02,
    "localization.link_accuracy_candidates": 0.95,
    "force.rel_error_median": 0.10,
    "task.error_m_max_relax": 0.005,
}
#: the bars of a run: :data:`BARS` and no false alarm (an upper bound of 0)
RUN_BARS: dict[str, float] = {**BARS, "detection.false_alarms": 0}
_LOWER_BOUNDS = frozenset({"localization.link_accuracy_candidates"})


def meets_bar(metrics: dict[str, Any], key: str) -> bool:
    """Whether ``metrics[key]`` meets its bar in :data:`RUN_BARS` (a missing, null or NaN value
    does not)."""
    v = metrics.get(key)
    if v is None or not np.isfinite(v):
        return False
    bar = RUN_BARS[key]
    return bool(v >= bar if key in _LOWER_BOUNDS else v <= bar)


def bars_met(metrics: dict[str, Any]) -> dict[str, bool]:
    """Each bar of :data:`RUN_BARS` met or not."""
    return {key: meets_bar(metrics, key) for key in RUN_BARS}


#: change of a joint's command [rad/s] into and out of a control period over which a reversal
#: counts in ``control.chatter_ticks``
CHATTER_RAD_S = 0.5


def chatter_ticks(dq_cmd: np.ndarray, threshold: float = CHATTER_RAD_S) -> int:
    """Periods of the (T, n) command [rad/s] where a joint's change reverses, both over
    ``threshold`` [rad/s] (``control.chatter_ticks``)."""
    if len(dq_cmd) < 3:
        return 0
    d = np.diff(dq_cmd, axis=0)
    rev = (d[1:] * d[:-1] < 0.0) & (np.minimum(np.abs(d[1:]), np.abs(d[:-1])) > threshold)
    return int(np.count_nonzero(rev.any(axis=1)))


def contact_events(
    t: np.ndarray, active: np.ndarray, min_len_s: float = 0.02, merge_gap_s: float = 0.1
) -> list[tuple[float, float]]:
    """Intervals [s] where ``active`` (N,) bool holds, short gaps merged, short blips dropped."""
    events: list[list[float]] = []
    start = None
    for k in range(len(t)):
        if active[k] and start is None:
            start = t[k]
        if not active[k] and start is not None:
            events.append([start, t[k]])
            start = None
    if start is not None:
        events.append([start, t[-1]])
    merged: list[list[float]] = []
    for e in events:
        if merged and e[0] - merged[-1][1] < merge_gap_s:
            merged[-1][1] = e[1]
        else:
            merged.append(e)
    return [(a, b) for a, b in merged if b - a >= min_len_s]


def state_changes(t: np.ndarray, state: np.ndarray) -> list[dict[str, Any]]:
    out = []
    prev = None
    for k in range(len(t)):
        if state[k] != prev:
            out.append({"t": round(float(t[k]), 3), "state": STATES[int(state[k])].value})
            prev = state[k]
    return out


def compute_metrics(
    log: dict[str, np.ndarray],
    wall_s: float,
    contact_ms: list[float],
    control_ms: list[float],
    contact_threshold_n: float = 1.0,
    candidate_links: tuple[str, ...] | list[str] = (),
) -> dict[str, Any]:
    t = log["t"]
    f_true = np.linalg.norm(log["force_true"], axis=1)
    true_events = contact_events(t, f_true > contact_threshold_n)
    det = log["detected"].astype(bool)
    det_events = contact_events(t, det, min_len_s=0.0, merge_gap_s=0.0)
    delays, missed = [], 0
    for a, b in true_events:
        on = np.flatnonzero(det & (t >= a - 0.1) & (t <= b))
        if on.size == 0:
            missed += 1
            continue
        delays.append(max(0.0, float(t[on[0]] - a)))
    false_alarms = 0
    for a, b in det_events:
        window = (t >= a - 0.1) & (t <= b)
        if not np.any(f_true[window] > 0.5 * contact_threshold_n):
            false_alarms += 1
    has_point = ~np.isnan(log["point_est"][:, 0])
    in_contact = f_true > contact_threshold_n
    sel = det & has_point & in_contact
    loc_err = log["point_error"][sel]
    link_ok = log["link_touched"][sel].astype(bool)
    cand_ok: np.ndarray | None = None
    non_candidate: float | None = None
    if candidate_links and "link_true" in log:
        on_candidate = np.isin(np.asarray(log["link_true"])[sel], list(candidate_links))
        cand_ok = link_ok[on_candidate]
        non_candidate = float(1.0 - on_candidate.mean()) if on_candidate.size else None
    depth_err = log["point_error_depth"][sel]
    depth_ok = log["link_touched_depth"][sel].astype(bool)
    fsel = det & has_point & (f_true > 2.0)
    # per tick (T,): each force error relative to the truth (NaN where it has no meaning); the
    # run's figures take the force ticks, the touches' their own share of them
    rel = _relative_errors(log, f_true)
    ferr = np.linalg.norm(log["force_est"][fsel] - log["force_true"][fsel], axis=1)
    frel = rel["force.rel_error_median"][fsel]
    obs_rel = []
    for k in np.flatnonzero(fsel):
        B = log["force_obs_basis"][k]  # (3, 3), columns beyond the rank are zero
        F = log["force_true"][k]
        Fo = B @ (B.T @ F)
        n = float(np.linalg.norm(Fo))
        if n > 1.0:  # the estimate's observable part against the truth's
            Fe = B @ (B.T @ log["force_est"][k])
            obs_rel.append(float(np.linalg.norm(Fe - Fo)) / n)
    eq5 = rel["force.rel_error_eq5_median"]  # None: logs from before the force prior
    eq5_rel = [] if eq5 is None else list(eq5[fsel])
    true_point_rel: list[float] = []
    full_rank_rel: list[float] = []
    has_true_point = "force_true_point" in log  # logs from before it was recorded lack it
    if has_true_point:
        e_tp = rel["force.rel_error_true_point_median"][fsel]
        true_point_rel = list(e_tp[np.isfinite(e_tp)])
        full_rank_rel = list(frel[log["force_true_rank"][fsel] == 3])
    res_err: list[float] = []
    res_rel: list[float] = []
    if "tau_ext_true" in log:  # logs from before it was recorded lack it
        d_tau = np.linalg.norm(log["r_force"][fsel] - log["tau_ext_true"][fsel], axis=1)
        res_err = list(d_tau)
        e_res = rel["force.residual_rel_error_median"][fsel]
        res_rel = list(e_res[np.isfinite(e_res)])
    touches = _touches(log, true_events, sel, fsel, f_true, contact_threshold_n, rel)
    by_link: dict[str, float] = {}
    if "link_true" in log:
        links = np.asarray(log["link_true"])[fsel]
        for name in sorted({str(x) for x in links} - {""}):
            by_link[name] = float(np.median(frel[links == name]))
    state = log["state"]
    idle_code, relax_code = STATES.index(ControlState.IDLE), STATES.index(ControlState.RELAX)
    # ticks away from a return to idle (the resume blend, whose path error is the abort's);
    # idle ones also away from the start
    resumed = np.zeros_like(det)
    for ch in state_changes(t, state):
        if ch["state"] == ControlState.IDLE.value:
            resumed |= (t >= ch["t"]) & (t < ch["t"] + 1.0)
    idle = (state == idle_code) & ~resumed & (t > 1.0)
    relax_all = state == relax_code
    relax = relax_all & ~resumed
    te = log["task_error"]

    def med(x: Any) -> float | None:
        return float(np.median(x)) if len(x) else None

    def mx(x: Any) -> float | None:
        return float(np.max(x)) if len(x) else None

    duration = float(t[-1] - t[0] + (t[1] - t[0] if len(t) > 1 else 0.0))
    return {
        "detection.delay_ms_median": None if not delays else 1e3 * float(np.median(delays)),
        "detection.false_alarms": false_alarms,
        "detection.missed": missed,
        "detection.true_events": len(true_events),
        "localization.error_m_median": med(loc_err),
        "localization.error_m_p95": float(np.percentile(loc_err, 95)) if loc_err.size else None,
        "localization.link_accuracy": float(link_ok.mean()) if link_ok.size else None,
        "localization.link_accuracy_candidates": (
            float(cand_ok.mean()) if cand_ok is not None and cand_ok.size else None
        ),
        "localization.non_candidate_fraction": non_candidate,
        "localization.samples": int(sel.sum()),
        "localization.depth_only_error_m_median": med(depth_err),
        "localization.depth_only_link_accuracy": float(depth_ok.mean()) if depth_ok.size else None,
        "force.error_n_median": med(ferr),
        "force.rel_error_median": med(frel),
        "force.rel_error_observable_median": med(obs_rel),
        "force.rel_error_eq5_median": med(eq5_rel),
        "force.rel_error_true_point_median": med(true_point_rel),
        "force.residual_error_nm_median": med(res_err),
        "force.residual_rel_error_median": med(res_rel),
        "force.rel_error_full_rank_median": med(full_rank_rel),
        "force.full_rank_fraction": (
            len(full_rank_rel) / int(fsel.sum()) if has_true_point and fsel.any() else None
        ),
        "force.samples": int(fsel.sum()),
        "force.rel_error_median_by_link": by_link,
        "touches": touches,
        "control.chatter_ticks": chatter_ticks(log["dq_cmd"]) if "dq_cmd" in log else None,
        "task.error_m_max_idle": mx(te[idle]),
        "task.error_m_max_relax": mx(te[relax]),
        "task.error_m_max_relax_all": mx(te[relax_all]),
        "states": state_changes(t, state),
        "timing.contact_ms_median": med(contact_ms),
        "timing.control_ms_median": med(control_ms),
        "timing.realtime_factor": duration / wall_s if wall_s > 0 else None,
        "timing.wall_s": wall_s,
        "duration_s": duration,
    }


def _relative_errors(log: dict[str, np.ndarray], f_true: np.ndarray) -> dict[str, Any]:
    """Per tick (T,), each force error of ``metrics.json`` relative to the truth, keyed by its
    metric: the estimate's, eq. 5's and eq. 5's at the true contact against ``f_true`` (T,)
    [N], the residual's against ``tau_ext_true``; NaN where the truth is 0 or the signal NaN,
    None for a signal the log lacks."""
    F = log["force_true"]
    with np.errstate(divide="ignore", invalid="ignore"):

        def against_force(key: str) -> np.ndarray | None:
            if key not in log:
                return None
            e = np.linalg.norm(log[key] - F, axis=1) / f_true
            return np.where(f_true > 0, e, np.nan)

        residual = None
        if "tau_ext_true" in log:
            n_tau = np.linalg.norm(log["tau_ext_true"], axis=1)
            d_tau = np.linalg.norm(log["r_force"] - log["tau_ext_true"], axis=1)
            residual = np.where(n_tau > 0, d_tau / n_tau, np.nan)
        return {
            "force.rel_error_median": against_force("force_est"),
            "force.rel_error_eq5_median": against_force("force_est_eq5"),
            "force.rel_error_true_point_median": against_force("force_true_point"),
            "force.residual_rel_error_median": residual,
        }


def _touches(
    log: dict[str, np.ndarray],
    events: list[tuple[float, float]],
    sel: np.ndarray,
    fsel: np.ndarray,
    f_true: np.ndarray,
    contact_threshold_n: float,
    rel: dict[str, np.ndarray | None],
) -> list[dict[str, Any]]:
    """The ``touches`` of :func:`compute_metrics`: per true contact event, its figures over its
    own ticks (``sel``: the localisation's ticks, ``fsel``: the force's, (T,) bool each;
    ``f_true`` (T,) the true force [N], in contact over ``contact_threshold_n`` [N]; ``rel``:
    :func:`_relative_errors`)."""
    t = log["t"]
    links = np.asarray(log["link_true"]).astype(str) if "link_true" in log else np.full(len(t), "")
    det = log["detected"].astype(bool)
    ok = log["link_touched"].astype(bool)
    # logs from before the localisation's status was recorded lack it
    seen = np.asarray(log["loc_status"]).astype(str) == "ok" if "loc_status" in log else None

    def median_over(x: np.ndarray | None, mask: np.ndarray) -> float | None:
        if x is None:
            return None
        v = x[mask]
        v = v[np.isfinite(v)]
        return float(np.median(v)) if v.size else None

    def share_over(x: np.ndarray | None, mask: np.ndarray) -> float | None:
        """The share of ``mask``'s ticks where ``x`` (bool) holds; None: no tick, or no ``x``."""
        return float(x[mask].mean()) if x is not None and np.any(mask) else None

    out = []
    for a, b in events:
        # an event ends at its first tick out of contact (or at the log's last)
        m = (t >= a) & ((t < b) | (b >= t[-1]))
        on = m & (f_true > contact_threshold_n)
        names, counts = np.unique(links[on], return_counts=True)
        entry: dict[str, Any] = {
            "t_start_s": round(float(a), 3),
            "t_end_s": round(float(b), 3),
            "links": {str(k): int(c) for k, c in zip(names, counts, strict=True) if k},
            "states": [c["state"] for c in state_changes(t[m], log["state"][m])],
            "detected": bool(np.any(det[m])),
            "force_n_median": median_over(f_true, on),
            "localization.error_m_median": median_over(log["point_error"], m & sel),
            "localization.link_accuracy": share_over(ok, m & sel),
            # of its detected ticks in contact, the share whose localisation had a camera point
            # (a touch hidden from every camera: 0; the controller stops once its last point is
            # older than point_timeout)
            "localization.camera_fraction": share_over(seen, m & on & det),
        }
        for key, x in rel.items():
            entry[key] = median_over(x, m & fsel)
        out.append(entry)
    return out
