"""The fast paths of the fusion core (issue 18) give the outputs of the straightforward ones.

* The float mechanisation (``ins.mechanize_floats``, the default) against the numpy one kept as
  ``LooseFusion(reference=True)``: both run here on a freshly generated drive (a standstill with
  engine vibration, urban driving with turns and stops, IMU spikes, a 10 s GNSS outage: every
  part of the loop: ZUPT/ZARU/heading hold, NHC, fixes, dead reckoning). They differ only by
  the order of the float sums in the 3x3 products (1e-16 relative a step), which the filter
  carries along but does not amplify. Tolerances (position 1e-6 m, velocity 1e-6 m/s,
  quaternion 1e-8, pose covariance 1e-7 of its largest variance) are four to six orders of
  magnitude above what that rounding gives here (measured 2026-12-17 on a 600 s drive:
  5e-9 m, 4e-9 m/s, 1e-10, 3e-9); every accept/reject decision (counters) must be the same
  and the fix NIS sum agree to 1e-9 (3e-14 here). Checked to fail on a modelling slip far
  smaller than any real one: the sign of one transport-rate product in the north velocity
  equation (``ax * vu``, ~1e-7 m/s^2) flipped in ``mechanize_floats``.
* ``ErrorStateKF``'s predict and update against filterpy's ``KalmanFilter`` (whose arithmetic
  it now writes out): bit for bit (the scalar rows' ``1/s`` for filterpy's 1x1 ``inv`` too).
* The standstill detector's shortcuts (its two Mahalanobis tests skipped when the scatter test
  failed; their ``H P H^T`` on the 6 non-zero columns) against the full tests written out, and
  ``check_and_repair``'s direct LAPACK call against ``np.linalg.cholesky``.
* Fourth pass (issue 18, fuse100c): the drive comparison runs twice, with the fast path's
  kernels (core/jit.py: the mechanisation step, the covariance propagation, the scalar update,
  the attitude reset) as Python and compiled by numba; the same tolerances and counters
  (on the 10-minute bench drive the compiled run's outputs are byte-identical to the Python
  one's, 2026-12-18). test_fusion_jit.py checks each kernel alone.
* Third pass (issue 18, fuse100): the reference path also keeps filterpy's Joseph form for one
  row, the full 15x15 reset Jacobian and the numpy output (``fused_output``), so the drive
  comparison above covers the fast path's ``update_scalar``, attitude-block reset and
  ``fused_output_floats`` too; each is also checked alone against its straightforward form
  (the scalar update, the reset and the detector's float Mahalanobis distance), each test
  checked to fail on a slip (``K K^T`` for ``K (P h)^T``, ``G_a`` for ``G_a^T``, one sign in
  the 3x3 Cholesky factor).
"""
from __future__ import annotations

import logging
import math
from dataclasses import asdict

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from mwcv_localization.core.eskf import ErrorStateKF
from mwcv_localization.core.fusion import FusionOutput, LooseFusion
from mwcv_localization.offline import GnssThinning, run_fusion
from mwcv_localization.testing.drive import DriveConfig, make_drive


@pytest.fixture(scope="module")
def drive_messages():
    # a seed nobody tuned anything to; 10 s standstill, then 50 s of driving
    d = make_drive(DriveConfig(seed=18_4242, duration_s=60.0, standstill_s=10.0,
                               spike_rate=0.01))
    return d.messages()


def _run(msgs, reference: bool, jit: bool = False):
    fu = LooseFusion(reference=reference, jit=jit)
    thin = GnssThinning(msgs[0][1], [(35.0, 10.0)])  # one 10 s outage: dead reckoning too
    logging.disable(logging.WARNING)
    try:
        outs = [o for o in run_fusion(msgs, fu, thin) if isinstance(o, FusionOutput)]
    finally:
        logging.disable(logging.NOTSET)
    return outs, fu.counters


@pytest.fixture(scope="module")
def reference_run(drive_messages):
    return _run(drive_messages, reference=True)


