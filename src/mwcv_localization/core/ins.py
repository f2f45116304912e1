"""Strapdown INS mechanisation in the local-level ENU frame and its 15-state error model.

Thesis ch.6, Sec. 6.3.2. The nominal (whole) state is :class:`NavState`: geodetic position,
ENU velocity, the attitude ``C_b^n`` of the body (``base_link``, FLU) in the local-level ENU frame
at the current position, and the IMU biases. :func:`mechanize` integrates thesis eq. 6-13

    v_dot = C_b^n f^b - (2 Omega_ie^n + Omega_en^n) v^n + g^n

with WGS-84 normal gravity, Earth rate and transport rate, plus the attitude equation
``C_dot = C (omega_ib^b x) - (omega_in^n x) C`` and the curvilinear position rates of eq. 6-12.

The error state (:data:`POS` ... :data:`BG`) follows the block order of thesis eq. 6-11
(position, velocity, attitude, accelerometer bias, gyro bias). Definitions, all "true minus
estimated" (``x_true = x_hat + dx``):

* ``dr`` [m]: position error in ENU metres, ``dr = (d_lambda (R_N+h) cos(phi), d_phi (R_M+h),
  d_h)``. **Deviation:** eq. 6-11 uses radians of latitude/longitude; metres give a covariance
  that is not ill-conditioned (1 m = 1.6e-7 rad) and match Appendix 1, whose ``A12 = I`` only
  holds for a position error in metres.
* ``dv`` [m/s]: ENU velocity error.
* ``phi`` [rad]: attitude error about the ENU axes (thesis ``[dp, dr, dA]``), defined by
  ``C_true = exp([phi x]) C_hat`` (the "phi-angle" form: ``C_true`` refers to the local-level
  frame at the *true* position).
* ``dba`` [m/s^2], ``dbg`` [rad/s]: bias errors, with the IMU model ``f_meas = f + b_a + n_a``,
  ``omega_meas = omega + b_g + n_g``, each bias a first-order Gauss-Markov process (eq. 6-26).

:func:`error_dynamics` returns the ``F`` of eq. 6-28 for these definitions, derived term by
term from eq. 6-15, 6-20, 6-21, 6-22 and 6-24 and checked in the tests against numerical
differentiation of :func:`mechanize`. Where it differs from Appendix 1 (decisions, see
/work/shared/notes/thesis-gaps.md):

* A21 prints horizontal terms ``-g/r``: they belong to the psi-angle form (attitude error
  relative to the computed frame). In the phi-angle form used here normal gravity has no
  horizontal component in either frame, so only the vertical gradient ``-d(gamma)/dh`` and
  ``d(gamma)/d(lat)`` remain; the Earth-rate and transport-rate terms of eq. 6-21 (the
  "fourth term") are kept, not neglected, since they cost nothing.
* A23 (``F^l``), A24 and A35 (``R_b^l``) carry the signs of eq. 6-15/6-24 for an error defined
  as estimated minus true; with "true minus estimated" and biases added to the measurement
  they become ``-[f^n x]``, ``-C_b^n``, ``-C_b^n``.
* A11 (``-Omega_el``-like) is replaced by the exact linearisation of the metre position error
  (they differ by terms of order v/R ~ 1e-6 1/s); eq. 6-25 prints ``R_M`` where the east
  velocity needs ``R_N``.
* The sixth block row/column (GPS terms) of Appendix 1 is not part of the 15-state filter.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import earth
from .earth import normal_gravity, normal_gravity_dh, radii
from .jit import kernel
from .rotation import exp_so3, exp_so3_floats

N_STATES = 15
POS = slice(0, 3)
VEL = slice(3, 6)
ATT = slice(6, 9)
BA = slice(9, 12)
BG = slice(12, 15)
STATE_NAMES = ("dr_e", "dr_n", "dr_u", "dv_e", "dv_n", "dv_u", "phi_e", "phi_n", "phi_u",
               "dba_x", "dba_y", "dba_z", "dbg_x", "dbg_y", "dbg_z")

_I3 = np.eye(3)


@dataclass
class NavState:
    """Nominal navigation state of the strapdown INS.

    Attributes
    ----------
    lat_rad, lon_rad, h_m : float
        Geodetic latitude, longitude [rad] and ellipsoidal height [m] of ``base_link``.
    v_enu_mps : ndarray, shape (3,)
        Velocity over ground in the local ENU frame [m/s].
    C_bn : ndarray, shape (3, 3)
        Attitude ``C_b^n``: ``base_link`` (FLU) vectors to local ENU.
    b_a_mps2, b_g_radps : ndarray, shape (3,)
        Accelerometer and gyro bias estimates in ``base_link`` [m/s^2], [rad/s].
    """

    lat_rad: float
    lon_rad: float
    h_m: float
    v_enu_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    C_bn: np.ndarray = field(default_factory=lambda: np.eye(3))
    b_a_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))
    b_g_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def copy(self) -> "NavState":
        return NavState(self.lat_rad, self.lon_rad, self.h_m, self.v_enu_mps.copy(),
                        self.C_bn.copy(), self.b_a_mps2.copy(), self.b_g_radps.copy())

    def inject(self, dx) -> None:
        """Closed-loop correction: add an error-state estimate ``dx`` (15,) to the state.

        Position in ENU metres is turned back into latitude/longitude/height with the radii
        of curvature; the attitude is corrected multiplicatively, ``C <- exp([phi x]) C``.
        """
        # the position as Python floats (issue 18, fourth pass: numpy scalars made every later
        # float operation on it ~5x slower; the same IEEE results)
        self.lat_rad, self.lon_rad, self.h_m, self.v_enu_mps, self.C_bn, self.b_a_mps2, \
            self.b_g_radps = inject_state(float(self.lat_rad), float(self.lon_rad),
                                          float(self.h_m), self.v_enu_mps, self.C_bn,
                                          self.b_a_mps2, self.b_g_radps, dx)

    def position_error_to(self, lat_rad: float, lon_rad: float, h_m: float) -> np.ndarray:
        """ENU metres from this state's position to a geodetic point (the ``dr`` convention).

        Exactly inverts :meth:`inject`'s position part to first order; used for the GNSS
        position innovation so that no flat-Earth datum enters the filter.
        """
        R_M, R_N = earth.radii(self.lat_rad)
        h = self.h_m
        dlon = (lon_rad - self.lon_rad + math.pi) % (2.0 * math.pi) - math.pi
        return np.array([dlon * (R_N + h) * math.cos(self.lat_rad),
                         (lat_rad - self.lat_rad) * (R_M + h), h_m - h])


@kernel(calls=(radii, exp_so3_floats))
def inject_state(lat: float, lon: float, h: float, v: np.ndarray, C: np.ndarray, b_a: np.ndarray,
                 b_g: np.ndarray, dx: np.ndarray) -> tuple:
    """:meth:`NavState.inject`'s arithmetic (a kernel, :mod:`.jit`): the new ``(lat, lon, h, v,
    C, b_a, b_g)`` after adding ``dx`` (15,). Position in ENU metres back to latitude, longitude
    and height with the radii of curvature; the attitude multiplicatively,
    ``C <- exp([phi x]) C``."""
    R_M, R_N = radii(lat)
    lat1 = lat + float(dx[1]) / (R_M + h)  # floats, not numpy scalars (in Python: their speed)
    lon1 = lon + float(dx[0]) / ((R_N + h) * math.cos(lat1))
    E = np.array(exp_so3_floats(float(dx[6]), float(dx[7]), float(dx[8]))).reshape(3, 3)
    return (lat1, lon1, h + float(dx[2]), v + dx[3:6], np.dot(E, C), b_a + dx[9:12],
            b_g + dx[12:15])


@kernel()
def frame_rates(lat: float, h: float, ve: float, vn: float) -> tuple:
    """What both mechanisations need of the Earth at the vehicle, on floats: sin and cos of the
    latitude, the radii of curvature plus height ``R_M + h``, ``R_N + h`` (eq. 6-12, the same
    WGS-84 model as :func:`~.earth.radii`, from the sine already at hand), the Earth rate
    omega_ie^n (north, up) and the transport rate omega_en^n (thesis, below eq. 6-15)."""
    sl, cl = math.sin(lat), math.cos(lat)
    den = 1.0 - earth.E2 * (sl * sl)
    R_N = earth.A_M / math.sqrt(den)
    R_M = R_N * (1.0 - earth.E2) / den
    RMh, RNh = R_M + h, R_N + h
    we = earth.OMEGA_E_RADPS
    return (sl, cl, RMh, RNh, we * cl, we * sl, -vn / RMh, ve / RNh, ve * sl / (cl * RNh))


_frame_rates = frame_rates  # (its former name)


def mechanize(nav: NavState, omega_b_radps, f_b_mps2, dt_s: float) -> np.ndarray:
    """Advance the nominal state by one IMU interval (in place).

    Parameters
    ----------
    nav : NavState
        State at the start of the interval; overwritten with the state at its end.
    omega_b_radps : ndarray, shape (3,)
        Bias-corrected mean angular rate ``omega_ib^b`` over the interval [rad/s].
    f_b_mps2 : ndarray, shape (3,)
        Bias-corrected mean specific force ``f^b`` over the interval [m/s^2].
    dt_s : float
        Interval length [s], > 0.

    Returns
    -------
    ndarray, shape (3,)
        The specific force in the navigation frame ``f^n`` used (for the error model).

    Notes
    -----
    Attitude: ``C <- (I - [omega_in^n dt x]) C exp([omega_ib^b dt x])`` (exact body increment,
    first order in the Earth + transport rate, whose angle per step is < 1e-6 rad for a ground
    vehicle). Velocity: thesis eq. 6-13 with the specific force rotated by the mean of the old
    and new attitude (second order). Position: eq. 6-12 with the mean of old and new
    velocity (trapezoidal).
    """
    lat, h = nav.lat_rad, nav.h_m
    v = nav.v_enu_mps
    ve, vn, vu = float(v[0]), float(v[1]), float(v[2])
    sl, cl, RMh, RNh, wie_n, wie_u, wen_e, wen_n, wen_u = _frame_rates(lat, h, ve, vn)
    C0 = nav.C_bn
    th = dt_s * (wen_e), dt_s * (wie_n + wen_n), dt_s * (wie_u + wen_u)
    Cn = np.array([[1.0, th[2], -th[1]], [-th[2], 1.0, th[0]], [th[1], -th[0], 1.0]])
    C1 = Cn @ (C0 @ exp_so3(np.asarray(omega_b_radps) * dt_s))
    f_n = 0.5 * ((C0 + C1) @ f_b_mps2)
    g = earth.normal_gravity(lat, h)
    # Coriolis + centripetal: (2 omega_ie + omega_en) x v
    ax, ay, az = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u
    cor = (ay * vu - az * vn, az * ve - ax * vu, ax * vn - ay * ve)
    ve1 = ve + (f_n[0] - cor[0]) * dt_s
    vn1 = vn + (f_n[1] - cor[1]) * dt_s
    vu1 = vu + (f_n[2] - cor[2] - g) * dt_s
    nav.h_m = h + 0.5 * (vu + vu1) * dt_s
    nav.lat_rad = lat + 0.5 * (vn + vn1) / RMh * dt_s
    nav.lon_rad = nav.lon_rad + 0.5 * (ve + ve1) / (RNh * cl) * dt_s
    nav.v_enu_mps = np.array([ve1, vn1, vu1])
    nav.C_bn = C1
    return f_n


def mechanize_floats(nav: NavState, C0, w: tuple, f: tuple, dt_s: float
                     ) -> tuple[tuple, tuple]:
    """:func:`mechanize` on plain floats (the IMU-rate hot path, issue 18): :func:`mechanize_step`
    on ``nav``'s position and velocity, which it updates in place.

    ``C0``: ``nav.C_bn`` as 9 floats, row-major; ``w``, ``f``: the bias-corrected mean rate and
    specific force (3 floats each). Returns ``(C1, f_n)``: the new attitude as 9 floats (the
    caller stores it) and the specific force in ENU."""
    ve, vn, vu = nav.v_enu_mps.tolist()
    lat, lon, h, ve1, vn1, vu1, C1, fe, fn, fu = mechanize_step(
        nav.lat_rad, nav.lon_rad, nav.h_m, ve, vn, vu, tuple(C0), w[0], w[1], w[2], f[0], f[1],
        f[2], dt_s)
    nav.lat_rad, nav.lon_rad, nav.h_m = lat, lon, h
    nav.v_enu_mps = np.array((ve1, vn1, vu1))
    return C1, (fe, fn, fu)


@kernel(calls=(frame_rates, exp_so3_floats, normal_gravity))
def mechanize_step(lat: float, lon: float, h: float, ve: float, vn: float, vu: float, C0: tuple,
                   w0: float, w1: float, w2: float, f0: float, f1: float, f2: float,
                   dt_s: float) -> tuple:
    """:func:`mechanize` on floats, the kernel of the IMU-rate hot path (issue 18; compiled by
    :mod:`.jit` in ``mwcv fuse``): the same equations term by term, without a numpy call per
    3-vector (each costs ~1 us of overhead, the float arithmetic ~50 ns).

    ``C0``: the attitude ``C_b^n`` as 9 floats, row-major; ``w``, ``f``: the bias-corrected mean
    rate and specific force. Returns ``(lat, lon, h, ve, vn, vu, C1, fe, fn, fu)``: the state
    at the end of the step (``C1`` as 9 floats) and the specific force in ENU. The sums run in
    another order than numpy's 3x3 products, so the results differ from :func:`mechanize` by
    rounding (1e-16 relative a step; tests/unit/localization/test_fusion_fast.py bounds what
    that does to a whole drive).
    """
    sl, cl, RMh, RNh, wie_n, wie_u, wen_e, wen_n, wen_u = frame_rates(lat, h, ve, vn)
    t0, t1, t2 = dt_s * wen_e, dt_s * (wie_n + wen_n), dt_s * (wie_u + wen_u)
    # body increment exp([omega dt x]) (Rodrigues)
    e00, e01, e02, e10, e11, e12, e20, e21, e22 = exp_so3_floats(w0 * dt_s, w1 * dt_s, w2 * dt_s)
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = C0
    # B = C0 E
    b00 = m00 * e00 + m01 * e10 + m02 * e20
    b01 = m00 * e01 + m01 * e11 + m02 * e21
    b02 = m00 * e02 + m01 * e12 + m02 * e22
    b10 = m10 * e00 + m11 * e10 + m12 * e20
    b11 = m10 * e01 + m11 * e11 + m12 * e21
    b12 = m10 * e02 + m11 * e12 + m12 * e22
    b20 = m20 * e00 + m21 * e10 + m22 * e20
    b21 = m20 * e01 + m21 * e11 + m22 * e21
    b22 = m20 * e02 + m21 * e12 + m22 * e22
    # C1 = (I - [theta x]) B, rows [1, t2, -t1], [-t2, 1, t0], [t1, -t0, 1]
    c0, c1, c2 = b00 + t2 * b10 - t1 * b20, b01 + t2 * b11 - t1 * b21, b02 + t2 * b12 - t1 * b22
    c3, c4, c5 = -t2 * b00 + b10 + t0 * b20, -t2 * b01 + b11 + t0 * b21, -t2 * b02 + b12 + t0 * b22
    c6, c7, c8 = t1 * b00 - t0 * b10 + b20, t1 * b01 - t0 * b11 + b21, t1 * b02 - t0 * b12 + b22
    fe = 0.5 * ((m00 + c0) * f0 + (m01 + c1) * f1 + (m02 + c2) * f2)
    fn = 0.5 * ((m10 + c3) * f0 + (m11 + c4) * f1 + (m12 + c5) * f2)
    fu = 0.5 * ((m20 + c6) * f0 + (m21 + c7) * f1 + (m22 + c8) * f2)
    g = normal_gravity(lat, h)
    ax, ay, az = wen_e, 2.0 * wie_n + wen_n, 2.0 * wie_u + wen_u
    ve1 = ve + (fe - (ay * vu - az * vn)) * dt_s
    vn1 = vn + (fn - (az * ve - ax * vu)) * dt_s
    vu1 = vu + (fu - (ax * vn - ay * ve) - g) * dt_s
    return (lat + 0.5 * (vn + vn1) / RMh * dt_s, lon + 0.5 * (ve + ve1) / (RNh * cl) * dt_s,
            h + 0.5 * (vu + vu1) * dt_s, ve1, vn1, vu1, (c0, c1, c2, c3, c4, c5, c6, c7, c8),
            fe, fn, fu)


@kernel(calls=(mechanize_step,))
def propagate_step(lat: float, lon: float, h: float, ve: float, vn: float, vu: float,
                   C0: tuple, w: tuple, f: tuple, b_g: tuple, b_a: tuple, dt_s: float,
                   fa: tuple, Ca: tuple) -> tuple:
    """One mechanisation step of :meth:`~.navfilter.NavFilter.propagate` with its accumulators
    (the kernel the fusion core calls once per IMU sample, :mod:`.jit`): :func:`mechanize_step`
    with the raw mean rates ``w``, ``f`` minus the biases, then ``fa += f_n dt`` and
    ``Ca += C1 dt`` (the mean specific force and attitude of the covariance period).
    Returns ``(lat, lon, h, ve, vn, vu, C1, fa, Ca)`` (tuples of 3 and 9 floats)."""
    lat, lon, h, ve, vn, vu, C1, fe, fn, fu = mechanize_step(
        lat, lon, h, ve, vn, vu, C0, w[0] - b_g[0], w[1] - b_g[1], w[2] - b_g[2],
        f[0] - b_a[0], f[1] - b_a[1], f[2] - b_a[2], dt_s)
    fa = (fa[0] + fe * dt_s, fa[1] + fn * dt_s, fa[2] + fu * dt_s)
    Ca = (Ca[0] + C1[0] * dt_s, Ca[1] + C1[1] * dt_s, Ca[2] + C1[2] * dt_s,
          Ca[3] + C1[3] * dt_s, Ca[4] + C1[4] * dt_s, Ca[5] + C1[5] * dt_s,
          Ca[6] + C1[6] * dt_s, Ca[7] + C1[7] * dt_s, Ca[8] + C1[8] * dt_s)
    return lat, lon, h, ve, vn, vu, C1, fa, Ca


def reorthonormalize(C) -> np.ndarray:
    """One step of ``C <- C + 0.5 (I - C C^T) C``: removes first-order drift from SO(3)."""
    return C + 0.5 * (_I3 - C @ C.T) @ C


@kernel()
def _gravity_dlat(lat_rad: float) -> float:
    """d(gamma)/d(lat) of Somigliana's formula at the ellipsoid [m/s^2 per rad]."""
    s, c = math.sin(lat_rad), math.cos(lat_rad)
    d = 1.0 - earth.E2 * s * s
    return earth.GAMMA_E_MPS2 * (2.0 * earth.K_SOMIGLIANA * s * c / math.sqrt(d)
                                 + (1.0 + earth.K_SOMIGLIANA * s * s) * earth.E2 * s * c / d**1.5)


