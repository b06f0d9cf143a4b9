"""``coexist run``: simulate a scenario and write metrics, the log, Fig. 5 and snapshots."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from coexist._paths import output_dir
from coexist.experiments.metrics import compute_metrics
from coexist.experiments.plots import plot_fig5, plot_snapshots
from coexist.experiments.runner import RunResult, StopSignal, make_cameras, run_scenario
from coexist.sim.scenario import Scenario, check_duration, load_scenario


def write_outputs(res: RunResult, out: Path) -> dict[str, Any]:
    out = output_dir(out)
    metrics = compute_metrics(
        res.log, res.wall_s, res.contact_ms, res.control_ms, candidate_links=res.candidate_links
    )
    metrics["timing.warm_up_s"] = res.warm_up_s
    metrics["scenario"] = res.scenario.name
    metrics["seed"] = res.scenario.seed
    metrics["thresholds_nm"] = res.thresholds.tolist()
    if res.refine_residual_std is not None:  # what the refiner weighed the residual with
        metrics["refine_residual_std_nm"] = res.refine_residual_std.tolist()
    metrics["snapshots"] = [{"t": round(s["t"], 3), "state": s["state"]} for s in res.snapshots]
    metrics["cameras"] = res.cameras
    if res.identification is not None:
        metrics["identification"] = res.identification.as_dict()
    if res.stopped_at_s is not None:  # Ctrl-C: the metrics are of the part simulated
        metrics["stopped_at_s"] = res.stopped_at_s
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log = dict(res.log)
    log["link_names"] = np.array(res.link_names)
    log["state_names"] = np.array(["idle", "relax", "abort", "safe_stop"])
    np.savez_compressed(out / "log.npz", **log)  # type: ignore[arg-type]
    plot_fig5(res.log, out / "fig5.png", f"{res.scenario.name} (seed {res.scenario.seed})")
    plot_snapshots(res.snapshots, make_cameras(res.scenario)[0], out / "snapshots.png")
    return metrics


def run(
    scenario: str | Path | Scenario,
    out: str | Path,
    seed: int | None = None,
    duration: float | None = None,
    progress: bool | None = None,
    stop: StopSignal | None = None,
) -> dict[str, Any]:
    """Load, simulate and write a scenario into the folder ``out``; returns the metrics.

    ``stop`` (or Ctrl-C): end the run early and write what it simulated (see
    :func:`~coexist.experiments.runner.run_scenario`; the metrics then hold ``stopped_at_s``).

    Raises:
        ConfigError: a bad scenario, ``seed`` or ``duration`` [s].
        InputError: ``out`` is a file or cannot be made (checked before the run starts).
    """
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if seed is not None:
        sc = sc.with_(seed=seed)
    if duration is not None:
        duration = check_duration(duration)
    folder = output_dir(out)
    res = run_scenario(sc, duration=duration, progress=progress, stop=stop)
    return write_outputs(res, folder)