@pytest.mark.parametrize("jit", [False, True], ids=["python", "compiled"])
def test_float_mechanisation_gives_the_reference_outputs(drive_messages, reference_run, jit):
    """The fast path, its kernels as Python and compiled by numba (core/jit.py, fourth pass),
    against the reference path."""
    ref, c_ref = reference_run
    fast, c_fast = _run(drive_messages, reference=False, jit=jit)
    assert len(ref) == len(fast) > 800
    # the same gates, standstills, spikes, NHC rows, fixes (the NIS sum to rounding)
    a, b = asdict(c_ref), asdict(c_fast)
    assert {k: v for k, v in a.items() if isinstance(v, int)} == \
        {k: v for k, v in b.items() if isinstance(v, int)}
    assert b["nis_fix_sum"] == pytest.approx(a["nis_fix_sum"], rel=1e-9)
    assert c_ref.zupt > 0 and c_ref.nhc > 0 and c_ref.imu_rejected > 0 and c_ref.fix_accepted > 0
    assert [o.stamp_ns for o in fast] == [o.stamp_ns for o in ref]
    assert [o.mode for o in fast] == [o.mode for o in ref]
    dp = max(float(np.max(np.abs(a.position_map_m - b.position_map_m))) for a, b in zip(ref, fast))
    dv = max(float(np.max(np.abs(a.velocity_map_mps - b.velocity_map_mps))) for a, b in zip(ref, fast))
    dq = max(float(np.max(np.abs(np.subtract(a.orientation_map_xyzw, b.orientation_map_xyzw))))
             for a, b in zip(ref, fast))
    dc = max(float(np.max(np.abs(a.pose_covariance - b.pose_covariance))
                   / np.max(np.diag(a.pose_covariance))) for a, b in zip(ref, fast))
    assert dp < 1e-6 and dv < 1e-6 and dq < 1e-8 and dc < 1e-7, (dp, dv, dq, dc)
    # the drive moved: the comparison is not one of two standing filters
    assert float(np.linalg.norm(ref[-1].position_map_m - ref[0].position_map_m)) > 50.0


def test_error_state_kf_is_filterpys_arithmetic_bit_for_bit():
    rng = np.random.default_rng(18)
    n = 15
    for trial in range(20):
        A = rng.normal(size=(n, n))
        P0 = A @ A.T + n * np.eye(n)
        kf = ErrorStateKF(P0)
        ref = KalmanFilter(dim_x=n, dim_z=1)
        ref.x = np.zeros((n, 1))
        ref.P = 0.5 * (P0 + P0.T)
        Phi = np.eye(n) + 0.01 * rng.normal(size=(n, n))
        Q = np.diag(rng.uniform(1e-6, 1e-3, n))
        kf.predict(Phi, Q)
        ref.predict(F=Phi, Q=Q)
        ref.P = 0.5 * (ref.P + ref.P.T)
        assert np.array_equal(kf.P, ref.P)
        m = 1 + trial % 3
        H = rng.normal(size=(m, n))
        B = rng.normal(size=(m, m))
        R = B @ B.T + np.eye(m)
        y = 0.1 * rng.normal(size=m)
        res = kf.update(y, H, R)
        ref.update(y.reshape(m, 1), R=R, H=H)
        assert res.accepted
        assert np.array_equal(res.dx, ref.x[:, 0])
        assert np.array_equal(kf.P, 0.5 * (ref.P + ref.P.T))


# --------------------------------------------------------------- issue 18, second pass (fuse7)
def _full_mahalanobis(fu, W, F, va, vg):
    """Tests 2 and 3 of the standstill detector written out with the full 3x15 design matrices
    (the textbook form the 6-column products must equal)."""
    from mwcv_localization.core import earth
    from mwcv_localization.core.rotation import skew

    nav, P, n = fu.nav, fu.kf.P, len(W)
    CT = nav.C_bn.T
    g_up = np.array([0.0, 0.0, earth.normal_gravity(nav.lat_rad, nav.h_m)])
    w_ie = earth.earth_rate_enu(nav.lat_rad)
    out = []
    for r, rot, bias in ((F.mean(axis=0) - nav.b_a_mps2 - CT @ g_up, CT @ skew(g_up), slice(9, 12)),
                         (W.mean(axis=0) - nav.b_g_radps - CT @ w_ie, CT @ skew(w_ie), slice(12, 15))):
        H = np.zeros((3, P.shape[0]))
        H[:, 6:9], H[:, bias] = rot, np.eye(3)
        S = H @ P @ H.T + np.eye(3) * (va if bias.start == 9 else vg) / n
        out.append(float(r @ np.linalg.solve(S, r)))
    return out


def _compare(full, fast, checked) -> None:
    assert fast.imu_still == full.imu_still and fast.t_var == full.t_var and fast.n == full.n
    if full.t_var < full.gate_var:
        assert (fast.t_accel, fast.t_gyro) == (full.t_accel, full.t_gyro)
        checked["full"] += 1
    else:
        assert np.isnan(fast.t_accel) and np.isnan(fast.t_gyro) and not full.imu_still
        checked["skipped"] += 1


