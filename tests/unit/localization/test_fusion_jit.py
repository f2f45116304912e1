"""The fusion core's numba-compiled kernels (issue 18, fourth pass: core/jit.py) against their
Python form and against independent forms of the same arithmetic, on hypothesis-drawn inputs
(random attitude, rates, specific force, position, velocity, covariances).

The Python form of a kernel is the function itself, so comparing the compiled one with it only
shows that numba compiled the same code; each kernel is therefore also compared with a form
written independently: the mechanisation step with the numpy mechanisation kept as the
reference path (``ins.mechanize``), the covariance step with ``Phi P Phi^T + Qd`` written out
here from ``F`` (whose terms test_eskf_error_model checks by numerical differentiation), the
scalar update with the Joseph form (``ErrorStateKF.update``), the attitude reset with the full
15x15 ``G P G^T``. Checked to fail (each, then restored): the sign of the ``(F Qc + Qc F^T)``
term of ``discretize``, ``Phi.T`` replaced by ``Phi`` in ``propagate_cov15``, ``Ga.T`` by
``Ga`` in ``reset_attitude``, and one transport-rate product in ``mechanize_step``.
The whole-drive comparison with the compiled kernels is in test_fusion_fast.py.
"""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings, strategies as st

from mwcv_localization.core import ins, jit
from mwcv_localization.core.eskf import ErrorStateKF, scalar_update
from mwcv_localization.core.navfilter import reset_attitude
from mwcv_localization.core.rotation import exp_so3
from mwcv_localization.testing.spd import spd

unit = st.floats(-1.0, 1.0)
vec3 = st.tuples(unit, unit, unit)


def _nav(lat, h, v, rot, bias):
    return ins.NavState(lat, 0.3, h, np.array(v), exp_so3(np.array(rot)), 0.01 * np.array(bias),
                        0.001 * np.array(bias))


def _close(a, b, rel):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return float(np.max(np.abs(a - b))) <= rel * max(1.0, float(np.max(np.abs(b))))


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.4, 1.4), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, w=vec3, f=vec3,
       bias=vec3, dt=st.floats(1e-4, 0.05))
def test_mechanisation_kernel_compiled_gives_the_numpy_mechanisation(lat, h, v, rot, w, f, bias,
                                                                      dt):
    v = tuple(30.0 * x for x in v)
    w = tuple(2.0 * x for x in w)  # rad/s
    f = (5.0 * f[0], 5.0 * f[1], 9.8 + 5.0 * f[2])  # m/s^2
    rot = tuple(3.0 * x for x in rot)
    nav = _nav(lat, h, v, rot, bias)
    C0 = tuple(nav.C_bn.ravel().tolist())
    bg, ba = tuple(nav.b_g_radps.tolist()), tuple(nav.b_a_mps2.tolist())
    args = (nav.lat_rad, nav.lon_rad, nav.h_m, *v, C0, w, f, bg, ba, dt, (0.1, 0.2, 0.3),
            (0.0,) * 9)
    py = ins.propagate_step(*args)
    nb = jit.compiled(ins.propagate_step)(*args)
    flat = lambda r: list(r[:6]) + list(r[6]) + list(r[7]) + list(r[8])  # noqa: E731
    assert _close(flat(nb), flat(py), 1e-13)
    # the numpy mechanisation (independent code: 3x3 products, exp_so3, earth's rates)
    ref = nav.copy()
    f_n = ins.mechanize(ref, np.array(w) - ref.b_g_radps, np.array(f) - ref.b_a_mps2, dt)
    lat1, lon1, h1, ve, vn, vu, C1, fa, Ca = nb
    assert abs(lat1 - ref.lat_rad) < 1e-15 and abs(lon1 - ref.lon_rad) < 1e-15
    assert abs(h1 - ref.h_m) < 1e-9
    assert _close((ve, vn, vu), ref.v_enu_mps, 1e-12)
    assert _close(C1, ref.C_bn.ravel(), 1e-13)
    assert _close(fa, np.array((0.1, 0.2, 0.3)) + f_n * dt, 1e-12)
    assert _close(Ca, ref.C_bn.ravel() * dt, 1e-13)


@settings(max_examples=40, deadline=None)
@given(lat=st.floats(-1.4, 1.4), h=st.floats(-100.0, 3000.0), v=vec3, rot=vec3, f=vec3,
       seed=st.integers(0, 2**31), T=st.floats(1e-3, 0.2), taus=st.sampled_from(
           [(300.0, 500.0), (math.inf, math.inf), (50.0, math.inf)]))
