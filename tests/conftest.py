"""Shared fixtures: robots, worlds, and the location of the real data in ../shared/real."""

from __future__ import annotations

from pathlib import Path

import pytest

import coexist  # noqa: F401  (first: chooses MuJoCo's GL backend before anything imports mujoco)

REAL = Path(__file__).resolve().parents[2] / "shared" / "real"


def real_path(*parts: str) -> Path:
    """A file of ../shared/real, or skip the test (a user's clone does not have the folder)."""
    path = REAL.joinpath(*parts)
    if not path.exists():
        pytest.skip(f"real data {path} is absent (it ships beside the repo in ../shared/real)")
    return path


@pytest.fixture(scope="session", params=["lwr4p", "panda"])
def robot_name(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@pytest.fixture(scope="session")
def robot(robot_name: str):
    from coexist.robot import load_robot

    return load_robot(robot_name)