def test_standstill_detector_fast_forms_give_the_full_tests(drive_messages):
    """The 10 Hz detector's shortcuts (core/standstill.py): ``full=False`` skips tests 2 and 3
    only when the scatter test failed (the same verdict), and their 6-column products equal
    the full 3x15 ``H P H^T`` (rel. 1e-9), on every output instant of the drive (standing,
    pulling away, driving, braking; the simulated IMU passes the scatter test while driving, so
    each window is also tested with a vibration far above the noise the detector knows, which
    the scatter test must refuse)."""
    rng = np.random.default_rng(184)
    fu = LooseFusion()
    thin = GnssThinning(drive_messages[0][1], [(35.0, 10.0)])
    checked = {"skipped": 0, "full": 0}
    logging.disable(logging.WARNING)
    try:
        for o in run_fusion(drive_messages, fu, thin):
            win = fu.standstill.window
            if not isinstance(o, FusionOutput) or fu.nav is None or len(win) < 5:
                continue
            W, F = np.array([x[1] for x in win]), np.array([x[2] for x in win])
            fu.standstill.dt_imu_s = fu.dt_imu_s
            full, fast = fu.standstill.test(W, F), fu.standstill.test(W, F, full=False)
            _compare(full, fast, checked)
            F = F + rng.normal(0.0, 0.5, F.shape)  # 0.5 m/s^2 of vibration
            full, fast = fu.standstill.test(W, F), fu.standstill.test(W, F, full=False)
            _compare(full, fast, checked)
            k2 = fu.p.zupt_noise_scale**2
            ng, na = fu.standstill.noise.scatter
            t_f, t_w = _full_mahalanobis(fu, W, F, k2 * na**2 / fu.dt_imu_s, k2 * ng**2 / fu.dt_imu_s)
            assert full.t_accel == pytest.approx(t_f, rel=1e-9) and full.t_gyro == pytest.approx(t_w, rel=1e-9)
    finally:
        logging.disable(logging.NOTSET)
    assert checked["full"] > 50 and checked["skipped"] > 10, checked  # both branches seen


def test_covariance_check_agrees_with_numpys_cholesky():
    """``check_and_repair`` asks LAPACK's potrf directly: it must accept exactly what
    ``np.linalg.cholesky`` factors and repair what it refuses (PD, semidefinite, indefinite and
    barely definite matrices)."""
    rng = np.random.default_rng(1818)
    seen = {True: 0, False: 0}
    for trial in range(300):
        n = 15
        A = rng.normal(size=(n, n))
        w = rng.uniform(1e-9, 10.0, n)
        k = trial % 4
        if k == 1:
            w[rng.integers(n)] = 0.0  # singular
        elif k == 2:
            w[rng.integers(n)] = -rng.uniform(1e-12, 1e-3)  # indefinite
        elif k == 3:
            w[rng.integers(n)] = rng.choice([1e-14, 1e-16, -1e-16])  # at the edge of rounding
        Q, _ = np.linalg.qr(A)
        P = (Q * w) @ Q.T
        kf = ErrorStateKF(np.eye(n))
        kf._P = P.copy()
        try:
            np.linalg.cholesky(0.5 * (P + P.T))
            want = True
        except np.linalg.LinAlgError:
            want = False
        assert kf.check_and_repair() is want
        seen[want] += 1
        if not want:  # repaired: now positive definite
            np.linalg.cholesky(kf.P)
    assert seen[True] > 50 and seen[False] > 50, seen


# --------------------------------------------------------------- issue 18, third pass (fuse100)
def _spd(rng, n, spread=6.0):
    """A covariance with eigenvalues over ``spread`` decades (a filter's P: metres to 1e-6)."""
    Q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    return (Q * 10.0 ** rng.uniform(-spread, 1.0, n)) @ Q.T


