"""Measurement models of the loosely coupled filter as pure functions (issue 15 item 6).

Each takes the nominal state (:class:`~.ins.NavState`), the filter dimension ``n`` (appended
states: odometer scale, receiver clock) and the measurement, and returns the innovation
``y = z - h(x_hat)``, the design matrix ``H`` w.r.t. the error state of :mod:`.ins` (true minus
estimated, ``C_true = exp([phi x]) C``) and the noise ``R``. No filter state is read or
changed: :class:`~.fusion.LooseFusion` decides when to apply them, gates and injects. The
derivations are in each docstring; the tests check them against numerical differentiation
(test_nhc_constraint, test_odometer) and closed-loop behaviour.
"""
from __future__ import annotations

import math

import numpy as np

from . import earth
from .ins import ATT, BG, POS, VEL, NavState
from .rotation import skew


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
    lv = np.cross(w_b, lever_b)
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
    v_l = CT @ nav.v_enu_mps + np.cross(w_eb, point_b)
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
