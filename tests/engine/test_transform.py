"""The matrices against the formulas of the gluLookAt and gluPerspective manual pages."""

import math

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from relief.engine.transform import frustum_planes, look_at, orbit_angles, orbit_position, perspective

coord = st.floats(-1000, 1000, allow_nan=False)
vec = st.tuples(coord, coord, coord).map(np.array)


def glu_look_at(eye, center, up):
    # gluLookAt(3G): F = center - eye, f = F/|F|, s = f x up', u = s' x f (s' = s/|s|),
    # M = [[s', 0], [u, 0], [-f, 0], [0, 0, 0, 1]] then translate by -eye.
    f = (center - eye) / np.linalg.norm(center - eye)
    up_n = up / np.linalg.norm(up)
    s = np.cross(f, up_n)
    s_n = s / np.linalg.norm(s)
    u = np.cross(s_n, f)
    m = np.array([[*s_n, 0], [*u, 0], [*(-f), 0], [0, 0, 0, 1.0]])
    t = np.eye(4)
    t[:3, 3] = -eye
    return m @ t


def glu_perspective(fovy, aspect, z_near, z_far):
    f = 1 / math.tan(math.radians(fovy) / 2)  # cotangent(fovy / 2)
    return np.array([
        [f / aspect, 0, 0, 0],
        [0, f, 0, 0],
        [0, 0, (z_far + z_near) / (z_near - z_far), 2 * z_far * z_near / (z_near - z_far)],
        [0, 0, -1, 0],
    ])


@given(vec, vec, vec)
def test_look_at_equals_glu(eye, center, up):
    d = center - eye
    assume(np.linalg.norm(d) > 1e-3 and np.linalg.norm(up) > 1e-3)
    assume(np.linalg.norm(np.cross(d / np.linalg.norm(d), up / np.linalg.norm(up))) > 1e-3)
    np.testing.assert_allclose(look_at(eye, center, up), glu_look_at(eye, center, up), atol=1e-9, rtol=1e-9)


@given(st.floats(1, 179), st.floats(0.1, 10), st.floats(0.01, 10), st.floats(11, 1e5))
def test_perspective_equals_glu(fovy, aspect, near, far):
    np.testing.assert_allclose(perspective(fovy, aspect, near, far), glu_perspective(fovy, aspect, near, far), rtol=1e-12)


def test_camera_conventions_x_right_y_up_no_mirroring():
    view = look_at([0, 0, 10], [0, 0, 0], [0, 1, 0])
    proj = perspective(60, 1.0, 0.1, 100)
    clip = proj @ view @ np.array([1.0, 2.0, 0.0, 1.0])
    ndc = clip[:3] / clip[3]
    assert ndc[0] > 0 and ndc[1] > 0  # +x is right, +y is up when looking down -z
    assert -1 < ndc[2] < 1
    assert clip[3] == pytest.approx(10.0)  # w is the view-space distance


def test_look_at_with_up_parallel_to_view_is_finite():
    m = look_at([5, 100, 5], [5, 0, 5], [0, 1, 0])
    assert np.isfinite(m).all()
    np.testing.assert_allclose(m[:3, :3] @ m[:3, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(m[2, :3], [0, 1, 0], atol=1e-12)  # still looking straight down


def test_bad_lens_and_degenerate_view_raise():
    with pytest.raises(ValueError):
        perspective(60, 1.0, 10.0, 1.0)
    with pytest.raises(ValueError):
        look_at([1, 1, 1], [1, 1, 1], [0, 1, 0])


def test_frustum_planes_classify_points():
    clip_from_world = perspective(60, 4 / 3, 1.0, 100.0) @ look_at([0, 0, 0], [0, 0, -1], [0, 1, 0])
    planes = frustum_planes(clip_from_world)
    inside = np.array([0.0, 0.0, -10.0, 1.0])
    behind = np.array([0.0, 0.0, 5.0, 1.0])
    too_far = np.array([0.0, 0.0, -200.0, 1.0])
    left = np.array([-100.0, 0.0, -10.0, 1.0])
    assert (planes @ inside >= 0).all()
    for p in (behind, too_far, left):
        assert (planes @ p < 0).any()


@given(st.floats(0.1, 1e4), st.floats(-3.1, 3.1), st.floats(-1.5, 1.5))
def test_orbit_round_trip(distance, yaw, pitch):
    target = np.array([3.0, -2.0, 7.0])
    d, y, p = orbit_angles(orbit_position(target, distance, yaw, pitch), target)
    assert d == pytest.approx(distance, rel=1e-9)
    assert p == pytest.approx(pitch, abs=1e-6)
    if abs(math.cos(pitch)) > 1e-3:
        assert math.cos(y - yaw) == pytest.approx(1.0, abs=1e-6)
