"""The examples run and say what they claim (they are part of the docs)."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np

from conftest import real_path

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _module(name: str):  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_localize_a_touch_finds_the_hand_on_link_4() -> None:
    c, truth, _ = _module("localize_a_touch").localize_touch()
    assert c is not None and c.link == "link4"
    assert truth and {t.link for t in truth} == {"link4"}
    err = min(np.linalg.norm(c.position - t.position) for t in truth)
    assert err < 0.02  # [m]


def test_detect_contacts_in_a_real_log() -> None:
    logs = real_path("lwr4plus_free_motion")
    out = subprocess.run(
        [
            sys.executable,
            str(EXAMPLES / "detect_contacts_in_a_log.py"),
            str(logs / "m1.npz"),
            str(logs / "m2.npz"),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert out.returncode == 0, out.stderr
    assert "thresholds [Nm]:" in out.stdout
    assert "m2.npz: 0 contact event(s)" in out.stdout  # contact-free motion: no false alarm


def test_fit_a_camera_pose_recovers_the_true_pose() -> None:
    result, true, rough = _module("fit_a_camera_pose").fit()
    d, a = result.shift_from(true.pose)
    d0, _ = result.shift_from(rough.pose)
    assert d0 > 0.02  # it moved from the rough pose ...
    assert d < 0.003 and np.degrees(a) < 0.1  # ... to the true one [m], [deg]