def error_dynamics(nav: NavState, f_n_mps2, C_bn=None, tau_a_s: float = math.inf,
                   tau_g_s: float = math.inf) -> np.ndarray:
    """Continuous-time error dynamics matrix ``F`` (15x15) of thesis eq. 6-28.

    Parameters
    ----------
    nav : NavState
        Linearisation point (position, velocity; attitude unless ``C_bn`` is given).
    f_n_mps2 : ndarray, shape (3,)
        Specific force in ENU [m/s^2] (mean over the propagation interval).
    C_bn : ndarray, shape (3, 3), optional
        Attitude to use for the bias couplings (mean over the interval); default ``nav.C_bn``.
    tau_a_s, tau_g_s : float
        Gauss-Markov correlation times ``1/beta`` of the accelerometer and gyro biases [s]
        (eq. 6-26); ``inf`` = random constant.

    Returns
    -------
    F : ndarray, shape (15, 15)

    Notes
    -----
    Blocks (rows/cols r, v, phi, ba, bg; derivation in the module docstring)::

        F_rr = d(dr_dot)/d(dr)          F_rv = I                         (A11, A12)
        F_vr = [v x] M_r + dg/dr        F_vv = -[(2w_ie + w_en) x] + [v x] M_v
        F_vphi = -[f^n x]               F_vba = -C_b^n                   (A21-A24)
        F_phir = -d(w_in)/d(dr)         F_phiv = -M_v                    (eq. 6-25)
        F_phiphi = -[w_in x]            F_phibg = -C_b^n                 (A33, A35)
        F_baba = -I / tau_a             F_bgbg = -I / tau_g              (A44, A55)

    with ``M_r = d(2 w_ie + w_en)/d(dr)`` and ``M_v = d(w_en)/d(dv)``.
    """
    C = nav.C_bn if C_bn is None else C_bn
    ve, vn, vu = float(nav.v_enu_mps[0]), float(nav.v_enu_mps[1]), float(nav.v_enu_mps[2])
    fe, fn, fu = float(f_n_mps2[0]), float(f_n_mps2[1]), float(f_n_mps2[2])
    return error_dynamics_floats(float(nav.lat_rad), float(nav.h_m), ve, vn, vu, fe, fn, fu,
                                 np.ascontiguousarray(C, dtype=float), float(tau_a_s),
                                 float(tau_g_s))


