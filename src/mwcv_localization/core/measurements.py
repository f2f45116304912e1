"""Measurement models of the loosely coupled filter as pure functions (issue 15 item 6).

Each takes the nominal state (:class:`~.ins.NavState`), the filter dimension ``n`` (appended
states: odometer scale, receiver clock) and the measurement, and returns the innovation
``y = z - h(x_hat)``, the design matrix ``H`` w.r.t. the error state of :mod:`.ins` (true minus
estimated, ``C_true = exp([phi x]) C``) and the noise ``R``. No filter state is read or
changed: the fusion core (:mod:`.fusion`, :mod:`.standstill`, :mod:`.constraints`) decides
when to apply them, gates and injects. The derivations are in each docstring;
tests/unit/localization/test_measurements.py checks every ``H`` against numerical
differentiation of its ``h(x)`` through :meth:`~.ins.NavState.inject` (the error convention
itself), and the ``R`` conventions.

The tight filter's pseudorange and rate rows are here too (:func:`raw_rows`). Also here,
the conventions every GNSS row shares: the NavSatFix covariance rules
(:func:`fix_covariance`) and the floored gate noise (:func:`gate_floor`).
"""
from __future__ import annotations

import math

import numpy as np

from . import earth
from .ins import ATT, BG, POS, VEL, NavState
from .raw import UsableSat, predict_pseudorange, predict_pseudorange_rate
from .jit import kernel
from .rotation import cross3, skew
from .types import Residual


def mahalanobis(r: np.ndarray, S: np.ndarray) -> float:
    """``r^T S^-1 r`` (inf when ``S`` is not positive definite)."""
    try:
        w = np.linalg.solve(np.linalg.cholesky(S), r)
    except np.linalg.LinAlgError:
        return math.inf
    return float(w @ w)


@kernel()  # compiled inside the standstill tests (standstill.standstill_tests)
def mahalanobis3(r, S) -> float:
    """:func:`mahalanobis` of a 3-vector on Python floats (``r``: 3 floats, ``S``: 3x3 nested
    lists, its lower triangle read): the 3x3 Cholesky factor and the forward substitution
    written out (issue 18: the standstill detector's two tests at 10 Hz; numpy's calls cost
    ~10x the arithmetic). inf when ``S`` is not positive definite (a pivot <= 0 or NaN, as
    LAPACK's potrf refuses). The same value as :func:`mahalanobis` to rounding."""
    s00, s10, s11, s20, s21, s22 = S[0][0], S[1][0], S[1][1], S[2][0], S[2][1], S[2][2]
    r0, r1, r2 = r
    if not s00 > 0.0:
        return math.inf
    l00 = math.sqrt(s00)
    l10, l20 = s10 / l00, s20 / l00
    d = s11 - l10 * l10
    if not d > 0.0:
        return math.inf
    l11 = math.sqrt(d)
    l21 = (s21 - l20 * l10) / l11
    d = s22 - l20 * l20 - l21 * l21
    if not d > 0.0:
        return math.inf
    l22 = math.sqrt(d)
    w0 = r0 / l00
    w1 = (r1 - l10 * w0) / l11
    w2 = (r2 - l20 * w0 - l21 * w1) / l22
    return w0 * w0 + w1 * w1 + w2 * w2


@kernel()  # compiled inside the standstill tests (standstill.standstill_tests)
def hph3(Ha, Paa, Pab, Pbb, d: float) -> list:
    """``S = H P H^T + d I`` for ``H = [Ha | I]`` on an (attitude, bias) pair of 3-blocks, on
    floats (3x3 nested lists: ``Paa``, ``Pab``, ``Pbb`` the blocks of ``P``): ``X = Ha Paa +
    Pba``, ``S = X Ha^T + Ha Pab + Pbb + d I`` (the standstill detector's tests 2 and 3,
    :meth:`~.standstill.StandstillDetector.test`)."""
    X = [[Ha[i][0] * Paa[0][j] + Ha[i][1] * Paa[1][j] + Ha[i][2] * Paa[2][j] + Pab[j][i]
          for j in range(3)] for i in range(3)]
    return [[X[i][0] * Ha[j][0] + X[i][1] * Ha[j][1] + X[i][2] * Ha[j][2]
             + Ha[i][0] * Pab[0][j] + Ha[i][1] * Pab[1][j] + Ha[i][2] * Pab[2][j]
             + Pbb[i][j] + (d if i == j else 0.0) for j in range(3)] for i in range(3)]


