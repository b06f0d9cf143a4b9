"""``coexist run --seeds``: one run per seed and a summary over them; the bars."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_runner import _push, _scenario

from coexist.cli import main
from coexist.errors import ConfigError
from coexist.experiments.metrics import BARS, bars_met, meets_bar
from coexist.experiments.run import SUMMARY_KEYS, parse_seeds, run_seeds


def test_parse_seeds():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("3") == [3]
    assert parse_seeds("0, 3,7") == [0, 3, 7]
    assert parse_seeds("0-2,9") == [0, 1, 2, 9]
    for bad, match in (
        ("", "not a list of seeds"),
        ("a-b", "not a list of seeds"),
        ("4-2", "a <= b"),
        ("-1", "not a list of seeds"),
        ("0-2,2", "repeats a seed"),
    ):
        with pytest.raises(ConfigError, match=match):
            parse_seeds(bad)


def test_bars():
    good = {
        "localization.error_m_median": 0.01,
        "localization.link_accuracy_candidates": 0.97,
        "localization.link_accuracy": 0.90,  # not a bar: it counts touches of links 1-2 too
        "force.rel_error_median": 0.08,
        "task.error_m_max_relax": 0.001,
        "detection.false_alarms": 0,
    }
    assert all(bars_met(good).values())
    # link accuracy is a lower bound, the others upper ones; at the bar meets it
    key = "localization.link_accuracy_candidates"
    assert not meets_bar({**good, key: 0.94}, key)
    assert meets_bar({**good, key: 0.95}, key)
    # the link bar is over the links the localisation may report (the localisation issue's
    # touches of links 3-7): no candidate links given, no figure, no pass
    assert not meets_bar({**good, key: None}, key)
    assert "localization.link_accuracy" not in BARS
    assert meets_bar({**good, "force.rel_error_median": 0.10}, "force.rel_error_median")
    assert not meets_bar({**good, "force.rel_error_median": 0.11}, "force.rel_error_median")
    # a missing, null or NaN figure does not meet its bar (a run without a relax has no
    # task.error_m_max_relax: not a pass)
    for v in (None, math.nan):
        assert not meets_bar({**good, "task.error_m_max_relax": v}, "task.error_m_max_relax")
    assert not meets_bar({}, "localization.error_m_median")
    assert not bars_met({**good, "detection.false_alarms": 1})["detection.false_alarms"]
    assert set(bars_met(good)) == {*BARS, "detection.false_alarms"}


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    out = tmp_path_factory.mktemp("seeds")
    sc = _scenario([_push("link4", 2.0, 3.5, 12.0)], 5.0)
    return out, run_seeds(sc, out, [3, 5], progress=False)


def test_one_run_per_seed_and_a_summary(two_seeds):
    out, summary = two_seeds
    assert summary["seeds"] == [3, 5]
    assert json.loads((out / "summary.json").read_text()) == summary
    per_seed = []
    for seed, row in zip((3, 5), summary["runs"], strict=True):
        m = json.loads((out / f"seed_{seed}" / "metrics.json").read_text())
        assert m["seed"] == seed and (out / f"seed_{seed}" / "log.npz").is_file()
        assert row["states"] == [c["state"] for c in m["states"]]
        assert row["states"][:2] == ["idle", "relax"]  # a 12 N push relaxes
        for k in SUMMARY_KEYS:
            assert row[k] == m.get(k), k
        assert row["bars_met"] == bars_met(m)
        per_seed.append(m)
    # two seeds, two noise draws: the runs differ
    assert per_seed[0]["localization.error_m_median"] != per_seed[1]["localization.error_m_median"]
    for k in SUMMARY_KEYS:
        vals = [m[k] for m in per_seed if m.get(k) is not None]
        sp = summary["spread"][k]
        assert (sp["min"], sp["max"]) == (min(vals), max(vals)), k
        assert sp["median"] == pytest.approx(float(np.median(vals))), k
        if k in BARS:
            assert sp["seeds_meeting_bar"] == sum(meets_bar(m, k) for m in per_seed)
    every = sum(all(bars_met(m).values()) for m in per_seed)
    assert summary["seeds_meeting_every_bar"] == every
    assert summary["same_state_sequence"] == (
        summary["runs"][0]["states"] == summary["runs"][1]["states"]
    )


def test_cli_refuses_seed_and_seeds_together(tmp_path, capsys):
    code = main(["run", "paper", "--out", str(tmp_path), "--seed", "1", "--seeds", "0-1"])
    assert code == 2
    assert "give --seed or --seeds, not both" in capsys.readouterr().err
    code = main(["run", "paper", "--out", str(tmp_path), "--seeds", "2-1"])
    assert code == 2
    assert "a <= b" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # refused before anything ran
    with pytest.raises(ConfigError, match="at least one seed"):
        run_seeds("paper", tmp_path, [])
    with pytest.raises(ConfigError, match="duration"):
        run_seeds("paper", tmp_path / "new", [0], duration=-1.0)
    assert not (tmp_path / "new").exists()


def test_cli_runs_the_seeds_and_prints_the_spread(tmp_path, capsys):
    # a built-in name, half a second after its calibration, two seeds
    code = main(["run", "paper", "--out", str(tmp_path), "--seeds", "0-1", "--duration", "0.5"])
    assert code == 0
    text = capsys.readouterr().out
    assert "seed 0: idle;" in text and "seed 1: idle;" in text
    assert "localization.error_m_median" in text and "timing.realtime_factor" in text
    assert "of 2 seeds meet every bar; the same state sequence in all: yes" in text
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["seeds"] == [0, 1] and summary["same_state_sequence"]
    # no touch in half a second: no localisation figures, so no bar of theirs is met
    assert summary["seeds_meeting_every_bar"] == 0
    assert summary["spread"]["localization.error_m_median"]["min"] is None


def test_cli_run_prints_a_line_per_touch(tmp_path, capsys):
    # the first 4 s of paper: the light push on link 3 begins at 2.6 s
    assert main(["run", "paper", "--out", str(tmp_path), "--duration", "4"]) == 0
    text = capsys.readouterr().out
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["touches"], m["states"]
    first = m["touches"][0]
    assert "link3" in first["links"]
    line = next(x for x in text.splitlines() if x.startswith(f"  {first['t_start_s']:7.2f}-"))
    assert "link3:" in line and "relax" in line and "missed" not in line
    assert f"{100 * first['force.rel_error_median']:5.1f}" in line
    # the camera sees this push (it is on the camera's side of the arm)
    assert first["localization.camera_fraction"] > 0.9
    assert f"{100 * first['localization.camera_fraction']:5.1f}" in line