# the Earth model's functions the kernels below call (compiled with them, jit.py)
kernel()(normal_gravity)
kernel()(normal_gravity_dh)
kernel()(radii)


@kernel(calls=(radii, _gravity_dlat, normal_gravity_dh))
def error_dynamics_floats(lat: float, h: float, ve: float, vn: float, vu: float, fe: float,
                          fn: float, fu: float, C: np.ndarray, tau_a_s: float,
                          tau_g_s: float) -> np.ndarray:
    """:func:`error_dynamics` of the linearisation point as floats (``C``: the 3x3 attitude for
    the bias couplings): the kernel (:mod:`.jit`)."""
    R_M, R_N = radii(lat)
    RMh, RNh = R_M + h, R_N + h
    sl, cl = math.sin(lat), math.cos(lat)
    tl = sl / cl
    we = earth.OMEGA_E_RADPS
    F = np.zeros((N_STATES, N_STATES))
    # --- position (eq. 6-12 in metres; dR_N/dlat: the east metre scale changes with latitude)
    dRN = R_N * earth.E2 * sl * cl / (1.0 - earth.E2 * sl * sl)
    F[0, 0] = vu / RNh - tl * vn / RMh + dRN * vn / (RMh * RNh)
    F[0, 1] = ve * tl / RMh - ve * dRN / (RNh * RMh)
    F[0, 2] = -ve / RNh
    F[1, 1] = vu / RMh
    F[1, 2] = -vn / RMh
    F[0, 3] = F[1, 4] = F[2, 5] = 1.0
    # --- partial derivatives of the frame rates
    # M_v = d(w_en)/d(dv), columns E N U:  [[0, -1/RMh, 0], [1/RNh, 0, 0], [tl/RNh, 0, 0]]
    # d(w_ie)/d(dr): only the north column (latitude), d(w_en)/d(dr): north and up columns
    a_n = (0.0, -we * sl / RMh, we * cl / RMh)  # d(w_ie)/d(dr_n)
    b_n = (0.0, 0.0, ve / (cl * cl * RNh * RMh))  # d(w_en)/d(dr_n)
    b_u = (vn / RMh**2, -ve / RNh**2, -ve * tl / RNh**2)  # d(w_en)/d(dr_u)
    # --- velocity (eq. 6-15 .. 6-22): F_vr = [v x] d(2 w_ie + w_en)/d(dr) + dg/dr
    m_n = (2.0 * a_n[0] + b_n[0], 2.0 * a_n[1] + b_n[1], 2.0 * a_n[2] + b_n[2])
    F[3, 1] = vn * m_n[2] - vu * m_n[1]
    F[4, 1] = vu * m_n[0] - ve * m_n[2]
    F[5, 1] = ve * m_n[1] - vn * m_n[0] - _gravity_dlat(lat) / RMh
    F[3, 2] = vn * b_u[2] - vu * b_u[1]
    F[4, 2] = vu * b_u[0] - ve * b_u[2]
    F[5, 2] = ve * b_u[1] - vn * b_u[0] - normal_gravity_dh(lat, h)
    # F_vv = -[(2 w_ie + w_en) x] + [v x] M_v
    wx, wy, wz = -vn / RMh, 2.0 * we * cl + ve / RNh, 2.0 * we * sl + ve * tl / RNh
    F[3, 4], F[3, 5] = wz, -wy
    F[4, 3], F[4, 5] = -wz, wx
    F[5, 3], F[5, 4] = wy, -wx
    # [v x] M_v: M_v columns: E -> (0, 1/RNh, tl/RNh), N -> (-1/RMh, 0, 0)
    F[3, 3] += vn * tl / RNh - vu / RNh
    F[4, 3] += -ve * tl / RNh
    F[5, 3] += ve / RNh
    F[4, 4] += -vu / RMh
    F[5, 4] += vn / RMh
    # F_vphi = -[f^n x], F_vba = -C
    F[3, 7], F[3, 8] = fu, -fn
    F[4, 6], F[4, 8] = -fu, fe
    F[5, 6], F[5, 7] = fn, -fe
    F[3:6, 9:12] = -C
    # --- attitude (eq. 6-24, 6-25): F_phir = -d(w_in)/d(dr), F_phiv = -M_v, F_phiphi = -[w_in x]
    F[7, 1] = -(a_n[1] + b_n[1])
    F[8, 1] = -(a_n[2] + b_n[2])
    F[6, 2], F[7, 2], F[8, 2] = -b_u[0], -b_u[1], -b_u[2]
    F[6, 4] = 1.0 / RMh
    F[7, 3] = -1.0 / RNh
    F[8, 3] = -tl / RNh
    ix, iy, iz = -vn / RMh, we * cl + ve / RNh, we * sl + ve * tl / RNh
    F[6, 7], F[6, 8] = iz, -iy
    F[7, 6], F[7, 8] = -iz, ix
    F[8, 6], F[8, 7] = iy, -ix
    F[6:9, 12:15] = -C
    # --- biases, first-order Gauss-Markov (eq. 6-26 and the gyro equation below it)
    if math.isfinite(tau_a_s):
        F[9, 9] = F[10, 10] = F[11, 11] = -1.0 / tau_a_s
    if math.isfinite(tau_g_s):
        F[12, 12] = F[13, 13] = F[14, 14] = -1.0 / tau_g_s
    return F