def fix_covariance(cov, cov_type, default_std_h_m: float, default_std_v_m: float,
                   min_std_m: float) -> np.ndarray | None:
    """The ENU covariance [m^2] a fix is fused with (NavSatFix semantics), None if unusable.

    ``None``, all zeros or ``cov_type == 0`` (unknown) -> the defaults; ``cov_type == 2``
    (diagonal known) -> only the diagonal counts; non-finite or a negative diagonal -> None.
    Each axis is floored at ``min_std_m``; a matrix that is still not positive definite keeps
    its diagonal only.
    """
    default = np.diag([default_std_h_m**2, default_std_h_m**2, default_std_v_m**2])
    if cov is None or cov_type == 0:
        C = default
    else:
        C = np.asarray(cov, dtype=float).reshape(3, 3)
        if not np.all(np.isfinite(C)) or np.any(np.diag(C) < 0):
            return None
        if not np.any(C):
            C = default
        elif cov_type == 2:  # COVARIANCE_TYPE_DIAGONAL_KNOWN: only the diagonal counts
            C = np.diag(np.diag(C))
    C = 0.5 * (C + C.T)
    lo2 = min_std_m**2
    C = C + np.diag(np.maximum(lo2 - np.diag(C), 0.0))
    try:
        np.linalg.cholesky(C)
    except np.linalg.LinAlgError:
        C = np.diag(np.diag(C))
    return C


def gate_floor(R: np.ndarray, std: float) -> np.ndarray:
    """``R`` with its diagonal raised to ``std^2``, for the gate test only (b1 of
    fusion-robustness.md): a centimetre fix cannot lock out a filter a decimetre off."""
    lo = std * std
    d = np.diag(R)
    if np.all(d >= lo):
        return R
    return R + np.diag(np.maximum(lo - d, 0.0))


def fix_model(nav: NavState, lever_b: np.ndarray, n: int, lat_deg: float, lon_deg: float,
              alt_m: float, cov_enu_m2: np.ndarray):
    """A position fix of the antenna at ``lever_b`` (base_link): ``z = r + C l``.

    ``y = r_fix - (r + C l)`` in local ENU metres; ``H = [I (pos), -[C l x] (att)]``;
    ``R`` = the fix covariance.
    """
    la = nav.C_bn @ lever_b
    y = nav.position_error_to(math.radians(lat_deg), math.radians(lon_deg), alt_m) - la
    H = np.zeros((3, n))
    H[:, POS] = np.eye(3)
    H[:, ATT] = -skew(la)
    return y, H, cov_enu_m2


def gnss_velocity_model(nav: NavState, lever_b: np.ndarray, n: int, w_raw: np.ndarray,
                        v_enu_mps: np.ndarray, axes: np.ndarray, var: np.ndarray):
    """GNSS velocity of the antenna: ``z = v + C (omega x l)`` on the measured ``axes``.

    ``omega = w_raw - b_g``; with the error convention the prediction changes by
    ``dv - [C (omega x l) x] phi + C [l x] dbg``.
    """
    w_b = w_raw - nav.b_g_radps
    lv = cross3(w_b, lever_b)
    v_ant = nav.v_enu_mps + nav.C_bn @ lv
    H = np.zeros((3, n))
    H[:, VEL] = np.eye(3)
    H[:, ATT] = -skew(nav.C_bn @ lv)
    H[:, BG] = nav.C_bn @ skew(lever_b)
    return (v_enu_mps - v_ant)[axes], H[axes], np.diag(var)


def body_point_velocity(nav: NavState, point_b: np.ndarray, w_raw: np.ndarray):
    """``v_l^b = C^T v + omega_eb^b x l`` and the design rows of its three components.

    ``omega_eb^b = w_raw - b_g - C^T omega_ie^n``. With ``C_true = exp([phi x]) C``,
    ``v_true = v + dv``, ``b_g,true = b_g + dbg``, to first order ``v_l^b`` changes by
    ``C^T dv + C^T [v x] phi + [l x] dbg``: returns ``(v_l, CT, CT [v x], [l x])``.
    """
    CT = nav.C_bn.T
    w_eb = w_raw - nav.b_g_radps - CT @ earth.earth_rate_enu(nav.lat_rad)
    v_l = CT @ nav.v_enu_mps + cross3(w_eb, point_b)
    return v_l, CT, CT @ skew(nav.v_enu_mps), skew(point_b)


def nhc_model(nav: NavState, point_b: np.ndarray, n: int, w_raw: np.ndarray, vertical: bool):
    """Non-holonomic constraint: the point ``l`` has no lateral (and vertical) body velocity,
    ``z = [v_l^b]_y(z) = 0`` (:func:`body_point_velocity`); returns ``(y, H)`` (``R`` is the
    caller's per-row sigma)."""
    v_l, d_v, d_att, d_bg = body_point_velocity(nav, point_b, w_raw)
    rows = slice(1, 3) if vertical else slice(1, 2)
    H = np.zeros((rows.stop - 1, n))
    H[:, VEL] = d_v[rows]
    H[:, ATT] = d_att[rows]
    H[:, BG] = d_bg[rows]
    return -v_l[rows], H


