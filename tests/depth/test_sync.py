"""JointHistory: interpolation at a frame's time, clear errors for stale or future times."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.depth.sync import JointHistory
from coexist.errors import CoexistError, InputError, StaleDataError


def test_interpolates_and_forgets_old_samples() -> None:
    h = JointHistory(2, capacity=10)
    for k in range(25):
        h.append(0.005 * k, [k, -2.0 * k])
    assert len(h) == 10
    assert h.span == pytest.approx((0.075, 0.12))
    np.testing.assert_allclose(h.at(0.0775), [15.5, -31.0])
    np.testing.assert_allclose(h.at(0.12), [24, -48])
    np.testing.assert_allclose(h.at(0.13), [24, -48])  # within max_lead: the newest
    with pytest.raises(StaleDataError, match="older than the joint history"):
        h.at(0.07)
    with pytest.raises(StaleDataError, match="past the newest"):
        h.at(0.2)
    assert issubclass(StaleDataError, CoexistError)


def test_bad_samples_are_refused() -> None:
    h = JointHistory(3)
    with pytest.raises(StaleDataError, match="empty"):
        h.at(0.0)
    h.append(1.0, np.zeros(3))
    with pytest.raises(InputError, match="increasing"):
        h.append(1.0, np.zeros(3))
    with pytest.raises(InputError, match=r"\(3,\)"):
        h.append(2.0, np.zeros(2))
    with pytest.raises(InputError):
        h.append(2.0, [0.0, np.nan, 0.0])