def process_noise(accel_noise_density: float, gyro_noise_density: float,
                  accel_bias_std: float, accel_bias_tau_s: float,
                  gyro_bias_std: float, gyro_bias_tau_s: float) -> np.ndarray:
    """Continuous-time process noise ``G Q G^T`` (15x15, diagonal) of eq. 6-28.

    Parameters
    ----------
    accel_noise_density : float
        Accelerometer white noise (velocity random walk) [m/s^2/sqrt(Hz)].
    gyro_noise_density : float
        Gyro white noise (angle random walk) [rad/s/sqrt(Hz)].
    accel_bias_std, gyro_bias_std : float
        Gauss-Markov steady-state standard deviations ``sigma`` [m/s^2], [rad/s].
    accel_bias_tau_s, gyro_bias_tau_s : float
        Correlation times ``1/beta`` [s]; ``inf`` turns the bias into a random walk whose
        density is then ``bias_std`` per sqrt(s).

    Notes
    -----
    The white noises enter as ``-C_b^n n``; for the same density on all three axes
    ``C q C^T = q I``, so the rotation drops out. The bias driving noise is
    ``sqrt(2 beta sigma^2) w(t)`` (thesis eq. 6-26), i.e. spectral density ``2 sigma^2 / tau``.
    """
    q = np.zeros(N_STATES)
    q[VEL] = accel_noise_density**2
    q[ATT] = gyro_noise_density**2
    q[BA] = (2.0 * accel_bias_std**2 / accel_bias_tau_s) if math.isfinite(accel_bias_tau_s) \
        else accel_bias_std**2
    q[BG] = (2.0 * gyro_bias_std**2 / gyro_bias_tau_s) if math.isfinite(gyro_bias_tau_s) \
        else gyro_bias_std**2
    return np.diag(q)