@kernel()
def nhc_row(C: np.ndarray, v: np.ndarray, b_g: np.ndarray, lat: float, w_raw: np.ndarray,
            point_b: np.ndarray, row: int, n: int) -> tuple:
    """Row ``row`` (1: lateral, 2: vertical) of :func:`nhc_model` as a kernel (:mod:`.jit`;
    issue 18, fifth pass: the NHC's row update in one call, :func:`~.constraints.nhc_update`):
    ``(y, h)`` with ``h`` the design row (n,), the same products in the same order as
    :func:`body_point_velocity` (``C``, ``v``, ``b_g``, ``lat``: the state)."""
    CT = C.T
    we = earth.OMEGA_E_RADPS
    w_eb = w_raw - b_g - np.dot(CT, np.array((0.0, we * math.cos(lat), we * math.sin(lat))))
    a0, a1, a2 = float(w_eb[0]), float(w_eb[1]), float(w_eb[2])  # cross3 on floats
    b0, b1, b2 = float(point_b[0]), float(point_b[1]), float(point_b[2])
    v_l = np.dot(CT, v) + np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))
    v0, v1, v2 = float(v[0]), float(v[1]), float(v[2])
    d_att = np.dot(CT, np.array(((0.0, -v2, v1), (v2, 0.0, -v0), (-v1, v0, 0.0))))
    lx = np.array(((0.0, -b2, b1), (b2, 0.0, -b0), (-b1, b0, 0.0)))  # [l x]
    h = np.zeros(n)
    h[3:6] = CT[row]
    h[6:9] = d_att[row]
    h[12:15] = lx[row]
    return -v_l[row], h


def odom_model(nav: NavState, point_b: np.ndarray, n: int, w_raw: np.ndarray, scale: float,
               sf_index: int | None, speed_mps: float):
    """Forward speed of ``l`` with a scale error ``s``: ``z = (1 + s) [v_l^b]_x``.

    The prediction changes by ``(1 + s) [C^T dv + C^T [v x] phi + [l x] dbg]_x + v_x ds``
    (the last on the scale state ``sf_index`` when it is in the filter); returns
    ``(y, H, v_x)``.
    """
    v_l, d_v, d_att, d_bg = body_point_velocity(nav, point_b, w_raw)
    v_x = float(v_l[0])
    k = 1.0 + scale
    H = np.zeros((1, n))
    H[0, VEL] = k * d_v[0]
    H[0, ATT] = k * d_att[0]
    H[0, BG] = k * d_bg[0]
    if sf_index is not None:
        H[0, sf_index] = v_x
    return np.array([float(speed_mps) - k * v_x]), H, v_x


def zupt_model(nav: NavState, n: int, std_mps: float):
    """Zero velocity at rest (every point of the body: no lever arm): ``y = -v``."""
    H = np.zeros((3, n))
    H[:, VEL] = np.eye(3)
    return -nav.v_enu_mps, H, np.eye(3) * std_mps**2


def zaru_model(nav: NavState, n: int, w_mean: np.ndarray, var: float):
    """Zero angular rate at rest: the mean raw rate is the bias plus the Earth rate,
    ``y = w_mean - b_g - C^T omega_ie``, ``H = [C^T [omega_ie x] (att), I (b_g)]``."""
    CT = nav.C_bn.T
    w_ie = earth.earth_rate_enu(nav.lat_rad)
    H = np.zeros((3, n))
    H[:, ATT] = CT @ skew(w_ie)
    H[:, BG] = np.eye(3)
    return w_mean - nav.b_g_radps - CT @ w_ie, H, np.eye(3) * var


def yaw_jacobian(C_bn: np.ndarray) -> tuple[float, np.ndarray]:
    """Yaw of ``base_link`` (ZYX, ENU) and its derivative w.r.t. the attitude error phi.

    ``yaw = atan2(C_10, C_00)``; with ``C <- exp([phi x]) C`` the first column ``c``
    changes by ``phi x c``, so ``d yaw = phi_u - C_20 (C_00 phi_e + C_10 phi_n) /
    (C_00^2 + C_10^2)``.
    """
    C = C_bn
    h2 = C[0, 0] ** 2 + C[1, 0] ** 2
    return (math.atan2(C[1, 0], C[0, 0]),
            np.array([-C[2, 0] * C[0, 0] / h2, -C[2, 0] * C[1, 0] / h2, 1.0]))