def test_covariance_kernel_compiled_gives_phi_p_phit_plus_qd(lat, h, v, rot, f, seed, T, taus):
    nav = _nav(lat, h, tuple(30.0 * x for x in v), tuple(3.0 * x for x in rot), (0.0,) * 3)
    fn = np.array((3.0 * f[0], 3.0 * f[1], 9.8 + 3.0 * f[2]))
    C = nav.C_bn @ exp_so3(np.array((0.01, -0.02, 0.03)))  # a mean attitude of the period
    P = spd(seed)
    rng = np.random.default_rng(seed + 1)
    Qc = np.diag(np.exp(rng.uniform(-20.0, -4.0, 15)))
    args = (P, nav.lat_rad, nav.h_m, *nav.v_enu_mps.tolist(), *fn.tolist(), C, Qc, T, *taus)
    py = ins.propagate_cov15(*args)
    nb = jit.compiled(ins.propagate_cov15)(*args)
    scale = float(np.max(np.abs(py)))
    assert float(np.max(np.abs(nb - py))) <= 1e-13 * scale
    # written out here: Phi = I + F T + (F T)^2 / 2, Qd to third order, P' = Phi P Phi^T + Qd
    F = ins.error_dynamics(nav, fn, C, *taus)
    Phi = np.eye(15) + F * T + (F @ F) * (T * T / 2.0)
    Qd = Qc * T + (F @ Qc + Qc @ F.T) * (T * T / 2.0) + F @ Qc @ F.T * (T**3 / 3.0)
    ref = Phi @ P @ Phi.T + Qd
    assert float(np.max(np.abs(nb - ref))) <= 1e-12 * scale
    assert np.array_equal(nb, nb.T)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), y=st.floats(-3.0, 3.0), r=st.floats(1e-6, 10.0),
       gate=st.sampled_from([math.inf, 6.63, 0.01]))
def test_scalar_update_kernel_compiled_gives_the_joseph_update(seed, y, r, gate):
    P = spd(seed)
    h = np.random.default_rng(seed + 2).normal(size=15)
    py = scalar_update(P, h, y, r, gate)
    nb = jit.compiled(scalar_update)(P, h, y, r, gate)
    assert nb[0] == py[0]
    assert math.isclose(nb[1], py[1], rel_tol=1e-12)
    kf = ErrorStateKF(P)
    res = kf.update(np.array([y]), h.reshape(1, 15), np.array([[r]]), gate)
    assert res.accepted == nb[0]
    assert math.isclose(res.nis, nb[1], rel_tol=1e-9)
    if res.accepted:
        scale = float(np.max(np.abs(P)))
        assert float(np.max(np.abs(nb[2] - py[2]))) <= 1e-13 * scale
        assert float(np.max(np.abs(0.5 * (nb[2] + nb[2].T) - kf.P))) <= 1e-9 * scale
        assert _close(nb[3], res.dx, 1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31), d=vec3)
def test_attitude_reset_kernel_compiled_gives_the_full_jacobian(seed, d):
    P = spd(seed)
    d = tuple(0.05 * x for x in d)
    G = np.eye(15)
    G[6:9, 6:9] += np.array(((0.0, -d[2], d[1]), (d[2], 0.0, -d[0]), (-d[1], d[0], 0.0)))
    ref = G @ P @ G.T
    py = reset_attitude(P, *d)
    nb = jit.compiled(reset_attitude)(P, *d)
    scale = float(np.max(np.abs(P)))
    assert float(np.max(np.abs(nb - py))) <= 1e-14 * scale
    assert float(np.max(np.abs(nb - ref))) <= 1e-13 * scale


def test_the_switch():
    """MWCV_FUSION_JIT: 0 and 1 override the default, anything else is a clear error."""
    import os

    old = os.environ.get(jit.ENV)
    try:
        os.environ[jit.ENV] = "0"
        assert jit.wanted(True) is False
        os.environ[jit.ENV] = "1"
        assert jit.wanted(False) is True
        os.environ[jit.ENV] = "yes"
        try:
            jit.wanted(True)
        except ValueError as exc:
            assert jit.ENV in str(exc)
        else:
            raise AssertionError("MWCV_FUSION_JIT=yes accepted")
        del os.environ[jit.ENV]
        assert jit.wanted(False) is False and jit.wanted(True) is True
    finally:
        os.environ.pop(jit.ENV, None)
        if old is not None:
            os.environ[jit.ENV] = old