@kernel()
def discretize(F: np.ndarray, Qc: np.ndarray, T_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Transition matrix and discrete process noise over ``T_s`` (thesis eq. 6-4, 6-5).

    Returns
    -------
    Phi, Qd : ndarray
        ``Phi = I + F T + (F T)^2 / 2`` and
        ``Qd = Qc T + (F Qc + Qc F^T) T^2 / 2 + F Qc F^T T^3 / 3``.

    Notes
    -----
    Eq. 6-4 keeps only ``I + F dt``; one more term is kept here because the covariance is
    propagated at a lower rate than the mechanisation (``T`` up to ~0.1 s, see
    :class:`~mwcv_localization.core.fusion.LooseFusion`). ``Qd`` is the integral of eq. 6-5,
    ``int_0^T Phi(s) Qc Phi(s)^T ds``, expanded to third order in ``T``; the tests compare both
    with the exact Van Loan matrix exponential.
    """
    FT = F * T_s
    Phi = np.eye(F.shape[0]) + FT + 0.5 * (FT @ FT)
    FQ = F @ Qc
    Qd = Qc * T_s + (FQ + FQ.T) * (0.5 * T_s * T_s) + (FQ @ F.T) * (T_s**3 / 3.0)
    return Phi, 0.5 * (Qd + Qd.T)


@kernel(calls=(error_dynamics_floats, discretize))
def propagate_cov15(P: np.ndarray, lat: float, h: float, ve: float, vn: float, vu: float,
                    fe: float, fn: float, fu: float, C: np.ndarray, Qc: np.ndarray, T_s: float,
                    tau_a_s: float, tau_g_s: float) -> np.ndarray:
    """The covariance propagation of the 15-state filter over ``T_s`` in one kernel
    (:mod:`.jit`): ``F`` at the linearisation point (:func:`error_dynamics_floats`: the mean
    specific force ``f`` and attitude ``C`` of the period), ``Phi``, ``Qd``
    (:func:`discretize`) and ``P <- Phi P Phi^T + Qd``, symmetrised: the numpy calls of
    :meth:`~.eskf.ErrorStateKF.predict` in the same order."""
    F = error_dynamics_floats(lat, h, ve, vn, vu, fe, fn, fu, C, tau_a_s, tau_g_s)
    Phi, Qd = discretize(F, Qc, T_s)
    P1 = np.dot(np.dot(Phi, P), Phi.T) + Qd
    return 0.5 * (P1 + P1.T)


@kernel(calls=(error_dynamics_floats, discretize))
def propagate_cov_blocks(P: np.ndarray, lat: float, h: float, ve: float, vn: float, vu: float,
                         fe: float, fn: float, fu: float, C: np.ndarray, Qc: np.ndarray,
                         T_s: float, tau_a_s: float, tau_g_s: float, Phi_x: np.ndarray,
                         Qd_x: np.ndarray) -> np.ndarray:
    """:func:`propagate_cov15` for a filter with appended states (issue 18, sixth pass: the tight
    coupling's receiver clock, the odometer's scale; :class:`~.navfilter.StateBlock`): ``Phi_x``,
    ``Qd_x`` the appended states' transition and process noise over ``T_s`` (their blocks on
    the diagonal, uncorrelated with the INS errors), placed after the 15 INS states as
    :meth:`~.navfilter.NavFilter.propagate_cov` placed them, then ``P <- Phi P Phi^T + Qd``
    symmetrised (:meth:`~.eskf.ErrorStateKF.predict`'s numpy calls in their order)."""
    F = error_dynamics_floats(lat, h, ve, vn, vu, fe, fn, fu, C, tau_a_s, tau_g_s)
    Phi, Qd = discretize(F, Qc, T_s)
    n, m = P.shape[0], Phi.shape[0]
    Phi_n, Qd_n = np.eye(n), np.zeros((n, n))
    Phi_n[:m, :m] = Phi
    Qd_n[:m, :m] = Qd
    Phi_n[m:, m:] = Phi_x
    Qd_n[m:, m:] = Qd_x
    P1 = np.dot(np.dot(Phi_n, P), Phi_n.T) + Qd_n
    return 0.5 * (P1 + P1.T)


@kernel(calls=(propagate_step, propagate_cov15))
def imu_step(lat: float, lon: float, h: float, ve: float, vn: float, vu: float, C0: tuple,
             w: tuple, f: tuple, b_g: tuple, b_a: tuple, dt_s: float, fa: tuple, Ca: tuple,
             T_acc: float, cov_period_s: float, P: np.ndarray, Qc: np.ndarray, tau_a_s: float,
             tau_g_s: float) -> tuple:
    """One IMU step of the 15-state filter in one kernel call (issue 18, fifth pass: the Python
    of :meth:`~.navfilter.NavFilter.propagate_cov` around the covariance kernel was a quarter
    of a covariance step): :func:`propagate_step`, then, once the accumulated ``T_acc`` reaches
    ``cov_period_s``, the covariance step of ``propagate_cov`` and ``_after_cov`` in their order
    (the state's finiteness, ``F`` from the period's means ``fa / T``, ``Ca / T``,
    :func:`propagate_cov15`, the covariance's finiteness, the Gauss-Markov decay of the bias
    estimates over ``T``; the accumulators reset).

    Returns ``(lat, lon, h, ve, vn, vu, C1, fa, Ca, T_acc, P, b_g, b_a, status)``; ``status``
    0: no covariance step (``P`` and the biases as given), 1: a covariance step, 2: the state
    became non-finite (before the step: nothing else done), 3: the covariance did."""
    lat, lon, h, ve, vn, vu, C1, fa, Ca = propagate_step(lat, lon, h, ve, vn, vu, C0, w, f,
                                                         b_g, b_a, dt_s, fa, Ca)
    T = T_acc + dt_s
    if T < cov_period_s:
        return lat, lon, h, ve, vn, vu, C1, fa, Ca, T, P, b_g, b_a, 0
    # a sum is finite iff every term is (the state's 15 numbers cannot overflow)
    s = lat + lon + h + (ve + vn + vu)
    for c in C1:
        s += c
    if not math.isfinite(s):
        return lat, lon, h, ve, vn, vu, C1, fa, Ca, T, P, b_g, b_a, 2
    C = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            C[i, j] = Ca[3 * i + j] / T
    P = propagate_cov15(P, lat, h, ve, vn, vu, fa[0] / T, fa[1] / T, fa[2] / T, C, Qc, T,
                        tau_a_s, tau_g_s)
    if not math.isfinite(P.sum()):
        return lat, lon, h, ve, vn, vu, C1, fa, Ca, T, P, b_g, b_a, 3
    ea, eg = math.exp(-T / tau_a_s), math.exp(-T / tau_g_s)
    return (lat, lon, h, ve, vn, vu, C1, (0.0, 0.0, 0.0), (0.0,) * 9, 0.0, P,
            (b_g[0] * eg, b_g[1] * eg, b_g[2] * eg), (b_a[0] * ea, b_a[1] * ea, b_a[2] * ea), 1)
