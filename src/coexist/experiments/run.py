"""``coexist run``: simulate a scenario and write metrics, the log, Fig. 5 and snapshots; with
several seeds, one folder per seed and a summary over them."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coexist._paths import output_dir
from coexist.errors import ConfigError
from coexist.experiments.metrics import RUN_BARS, bars_met, compute_metrics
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


#: the metrics a multi-seed summary gives per seed and as min / median / max over the seeds
SUMMARY_KEYS = (
    *RUN_BARS,
    "localization.link_accuracy",
    "detection.missed",
    "force.residual_rel_error_median",
    "timing.realtime_factor",
)


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-4"`` (a range, both ends included), ``"0,3,7"`` or a mix (``"0-2,9"``).

    Raises:
        ConfigError: an empty or malformed list, a descending range, a negative or repeated
            seed.
    """
    seeds: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            a = int(lo)
            b = int(hi) if sep else a
        except ValueError:
            raise ConfigError(
                f"seeds: {text!r} is not a list of seeds (e.g. '0-4', '0,3,7', '0-2,9')"
            ) from None
        if a < 0 or b < a:
            raise ConfigError(f"seeds: {part!r} must be a seed >= 0 or a range 'a-b' with a <= b")
        seeds.extend(range(a, b + 1))
    if len(set(seeds)) != len(seeds):
        raise ConfigError(f"seeds: {text!r} repeats a seed")
    return seeds


def run_seeds(
    scenario: str | Path | Scenario,
    out: str | Path,
    seeds: Sequence[int],
    duration: float | None = None,
    progress: bool | None = None,
    stop: StopSignal | None = None,
) -> dict[str, Any]:
    """:func:`run` once per seed into ``out/seed_N``, and ``out/summary.json`` over them.

    The closed loop is chaotic at the contacts (a last-bit change grows into another
    trajectory), so a scenario's metrics are a spread over seeds more than a figure; the summary
    gives, per seed, the state sequence, the :data:`SUMMARY_KEYS` and which bars
    (:func:`~coexist.experiments.metrics.bars_met`) it meets, and over the seeds each key's
    min / median / max and how many seeds meet its bar.

    A run stopped early (``stop``, Ctrl-C) ends the series; the summary holds the seeds run.

    Raises:
        ConfigError: a bad scenario, an empty ``seeds``, a bad ``duration`` [s].
        InputError: ``out`` is a file or cannot be made.
    """
    if not seeds:
        raise ConfigError("seeds: give at least one seed")
    if duration is not None:  # refused before a folder is made
        duration = check_duration(duration)
    sc = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    folder = output_dir(out)
    rows: list[dict[str, Any]] = []
    for seed in seeds:
        m = run(
            sc, folder / f"seed_{seed}", seed=seed, duration=duration, progress=progress, stop=stop
        )
        met = bars_met(m)
        rows.append(
            {
                "seed": seed,
                "states": [c["state"] for c in m["states"]],
                **{k: m.get(k) for k in SUMMARY_KEYS},
                "bars_met": met,
                "meets_every_bar": all(met.values()),
                **({"stopped_at_s": m["stopped_at_s"]} if "stopped_at_s" in m else {}),
            }
        )
        if "stopped_at_s" in m:
            break
    spread: dict[str, dict[str, float | int | None]] = {}
    for k in SUMMARY_KEYS:
        vals = [float(r[k]) for r in rows if r[k] is not None and math.isfinite(r[k])]
        spread[k] = {
            "min": min(vals) if vals else None,
            "median": float(np.median(vals)) if vals else None,
            "max": max(vals) if vals else None,
        }
        if k in RUN_BARS:
            spread[k]["seeds_meeting_bar"] = sum(r["bars_met"][k] for r in rows)
    summary = {
        "scenario": sc.name,
        "seeds": [r["seed"] for r in rows],
        "bars": RUN_BARS,
        "seeds_meeting_every_bar": sum(r["meets_every_bar"] for r in rows),
        "same_state_sequence": all(r["states"] == rows[0]["states"] for r in rows),
        "spread": spread,
        "runs": rows,
    }
    (folder / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary
