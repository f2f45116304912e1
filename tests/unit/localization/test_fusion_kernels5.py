"""The fifth pass's kernels (issue 18, core/jit.py) on hypothesis-drawn inputs: each compiled
against its Python form, and against a form of the same arithmetic written independently here
or kept elsewhere in the core:

* the 20 Hz output (``outputs.output_arrays``) against ``outputs.fused_output`` (numpy:
  ``rot_ecef_to_enu``, ``geodetic_to_ecef``, ``earth_rate_enu + transport_rate_enu``, the
  fancy-indexed pose block) and its quaternion against the rotation ``C_nm C_b^n`` itself;
* the IMU step with the covariance step (``ins.imu_step``) against the numpy mechanisation,
  ``Phi P Phi^T + Qd`` written out from ``F`` and the bias decay ``b exp(-T / tau)``;
* the injection (``ins.inject_state``) against scipy's matrix exponential and the inverse map
  ``NavState.position_error_to``;
* one NHC row's update (``constraints.nhc_update``) against ``measurements.nhc_model`` (its own
  ``body_point_velocity``), filterpy's Joseph update (``ErrorStateKF.update``), the full
  15x15 reset ``G P G^T``; its gate and its fall-back;
* the standstill statistics (``standstill.standstill_tests``; the primitive
  ``window_scatter``'s numba twin bit for bit numpy's reductions) against the textbook 3x15
  ``H P H^T + d I`` and ``np.linalg.solve``.

Checked to fail (each, then restored): ``- b0`` for ``+ ... - b0`` dropped from the output's
``omega_nb`` (its x row), ``exp(-T / tau_g)`` for the accelerometer bias decay in
``imu_step``, the new latitude's cosine replaced by the old one in ``inject_state``,
``-b2`` for ``b2`` in the lever arm's ``[l x]`` of ``nhc_row``, the remainder loop of the
pairwise sum dropped in the twin of ``window_scatter``, and ``C[2][i] * wy`` for ``- C[2][i] *
wy`` in the gyro test's ``H_att`` of ``standstill_tests``.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy.linalg import expm

from mwcv_localization.core import constraints, earth, ins, jit, outputs, standstill
from mwcv_localization.core.eskf import ErrorStateKF, spd_ok
from mwcv_localization.core.rotation import exp_so3, quat_to_dcm, skew
from mwcv_localization.core.types import Mode
from mwcv_localization.testing.spd import spd

pytest.importorskip("numba")

unit = st.floats(-1.0, 1.0)
vec3 = st.tuples(unit, unit, unit)


def _rel(a, b) -> float:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b))) / max(1e-300, float(np.max(np.abs(b))))


def _nav(lat, h, v, rot, bias):
    return ins.NavState(lat, 0.3, h, np.array(v, dtype=float), exp_so3(np.array(rot)),
                        0.01 * np.array(bias), 0.001 * np.array(bias))


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.3, 1.3), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, w=vec3,
       bias=vec3, off=vec3, seed=st.integers(0, 2**31), dt=st.floats(1e-3, 0.05))
def test_output_kernel_gives_the_numpy_output(lat, h, v, rot, w, bias, off, seed, dt):
    nav = _nav(lat, h, tuple(30.0 * x for x in v), tuple(3.0 * x for x in rot), bias)
    datum = outputs.Datum(lat + 1e-4 * off[0], 0.3 + 1e-4 * off[1], h + 10.0 * off[2])
    P = spd(seed)
    w_raw = np.array(w) * 2.0
    args = (nav.lat_rad, nav.lon_rad, nav.h_m, *nav.v_enu_mps.tolist(), nav.C_bn,
            *nav.b_g_radps.tolist(), *w_raw.tolist(), P, datum.C_e_map, datum.r0_e,
            1e-4**2 / dt)
    py = outputs.output_arrays(*args)
    nb = jit.compiled(outputs.output_arrays)(*args)
    for a, b in zip(nb, py):
        assert _rel(a, b) <= 1e-13
    ref = outputs.fused_output(0, nav, P, datum, w_raw, 1e-4, dt, Mode.LOOSE)
    pos, q, v_map, v_body, w_nb, pose_cov, twist_cov, pos_cov = nb
    assert float(np.max(np.abs(pos - ref.position_map_m))) <= 1e-8  # m, within ~1 km
    assert _rel(v_map, ref.velocity_map_mps) <= 1e-12
    assert _rel(v_body, ref.velocity_body_mps) <= 1e-12
    assert float(np.max(np.abs(w_nb - ref.angular_velocity_body_radps))) <= 1e-15
    assert _rel(pose_cov, ref.pose_covariance) <= 1e-12
    assert _rel(twist_cov, ref.twist_covariance) <= 1e-12
    assert np.array_equal(pos_cov, P[0:3, 0:3])
    # the quaternion is the rotation base_link -> map: C_nm C_b^n, from the datum's matrices
    C_nm = datum.C_e_map @ earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad).T
    assert float(np.max(np.abs(quat_to_dcm(*q) - C_nm @ nav.C_bn))) <= 1e-12
    assert q[3] >= 0.0


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.3, 1.3), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, w=vec3, f=vec3,
       bias=vec3, seed=st.integers(0, 2**31), T0=st.floats(0.0, 0.06),
       taus=st.sampled_from([(300.0, 500.0), (math.inf, math.inf), (50.0, math.inf)]))
def test_imu_step_kernel_gives_the_mechanisation_and_the_covariance_step(lat, h, v, rot, w, f,
                                                                        bias, seed, T0, taus):
    nav = _nav(lat, h, tuple(30.0 * x for x in v), tuple(3.0 * x for x in rot), bias)
    dt, period = 0.01, 0.05
    wt = tuple(2.0 * x for x in w)
    ft = (5.0 * f[0], 5.0 * f[1], 9.8 + 5.0 * f[2])
    rng = np.random.default_rng(seed + 3)
    fa = tuple(rng.normal(size=3).tolist())
    Ca = tuple((nav.C_bn.ravel() * T0).tolist())
    P = spd(seed)
    Qc = np.diag(np.exp(rng.uniform(-20.0, -4.0, 15)))
    bg, ba = tuple(nav.b_g_radps.tolist()), tuple(nav.b_a_mps2.tolist())
    args = (nav.lat_rad, nav.lon_rad, nav.h_m, *nav.v_enu_mps.tolist(),
            tuple(nav.C_bn.ravel().tolist()), wt, ft, bg, ba, dt, fa, Ca, T0, period, P, Qc, *taus)
    py = ins.imu_step(*args)
    nb = jit.compiled(ins.imu_step)(*args)
    assert nb[13] == py[13]
    flat = lambda r: [*r[:6], *r[6], *r[7], *r[8], r[9], *r[11], *r[12]]  # noqa: E731
    assert _rel(flat(nb), flat(py)) <= 1e-13 and _rel(nb[10], py[10]) <= 1e-13
    # the numpy mechanisation (independent code)
    ref = nav.copy()
    f_n = ins.mechanize(ref, np.array(wt) - ref.b_g_radps, np.array(ft) - ref.b_a_mps2, dt)
    lat1, lon1, h1, ve, vn, vu, C1, fa1, Ca1, T1, P1, bg1, ba1, status = nb
    assert abs(lat1 - ref.lat_rad) < 1e-15 and abs(h1 - ref.h_m) < 1e-9
    assert _rel((ve, vn, vu), ref.v_enu_mps) <= 1e-12
    assert _rel(C1, ref.C_bn.ravel()) <= 1e-13
    T = T0 + dt
    if T < period:  # no covariance step: P, the biases and the sums as they were, plus the step
        assert status == 0 and P1 is P and (bg1, ba1) == (bg, ba)
        assert _rel(fa1, np.array(fa) + f_n * dt) <= 1e-12 and T1 == pytest.approx(T)
        return
    assert status == 1 and T1 == 0.0 and fa1 == (0.0,) * 3 and Ca1 == (0.0,) * 9
    fm = (np.array(fa) + f_n * dt) / T
    Cm = (nav.C_bn * T0 + ref.C_bn * dt) / T
    F = ins.error_dynamics(ref, fm, Cm, *taus)
    Phi = np.eye(15) + F * T + (F @ F) * (T * T / 2.0)
    Qd = Qc * T + (F @ Qc + Qc @ F.T) * (T * T / 2.0) + F @ Qc @ F.T * (T**3 / 3.0)
    assert _rel(P1, Phi @ P @ Phi.T + Qd) <= 1e-9
    assert _rel(ba1, nav.b_a_mps2 * math.exp(-T / taus[0])) <= 1e-15
    assert _rel(bg1, nav.b_g_radps * math.exp(-T / taus[1])) <= 1e-15


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.3, 1.3), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, d=st.lists(
    unit, min_size=15, max_size=15))
def test_injection_kernel_gives_the_exponential_and_inverts_the_position_error(lat, h, v, rot,
                                                                              d):
    nav = _nav(lat, h, tuple(30.0 * x for x in v), tuple(3.0 * x for x in rot), (0.1,) * 3)
    dx = np.array(d) * np.array([2.0] * 3 + [0.5] * 3 + [0.05] * 3 + [0.01] * 6)
    args = (nav.lat_rad, nav.lon_rad, nav.h_m, nav.v_enu_mps, nav.C_bn, nav.b_a_mps2,
            nav.b_g_radps, dx)
    py = ins.inject_state(*args)
    nb = jit.compiled(ins.inject_state)(*args)
    for a, b in zip(nb, py):
        assert _rel(a, b) <= 1e-15
    lat1, lon1, h1, v1, C1, ba1, bg1 = nb
    assert h1 == nav.h_m + dx[2]
    # the horizontal error back from the new point to the old one is -dr (at the same height:
    # to 1e-9 m, the change of the east radius of curvature over dr)
    flat = dx.copy()
    flat[2] = 0.0
    lat1, lon1, h1 = jit.compiled(ins.inject_state)(*args[:7], flat)[:3]
    back = ins.NavState(lat1, lon1, h1).position_error_to(nav.lat_rad, nav.lon_rad, nav.h_m)
    assert float(np.max(np.abs(back + flat[0:3]))) <= 1e-8
    assert float(np.max(np.abs(C1 - expm(skew(dx[6:9])) @ nav.C_bn))) <= 1e-14
    assert np.array_equal(v1, nav.v_enu_mps + dx[3:6]) and np.array_equal(ba1, nav.b_a_mps2
                                                                          + dx[9:12])
    assert np.array_equal(bg1, nav.b_g_radps + dx[12:15])


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.3, 1.3), v=vec3, rot=vec3, w=vec3, bias=vec3, pt=vec3,
       seed=st.integers(0, 2**31), row=st.sampled_from([1, 2]), r=st.floats(1e-4, 1.0))
def test_nhc_update_kernel_gives_the_row_the_joseph_update_and_the_full_reset(lat, v, rot, w,
                                                                             bias, pt, seed,
                                                                             row, r):
    nav = _nav(lat, 200.0, tuple(15.0 * x for x in v), tuple(3.0 * x for x in rot), bias)
    P = spd(seed) * 1e-2
    w_raw = np.array(w) * 0.5
    point = np.array(pt) * 2.0
    args = (nav.lat_rad, nav.lon_rad, nav.h_m, nav.v_enu_mps, nav.C_bn, nav.b_a_mps2,
            nav.b_g_radps, nav.b_g_radps, P, w_raw, point, row, r, math.inf)
    py = constraints.nhc_update(*args)
    nb = jit.compiled(constraints.nhc_update)(*args)
    assert nb[0] == py[0]
    for a, b in zip(nb[1:], py[1:]):
        assert _rel(a, b) <= 1e-12
    # independent: the rows of nhc_model, filterpy's Joseph update, NavState.inject, G P G^T
    from mwcv_localization.core.measurements import nhc_model

    y, H = nhc_model(nav, point, 15, w_raw, True)
    assert nb[1] == pytest.approx(float(y[row - 1]), rel=1e-12, abs=1e-12)
    assert _rel(nb[2], H[row - 1]) <= 1e-13
    kf = ErrorStateKF(P)
    res = kf.update(y[row - 1:row], H[row - 1:row], np.array([[r]]))
    if not res.accepted:  # s <= 0 cannot happen for a definite P
        raise AssertionError("Joseph update refused")
    ref = nav.copy()
    ref.inject(res.dx)
    G = np.eye(15)
    G[6:9, 6:9] += 0.5 * skew(res.dx[6:9])
    P_ref = G @ kf.P @ G.T
    status, _, _, lat1, lon1, h1, v1, C1, ba1, bg1, P1 = nb
    assert status == 1
    assert abs(lat1 - ref.lat_rad) <= 1e-14 and abs(lon1 - ref.lon_rad) <= 1e-14
    assert abs(h1 - ref.h_m) <= 1e-9
    assert _rel(v1, ref.v_enu_mps) <= 1e-9 and _rel(C1, ref.C_bn) <= 1e-12
    assert _rel(bg1, ref.b_g_radps) <= 1e-9 and _rel(ba1, ref.b_a_mps2) <= 1e-9
    assert _rel(P1, P_ref) <= 1e-8 and np.array_equal(P1, P1.T) and spd_ok(P1)
    # the gate: refused, the state as given
    gated = jit.compiled(constraints.nhc_update)(*args[:-1], 0.0)
    assert gated[0] == 0 or float(y[row - 1]) == 0.0
    if gated[0] == 0:
        assert gated[10] is P and gated[6] is nav.v_enu_mps
    # a covariance the Cholesky test refuses after the update: -1 (the caller's NavFilter.update)
    Pbad = P.copy()
    Pbad[10, 10] = -1.0  # an accelerometer-bias variance no NHC row touches
    bad = jit.compiled(constraints.nhc_update)(*args[:8], Pbad, *args[9:])
    assert bad[0] == -1 and bad[10] is Pbad


@pytest.mark.parametrize("n", [5, 7, 8, 9, 16, 31, 42, 43, 51, 86, 101, 150])
def test_window_scatter_twin_sums_as_numpy_bit_for_bit(n):
    """The numba twin writes numpy's orders out: the means and the statistic equal numpy's
    exactly (==), here for windows whose 3N squares take each branch of the pairwise sum."""
    rng = np.random.default_rng(n)
    twin = jit.compiled(standstill.window_scatter)
    for trial in range(30):
        W = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-4, 0)
        F = rng.normal(size=(n, 3)) * 10.0 ** rng.uniform(-3, 0) + np.array([0.1, -0.2, 9.81])
        va, vg = 10.0 ** rng.uniform(-6, -2), 10.0 ** rng.uniform(-8, -4)
        fm, wm, t = standstill.window_scatter(W, F, va, vg)
        fm2, wm2, t2 = twin(W, F, va, vg)
        assert fm2.tolist() == fm and wm2.tolist() == wm and t2 == t
        # and the statistic is the scatter: N times the per-axis variances, summed
        ref = n * (F.var(axis=0).sum() / va + W.var(axis=0).sum() / vg)
        assert t == pytest.approx(ref, rel=1e-9)


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.3, 1.3), rot=vec3, bias=vec3, seed=st.integers(0, 2**31),
       noise=st.floats(1e-4, 3e-2), full=st.booleans())
def test_standstill_kernel_gives_the_textbook_tests(lat, rot, bias, seed, noise, full):
    nav = _nav(lat, 200.0, (0.0, 0.0, 0.0), tuple(0.3 * x for x in rot), bias)
    rng = np.random.default_rng(seed)
    n = 51
    gam = earth.normal_gravity(nav.lat_rad, nav.h_m)
    we = earth.OMEGA_E_RADPS
    w_ie = np.array((0.0, we * math.cos(lat), we * math.sin(lat)))
    F = (nav.C_bn.T @ np.array((0.0, 0.0, gam)) + nav.b_a_mps2 + noise * rng.normal(size=(n, 3)))
    W = (nav.C_bn.T @ w_ie + nav.b_g_radps + 0.1 * noise * rng.normal(size=(n, 3)))
    P = spd(seed) * 1e-4
    va, vg, g_var = 1e-4, 1e-6, 180.0
    Pb = P[6:15, 6:15]
    py = standstill.standstill_tests(W, F, va, vg, g_var, full, nav.C_bn.tolist(), gam,
                                     w_ie[1], w_ie[2], Pb.tolist(), nav.b_a_mps2.tolist(),
                                     nav.b_g_radps.tolist())
    nb = jit.compiled(standstill.standstill_tests)(W, F, va, vg, g_var, full, nav.C_bn, gam,
                                                   w_ie[1], w_ie[2], Pb, nav.b_a_mps2,
                                                   nav.b_g_radps)
    assert nb[0] == py[0]
    if not full and not nb[0] < g_var:
        assert math.isnan(nb[1]) and math.isnan(nb[2]) and math.isnan(py[1])
        return
    assert nb[1] == pytest.approx(py[1], rel=1e-12) and nb[2] == pytest.approx(py[2], rel=1e-12)
    # textbook: r^T (H P H^T + d I)^-1 r with H (3x15) = [C^T [v x] on the attitude | I on the
    # bias block], numpy's solve
    C = nav.C_bn
    fm, wm = F.mean(axis=0), W.mean(axis=0)
    Hf = np.zeros((3, 15))
    Hf[:, 6:9] = C.T @ skew(np.array((0.0, 0.0, gam)))
    Hf[:, 9:12] = np.eye(3)
    rf = fm - nav.b_a_mps2 - C.T @ np.array((0.0, 0.0, gam))
    Sf = Hf @ P @ Hf.T + np.eye(3) * va / n
    Hw = np.zeros((3, 15))
    Hw[:, 6:9] = C.T @ skew(w_ie)
    Hw[:, 12:15] = np.eye(3)
    rw = wm - nav.b_g_radps - C.T @ w_ie
    Sw = Hw @ P @ Hw.T + np.eye(3) * vg / n
    assert nb[1] == pytest.approx(float(rf @ np.linalg.solve(Sf, rf)), rel=1e-7)
    assert nb[2] == pytest.approx(float(rw @ np.linalg.solve(Sw, rw)), rel=1e-7)
    scatter = n * (F.var(axis=0).sum() / va + W.var(axis=0).sum() / vg)
    assert nb[0] == pytest.approx(scatter, rel=1e-9)
