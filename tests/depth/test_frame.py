"""DepthFrame and the depth-image input check: units, no-data values, clear errors."""

from __future__ import annotations

import numpy as np
import pytest

from coexist.depth.camera import Camera, Intrinsics
from coexist.depth.frame import DepthFrame, as_depth_image, to_millimetres
from coexist.errors import InputError

K = Intrinsics(8, 6, 10.0, 10.0, 3.5, 2.5)
CAM = Camera(K, name="test")


def test_float_and_uint16_give_the_same_metres() -> None:
    d = np.full((6, 8), 1.234, dtype=np.float32)
    d[0, 0] = np.nan
    d[1, 1] = -1.0
    d[2, 2] = np.inf
    m = as_depth_image(d, CAM)
    assert m.dtype == np.float32 and m.shape == (6, 8) and m.flags.c_contiguous
    assert m[0, 0] == 0 and m[1, 1] == 0 and m[2, 2] == 0
    mm = to_millimetres(d)
    assert mm.dtype == np.uint16 and mm[3, 3] == 1234 and mm[0, 0] == 0
    np.testing.assert_allclose(as_depth_image(mm, CAM), m, atol=1e-6)
    # the input is not modified
    assert np.isnan(d[0, 0])


@pytest.mark.parametrize(
    ("img", "words"),
    [
        (np.zeros((6, 7), np.float32), ["(6, 7)", "(6, 8)"]),
        (np.zeros((8, 6), np.float32), ["(8, 6)", "expected (6, 8)"]),
        (np.zeros((6, 8), np.int32), ["int32", "uint16"]),
        (np.zeros((6, 8, 1), np.float32), ["(6, 8, 1)"]),
        ([[0.0] * 8] * 6, ["NumPy array", "list"]),
    ],
)
def test_wrong_size_or_dtype_says_expected_and_got(img: object, words: list[str]) -> None:
    with pytest.raises(InputError) as e:
        DepthFrame(0.0, img, CAM)  # type: ignore[arg-type]
    for w in words:
        assert w in str(e.value)


def test_frame_converts_and_reports_valid_fraction() -> None:
    d = np.zeros((6, 8), np.uint16)
    d[:3] = 2000  # 2 m, inside 0.5-4.5
    d[3, :] = 5000  # 5 m: out of range
    f = DepthFrame(1.5, d, CAM)
    assert f.depth.dtype == np.float32 and f.depth[0, 0] == pytest.approx(2.0)
    assert f.valid_fraction == pytest.approx(0.5)
    with pytest.raises(InputError, match="finite"):
        DepthFrame(float("nan"), d, CAM)
    with pytest.raises(InputError, match="Camera"):
        DepthFrame(0.0, d, K)  # type: ignore[arg-type]


def test_camera_pose_must_be_rigid() -> None:
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(InputError, match="not a rigid transform"):
        Camera(K, T)
    # the arguments in the wrong order: said at once, not a TypeError inside the pose check
    with pytest.raises(InputError, match=r"intrinsics must be an Intrinsics .* got str"):
        Camera("kinect", np.eye(4))  # type: ignore[arg-type]


def test_look_at_builds_a_rigid_pose_or_says_why_it_cannot() -> None:
    from coexist.depth.camera import look_at

    eye, target = np.array([2.2, 0.0, 1.6]), np.array([-0.3, 0.0, 0.45])
    T = look_at(eye, target)
    Camera(K, T)  # rigid
    view = (target - eye) / np.linalg.norm(target - eye)
    np.testing.assert_allclose(T[:3, 2], view, atol=1e-12)  # z: the optical axis
    assert T[:3, 1] @ [0, 0, 1] < 0  # image y down: world up is -y
    for args, words in (
        ((eye, eye), "same point"),  # was a NaN pose and a RuntimeWarning
        (([0, 0, 2], [0, 0, 0]), "parallel to up"),
        ((eye, target, (0, 0, 0)), "parallel to up"),
        (([0, np.nan, 1], target), "eye must be 3 finite"),
        ((eye, [0, 0]), "target must be 3 finite"),
    ):
        with pytest.raises(InputError, match=words):
            look_at(*args)