def test_scalar_update_is_the_joseph_update_to_rounding():
    """``update_scalar``'s rank-1 downdate ``P - K (P h)^T`` against filterpy's Joseph form
    (:meth:`ErrorStateKF.update`) for one row: the same acceptance, NIS, ``dx`` and ``P`` to
    1e-10 relative, on random covariances (15 and 16 states) with rows as sparse as the NHC's
    and noise from 1e-6 to 1e2 of ``h P h``; the same refusals (gate, non-finite input)."""
    from mwcv_localization.core.eskf import NonFiniteError

    rng = np.random.default_rng(18_100)
    for trial in range(200):
        n = 15 + trial % 2
        P0 = _spd(rng, n)
        H = rng.normal(size=(1, n))
        if trial % 3 == 0:  # only the velocity, attitude and gyro bias columns, as an NHC row
            H[0, [0, 1, 2, 9, 10, 11]] = 0.0
        hph = float((H @ P0 @ H.T)[0, 0])
        R = np.array([[hph * 10.0 ** rng.uniform(-6.0, 2.0)]])
        y = rng.normal(size=1) * math.sqrt(hph + R[0, 0])
        gate = 3.84 if trial % 4 == 0 else math.inf
        a, b = ErrorStateKF(P0), ErrorStateKF(P0)
        ra, rb = a.update(y, H, R, gate), b.update_scalar(y, H, R, gate)
        assert ra.accepted == rb.accepted and rb.dof == 1
        assert rb.nis == pytest.approx(ra.nis, rel=1e-10)
        if ra.accepted:
            assert np.max(np.abs(rb.dx - ra.dx)) <= 1e-10 * np.max(np.abs(ra.dx))
            assert np.max(np.abs(b.P - a.P)) <= 1e-10 * np.max(np.abs(a.P))
            assert np.array_equal(b.P, b.P.T)
        else:
            assert rb.dx is None and np.array_equal(b.P, a.P)  # unchanged
    kf = ErrorStateKF(np.eye(15))
    with pytest.raises(NonFiniteError):
        kf.update_scalar(np.array([np.nan]), np.ones((1, 15)), np.array([[1.0]]))
    with pytest.raises(ValueError):
        kf.update_scalar(np.array([0.0]), np.ones((2, 15)), np.eye(2))
    with pytest.raises(ValueError):  # two innovations for one row, as update refuses them
        kf.update_scalar(np.zeros(2), np.ones((1, 15)), np.array([[1.0]]))


def test_fast_reset_jacobian_gives_the_full_one():
    """The fast path's injection applies ``G = I + [dphi/2 x]`` (attitude block) to the attitude
    rows and columns only; the reference path multiplies the full 15x15 ``G P G^T``: equal to
    rounding (1e-13 relative), also with an appended state."""
    from mwcv_localization.core.imu_noise import ImuNoise
    from mwcv_localization.core.ins import NavState
    from mwcv_localization.core.navfilter import NavFilter
    from mwcv_localization.core.params import FusionParams
    from mwcv_localization.core.types import Counters

    rng = np.random.default_rng(18_101)
    p = FusionParams()
    for trial in range(50):
        n = 15 + trial % 2
        P0 = _spd(rng, n)
        dx = rng.normal(size=n) * 1e-2
        out = []
        for reference in (True, False):
            nf = NavFilter(p, ImuNoise(p.gyro_noise_density, p.accel_noise_density), Counters(),
                           reference=reference)
            nf.start(NavState(0.8, 0.2, 100.0), np.eye(15))
            nf.kf._P = P0.copy()
            nf.kf.n, nf.kf._I = n, np.eye(n)
            nf.inject(dx)
            out.append(nf.kf.P)
        assert np.max(np.abs(out[1] - out[0])) <= 1e-13 * np.max(np.abs(out[0]))


def test_float_mahalanobis_gives_numpys():
    """``mahalanobis3`` (the detector's 3x3 Cholesky on floats) against
    ``measurements.mahalanobis`` (numpy): 1e-10 relative on definite matrices over 4 decades
    (the detector's ``S`` carries the noise floor ``s^2 / N`` on its diagonal), inf on
    indefinite and NaN ones (where numpy's gives inf or NaN: no gate passes either)."""
    from mwcv_localization.core.measurements import mahalanobis, mahalanobis3

    rng = np.random.default_rng(18_102)
    for trial in range(300):
        S = _spd(rng, 3, spread=4.0)
        k = trial % 4
        if k == 1:
            w, V = np.linalg.eigh(S)
            w[rng.integers(3)] = -abs(w[0]) - 1e-9  # indefinite
            S = (V * w) @ V.T
        elif k == 2:
            S[rng.integers(3), rng.integers(3)] = np.nan
            S = 0.5 * (S + S.T)
        r = rng.normal(size=3)
        want, got = mahalanobis(r, S), mahalanobis3(r.tolist(), S.tolist())
        if not math.isfinite(want):  # numpy: inf, or NaN from a NaN matrix (no gate passes)
            assert math.isinf(got), (trial, got)
        else:
            assert got == pytest.approx(want, rel=1e-10)