def heading_hold_model(nav: NavState, n: int, yaw0: float, var0: float, P_att: np.ndarray):
    """Heading hold at a standstill: the yaw stays at ``yaw0``, the one it had when the stop
    began, with its variance held at ``var0`` (that stop-start variance).

    The stored yaw is itself an estimate whose error is correlated with the present one, so an
    ordinary "yaw = stored" update would shrink the yaw variance below ``var0``
    (overconfidence). With the prior yaw variance ``p = h P_att h^T`` the row uses
    ``R = p p0 / (p - p0)``: the posterior variance is exactly ``p0`` and the estimate moves by
    ``(p - p0) / p`` of the change. ``y = wrap(yaw0 - yaw)``, ``H = h`` (:func:`yaw_jacobian`)
    on the attitude. Returns None when ``p`` has not grown above ``p0`` (nothing to hold).
    """
    yaw, h = yaw_jacobian(nav.C_bn)
    var = float(h @ P_att @ h)
    if not var > var0 * (1.0 + 1e-9):
        return None
    H = np.zeros((1, n))
    H[0, ATT] = h
    y = (yaw0 - yaw + math.pi) % (2.0 * math.pi) - math.pi
    return np.array([y]), H, np.array([[var * var0 / (var - var0)]])


def gnss_antenna(nav: NavState, lever_b: np.ndarray, w_raw: np.ndarray):
    """Antenna ECEF position and velocity, and the lever-arm terms ``C l`` and
    ``C (omega x l)`` (ENU), ``omega = w_raw - b_g``: ``(r_e, v_e, la, lv)``."""
    C_ne = earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad).T
    la = nav.C_bn @ lever_b
    lv = nav.C_bn @ cross3(w_raw - nav.b_g_radps, lever_b)
    r = earth.geodetic_to_ecef(nav.lat_rad, nav.lon_rad, nav.h_m) + C_ne @ la
    v = C_ne @ (nav.v_enu_mps + lv)
    return r, v, la, lv


def raw_rows(nav: NavState, lever_b: np.ndarray, n: int, w_raw: np.ndarray, clk,
             clk_b: int, clk_d: int, sats: list[UsableSat]
             ) -> tuple[list[Residual], list[Residual]]:
    """Pseudorange and pseudorange-rate rows of the tight update (:mod:`.tight`), the clock
    ``clk = [b, d]`` at error-state indices ``clk_b``, ``clk_d``.

    Antenna ``r_a = r + C l``, ``v_a = v + C (omega x l)`` (:func:`gnss_antenna`); residuals
    ``P_c - (|s - r_a| + b)`` and ``Pdot_c - (u . (v_s - v_a) + d)``; rows
    ``[-u^T, 0, u^T [C l x], 0, 0, 1, 0]`` and
    ``[g^T, -u^T, u^T [C (omega x l) x] - g^T [C l x], 0, -u^T C [l x], 0, 1]`` with ``u``
    the ENU unit line of sight and ``g`` the gradient of the rate with respect to position
    (:func:`.raw.predict_pseudorange_rate`); ``R`` the satellite's weighted sigma squared.
    Checked against numerical derivatives in test_tight_model.
    """
    C_en = earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad)
    r_a, v_a, la, lv = gnss_antenna(nav, lever_b, w_raw)
    S_la, S_lv, S_l = skew(la), skew(lv), skew(lever_b)
    pr, prr = [], []
    for s in sats:
        m = s.m
        rho, u = predict_pseudorange(m.sat_pos_ecef_m, r_a, clk[0])
        ue = C_en @ u
        H = np.zeros(n)
        H[POS] = -ue
        H[ATT] = ue @ S_la
        H[clk_b] = 1.0
        pr.append(Residual(m.svid, "pr", m.pr_corrected_m - rho, H, s.sigma_pr_m**2,
                           s.elevation_rad))
        if s.sigma_prr_mps is not None:
            rate, grad = predict_pseudorange_rate(m.sat_pos_ecef_m, m.sat_vel_ecef_mps, r_a,
                                                  v_a, clk[1])
            ge = C_en @ grad
            Hr = np.zeros(n)
            Hr[POS] = ge
            Hr[VEL] = -ue
            Hr[ATT] = ue @ S_lv - ge @ S_la
            Hr[BG] = -(ue @ nav.C_bn @ S_l)
            Hr[clk_d] = 1.0
            prr.append(Residual(m.svid, "prr", m.prr_corrected_mps - rate, Hr,
                                s.sigma_prr_mps**2, s.elevation_rad))
    return pr, prr
