"""Geometry: hand-computed values, properties (hypothesis) and a cross-check against pycolmap."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lsi_tools.core import geometry as g
from lsi_tools.core import interpolate as ip

S = np.sqrt(0.5)
RZ90 = np.array([[S, 0.0, 0.0, S]])  # 90 deg about z, written out by hand


def unit_quats(n=None):
    n = st.integers(1, 8) if n is None else n
    return n.flatmap(lambda k: arrays(np.float64, (k, 4), elements=st.floats(-1, 1)).filter(
        lambda a: np.all(np.linalg.norm(a, axis=1) > 1e-3))).map(g.quat_normalize)


def vecs(k):
    return arrays(np.float64, (k, 3), elements=st.floats(-100, 100))


def test_hand_values_rotation_about_z():
    r = g.quat_to_matrix(RZ90)[0]
    np.testing.assert_allclose(r, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    np.testing.assert_allclose(g.quat_rotate(RZ90, [[1.0, 0, 0]]), [[0, 1, 0]], atol=1e-15)
    np.testing.assert_allclose(g.matrix_to_quat(r), RZ90, atol=1e-15)


def test_canonical_sign_and_w_zero_tie_break():
    q = g.quat_canonical([[-0.5, 0.5, 0.5, 0.5], [0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -0.6, 0.8]])
    np.testing.assert_array_equal(q, [[0.5, -0.5, -0.5, -0.5], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.6, -0.8]])


def test_matrix_to_quat_half_turns():
    # 180 deg rotations have w = 0: every Shepperd branch but the trace one must handle them.
    for axis in np.eye(3):
        r = 2 * np.outer(axis, axis) - np.eye(3)
        q = g.matrix_to_quat(r)[0]
        np.testing.assert_allclose(np.abs(q[1:]), axis, atol=1e-15)
        assert q[0] == 0.0


@settings(max_examples=200, deadline=None)
@given(unit_quats())
def test_quat_matrix_round_trip(q):
    back = g.matrix_to_quat(g.quat_to_matrix(q))
    assert np.all(back[:, 0] >= 0)
    # Same rotation: equal up to the sign of the whole quaternion (w near 0 may pick either).
    err = np.minimum(np.abs(back - q).max(1), np.abs(back + q).max(1))
    assert err.max() < 1e-12


@settings(max_examples=200, deadline=None)
@given(unit_quats(st.just(5)), vecs(5), unit_quats(st.just(5)), vecs(5))
def test_compose_invert_round_trip(qa, ta, qb, tb):
    qi, ti = g.invert(qa, ta)
    q_id, t_id = g.compose(qa, ta, qi, ti)
    np.testing.assert_allclose(q_id, np.tile([1.0, 0, 0, 0], (5, 1)), atol=1e-12)
    np.testing.assert_allclose(t_id, 0.0, atol=1e-12)
    # (a * b) applied to a point equals a applied to (b applied to the point).
    qc, tc = g.compose(qa, ta, qb, tb)
    p = np.array([[0.3, -1.2, 2.5]])
    via_c = g.quat_rotate(qc, np.repeat(p, 5, 0)) + tc
    via_ab = g.quat_rotate(qa, g.quat_rotate(qb, np.repeat(p, 5, 0)) + tb) + ta
    np.testing.assert_allclose(via_c, via_ab, atol=1e-10)


def test_orthonormalize_reports_deviation():
    r = np.eye(3)[None].repeat(2, 0)
    r[1, 0, 1] = 1.5e-4  # a 7-Scenes-sized defect
    rot, dev = g.orthonormalize(r)
    assert dev[0] == 0.0
    assert 0.5e-4 < dev[1] < 1.5e-4 + 1e-12
    np.testing.assert_allclose(rot[1] @ rot[1].T, np.eye(3), atol=1e-15)
    _, dev_ref = g.orthonormalize(np.diag([1.0, 1.0, -1.0]))
    assert dev_ref[0] == np.inf  # a reflection is not a near-rotation


def test_rotation_and_position_error():
    q0 = np.array([[1.0, 0, 0, 0]])
    q10 = np.array([[np.cos(np.radians(5)), 0, np.sin(np.radians(5)), 0]])  # 10 deg about y
    np.testing.assert_allclose(g.rotation_error_deg(q0, q10), [10.0], atol=1e-12)
    np.testing.assert_allclose(g.rotation_error_deg(q10, -q10), [0.0], atol=1e-12)  # sign does not matter
    tiny = np.array([[np.cos(1e-10), np.sin(1e-10), 0, 0]])
    np.testing.assert_allclose(g.rotation_error_deg(q0, tiny), [np.degrees(2e-10)], rtol=1e-6)
    assert g.position_error([[0, 0, 0]], [[3.0, 4.0, 0]])[0] == 5.0


def test_interpolation_at_and_between_samples():
    times = np.array([0.0, 1.0, 3.0])
    q = np.array([[1.0, 0, 0, 0], RZ90[0], [0.0, 0, 0, 1.0]])  # 0, 90, 180 deg about z
    c = np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 2.0, 0]])
    res = ip.interpolate_trajectory(times, q, c, [0.0, 0.5, 1.0, 2.0, 3.0])
    assert res.valid.all()
    np.testing.assert_array_equal(res.q[[0, 2, 4]], g.quat_canonical(q))  # exact at samples
    np.testing.assert_array_equal(res.centre[[0, 2, 4]], c)
    half45 = [np.cos(np.radians(22.5)), 0, 0, np.sin(np.radians(22.5))]  # 45 deg about z
    np.testing.assert_allclose(res.q[1], half45, atol=1e-15)
    np.testing.assert_allclose(res.q[3], [np.cos(np.radians(67.5)), 0, 0, np.sin(np.radians(67.5))], atol=1e-15)
    np.testing.assert_allclose(res.centre[1], [0.5, 0, 0])
    np.testing.assert_allclose(res.centre[3], [1.0, 1.0, 0])
    np.testing.assert_array_equal(res.interval, [0.0, 1.0, 0.0, 2.0, 0.0])


def test_interpolation_refuses_extrapolation_and_gaps():
    times = np.array([0.0, 1.0, 5.0])
    q = np.tile([1.0, 0, 0, 0], (3, 1))
    c = np.zeros((3, 3))
    res = ip.interpolate_trajectory(times, q, c, [-0.1, 0.5, 3.0, 5.0, 5.1], max_gap=2.0)
    np.testing.assert_array_equal(res.valid, [False, True, False, True, False])
    np.testing.assert_array_equal(res.reason, [ip.BEFORE_START, ip.OK, ip.GAP_TOO_LONG, ip.OK, ip.AFTER_END])
    assert np.isnan(res.q[0]).all() and np.isnan(res.centre[2]).all()
    with pytest.raises(ValueError, match="strictly increasing"):
        ip.interpolate_trajectory([0.0, 0.0], q[:2], c[:2], [0.0])


@settings(max_examples=100, deadline=None)
@given(unit_quats(st.just(2)), st.floats(0, 1))
def test_slerp_is_on_the_geodesic(q, w):
    out = ip.slerp(q[:1], q[1:], np.array([w]))
    total = g.rotation_error_deg(q[:1], q[1:])[0]
    d0 = g.rotation_error_deg(q[:1], out)[0]
    d1 = g.rotation_error_deg(out, q[1:])[0]
    assert abs(d0 + d1 - total) < 1e-6
    assert abs(d0 - w * total) < 1e-6


def test_sim3_compose_inverse_and_matrix():
    a = g.Sim3(2.0, RZ90[0], np.array([1.0, 2.0, 3.0]))
    p = np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(a.apply(p), [[1.0, 4.0, 3.0]], atol=1e-15)  # 2 * (0,1,0) + t
    np.testing.assert_allclose(a.inverse().apply(a.apply(p)), p, atol=1e-12)
    b = g.Sim3(0.5, np.array([np.cos(0.3), np.sin(0.3), 0, 0]), np.array([-1.0, 0, 4]))
    np.testing.assert_allclose(a.compose(b).apply(p), a.apply(b.apply(p)), atol=1e-12)
    np.testing.assert_allclose(a.compose(b).matrix(), a.matrix() @ b.matrix(), atol=1e-12)
    back = g.Sim3.from_matrix(a.matrix())
    assert abs(back.scale - 2.0) < 1e-12
    np.testing.assert_allclose(back.q, a.q, atol=1e-12)


def test_umeyama_recovers_known_transform_and_refuses_collinear():
    rng = np.random.default_rng(3)
    src = rng.normal(size=(20, 3)) * 10
    truth = g.Sim3(1.7, g.quat_normalize([[0.3, -0.2, 0.9, 0.1]])[0], np.array([100.0, -50.0, 3.0]))
    fit, res = g.umeyama(src, truth.apply(src))
    assert abs(fit.scale - 1.7) < 1e-12
    assert g.rotation_error_deg(fit.q, truth.q)[0] < 1e-9
    np.testing.assert_allclose(fit.t, truth.t, atol=1e-9)
    assert res.max() < 1e-9
    rigid, _ = g.umeyama(src, truth.apply(src), with_scale=False)
    assert rigid.scale == 1.0
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(g.DegenerateInputError, match="collinear"):
        g.umeyama(line, line)
    with pytest.raises(g.DegenerateInputError, match="at least 3"):
        g.umeyama(src[:2], src[:2])


def test_upright_and_elevation_from_pose():
    # A camera whose x axis points to world up (image stored sideways, TUM-LSI 2015 scans): k = 1;
    # columns are the camera axes in the world: x -> world z (up), y -> -world y, z -> world x
    r = np.column_stack([[0, 0, 1.0], [0, -1.0, 0], [1.0, 0, 0]])
    assert np.isclose(np.linalg.det(r), 1.0)
    q = g.matrix_to_quat(r)
    assert g.upright_quarter_turns(q)[0] == 1
    assert abs(g.elevation_deg(q)[0]) < 1e-12
    # Upright camera looking along world x: y axis (image down) = world -z: k = 0.
    r0 = np.column_stack([[0, -1.0, 0], [0, 0, -1.0], [1.0, 0, 0]])
    assert g.upright_quarter_turns(g.matrix_to_quat(r0))[0] == 0
    # Looking straight up: elevation 90.
    r_up = np.eye(3)
    assert abs(g.elevation_deg(g.matrix_to_quat(r_up))[0] - 90.0) < 1e-12


def test_cross_check_against_pycolmap():
    pycolmap = pytest.importorskip("pycolmap", reason="pycolmap (extra [colmap]) not installed")
    rng = np.random.default_rng(7)
    q = g.quat_canonical(g.quat_normalize(rng.normal(size=(10, 4))))
    t = rng.normal(size=(10, 3))
    for i in range(10):
        xyzw = [q[i, 1], q[i, 2], q[i, 3], q[i, 0]]  # pycolmap's Python API takes x, y, z, w
        rot = pycolmap.Rotation3d(np.array(xyzw))
        np.testing.assert_allclose(rot.matrix(), g.quat_to_matrix(q[i])[0], atol=1e-12)
        rigid = pycolmap.Rigid3d(rot, t[i])
        inv = rigid.inverse()
        qi, ti = g.invert(q[i], t[i])
        np.testing.assert_allclose(inv.rotation.matrix(), g.quat_to_matrix(qi)[0], atol=1e-12)
        np.testing.assert_allclose(inv.translation, ti[0], atol=1e-12)
        other = pycolmap.Rigid3d(pycolmap.Rotation3d(np.array([0.0, 0.0, np.sin(0.2), np.cos(0.2)])),
                                 np.array([1.0, 2.0, 3.0]))
        qc, tc = g.compose(q[i], t[i], [np.cos(0.2), 0, 0, np.sin(0.2)], [1.0, 2.0, 3.0])
        comp = rigid * other
        np.testing.assert_allclose(comp.rotation.matrix(), g.quat_to_matrix(qc)[0], atol=1e-12)
        np.testing.assert_allclose(comp.translation, tc[0], atol=1e-12)
