"""Simulated GPS: orbits, signal geometry, measurement statistics, visibility and the LS fix.

Independent references: a two-body numerical integration for the orbits, the relativistic
clock identity -2 r.v / c^2, an inertial-frame light-time solution for the pseudoranges,
the ellipsoid normal for elevations, chi-square bounds for noise and NEES.
"""
import math

import numpy as np
import pytest
from scipy import stats
from scipy.integrate import solve_ivp

from mwcv_msgs_py.bag import typestore
from mwcv_msgs_py.geodesy import Datum, GpsEpoch, geodetic_to_ecef, rot_ecef_to_enu
from mwcv_sim.core.gnss import (Almanac, GnssConfig, GnssReceiver, ReceiverClock, VisibilitySchedule,
                                sat_states, solve_kepler)
from mwcv_sim.msgs import bag_types, fix_msg, raw_msg, vel_msg

C_LIGHT = 299792458.0
W_E = 7.2921151467e-5
GM = 3.986005e14
DATUM = Datum(43.9455, -78.8964, 84.0)
DATUM0 = Datum(43.9455, -78.8964, 0.0)  # on the ellipsoid: its gradient normal is the geodetic up
START = GpsEpoch(1987, 585000.0)
QUIET = dict(pr_sigma_m=0.0, pr_correlated_sigma_m=0.0, prr_sigma_mps=0.0, iono_vertical_delay_m=0.0,
             tropo_zenith_delay_m=0.0, clock_h0=0.0, clock_h_2=0.0)


@pytest.fixture(scope="module")
def alm():
    return Almanac.load()


def _r3(theta):
    """Coordinates in a frame rotated by +theta about z (ECI -> ECEF when theta = W_E t)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


def _eci(alm, tk):
    """Inertial states (axes = ECEF at the start of the almanac week) of all satellites."""
    st = sat_states(alm, tk)
    R = _r3(W_E * (tk + alm.toa_s)).T
    w = np.array([0.0, 0.0, W_E])
    return (R @ st.pos_m.T).T, (R @ (st.vel_mps + np.cross(w, st.pos_m)).T).T


def _normal(r):
    a, b = 6378137.0, 6378137.0 * (1 - 1 / 298.257223563)
    n = np.array([r[0] / a**2, r[1] / a**2, r[2] / b**2])
    return n / np.linalg.norm(n)


def _one_sat(**over):
    sat = dict(prn=7, health=0, e=0.011, i0=0.96, omega_dot=0.0, sqrt_a=5153.6, omega0=2.4, w=-2.5,
               m0=2.48, af0=2e-4, af1=-7e-12)
    sat.update(over)
    return Almanac.from_dict({"week": 1987, "toa_s": 589824.0, "satellites": [sat]})


def test_kepler_solution_satisfies_the_equation():
    rng = np.random.default_rng(0)
    M, e = rng.uniform(-10, 10, 1000), rng.uniform(0, 0.1, 1000)
    E = solve_kepler(M, e)
    assert np.max(np.abs(E - e * np.sin(E) - M)) < 1e-13


def test_orbit_matches_a_two_body_integration():
    a1 = _one_sat()
    r0, v0 = _eci(a1, 0.0)
    sol = solve_ivp(lambda t, x: np.r_[x[3:], -GM * x[:3] / np.linalg.norm(x[:3]) ** 3], (0.0, 7200.0),
                    np.r_[r0[0], v0[0]], method="DOP853", rtol=1e-12, atol=1e-6, dense_output=True)
    for t in (600.0, 3600.0, 7200.0):
        r, v = _eci(a1, t)
        assert np.linalg.norm(r[0] - sol.sol(t)[:3]) < 0.01
        assert np.linalg.norm(v[0] - sol.sol(t)[3:]) < 1e-5
    # vis-viva for every almanac orbit (inertial speed; node precession removed: it is not
    # two-body motion and adds omega_dot x r, ~0.2 m/s)
    import dataclasses
    alm = dataclasses.replace(Almanac.load(), omega_dot=np.zeros(31))
    r, v = _eci(alm, 1234.0)
    A = alm.sqrt_a**2
    rn = np.linalg.norm(r, axis=1)
    assert np.all((rn >= A * (1 - alm.e) - 1e-3) & (rn <= A * (1 + alm.e) + 1e-3))
    assert np.allclose(np.linalg.norm(v, axis=1), np.sqrt(GM * (2 / rn - 1 / A)), atol=1e-6)


def test_orbit_plane_precesses_at_the_almanac_rate():
    """Inertially, the node longitude is omega0 + omega_dot t_k: the satellite stays in that plane."""
    od, i0, om0 = -8.0e-9, 0.96, 2.4
    a1 = _one_sat(omega_dot=od, i0=i0, omega0=om0)
    for t in np.linspace(0.0, 43200.0, 13):
        r, _ = _eci(a1, t)
        node = om0 + od * t
        n = np.array([math.sin(i0) * math.sin(node), -math.sin(i0) * math.cos(node), math.cos(i0)])
        assert abs(r[0] @ n) < 1e-3
    r, _ = _eci(a1, 43200.0)  # and not in the plane of a fixed node (~770 m off after 12 h)
    n0 = np.array([math.sin(i0) * math.sin(om0), -math.sin(i0) * math.cos(om0), math.cos(i0)])
    assert abs(r[0] @ n0) > 100.0


def test_velocity_is_the_derivative_of_position(alm):
    h = 0.01
    st = sat_states(alm, 100.0)
    fd = (sat_states(alm, 100.0 + h).pos_m - sat_states(alm, 100.0 - h).pos_m) / (2 * h)
    assert np.max(np.abs(st.vel_mps - fd)) < 1e-5
    dfd = (sat_states(alm, 100.0 + h).clock_bias_s - sat_states(alm, 100.0 - h).clock_bias_s) / (2 * h)
    assert np.max(np.abs(st.clock_drift_sps - dfd)) < 1e-15


def test_relativistic_clock_term_equals_minus_2_r_dot_v_over_c2(alm):
    tk = 5000.0
    st = sat_states(alm, tk)
    r, v = _eci(alm, tk)
    rel = st.clock_bias_s - (alm.af0 + alm.af1 * tk)
    assert np.allclose(rel, -2.0 * np.sum(r * v, axis=1) / C_LIGHT**2, atol=1e-13)


def _light_time(alm, i, tk_rx, r_rx_ecef):
    """Inertial-frame light time: |r_s(t_rx - tau) - r_rx(t_rx)| = c tau, both in ECI."""
    r_rx_eci = _r3(W_E * (tk_rx + alm.toa_s)).T @ r_rx_ecef
    tau = 0.07
    for _ in range(8):
        r_s, _ = _eci(alm, tk_rx - tau)
        tau = np.linalg.norm(r_s[i] - r_rx_eci) / C_LIGHT
    r_s, _ = _eci(alm, tk_rx - tau)
    return tau, _r3(W_E * (tk_rx + alm.toa_s)) @ r_s[i]  # sat position in the receive-time ECEF


def test_pseudoranges_and_rates_match_an_independent_geometric_computation(alm):
    rx = GnssReceiver(alm, START, GnssConfig(**QUIET, elevation_mask_deg=5.0))
    r0 = DATUM0.origin_ecef
    v = DATUM0.R_enu_ecef.T @ np.array([1.2, -0.8, 0.0])
    rx.epoch(0.0, r0, v)
    t = 30.0
    r = r0 + v * t
    ep = rx.epoch(t, r, v)
    healthy = rx.alm
    assert len(ep.observations) >= 6
    b = 1.0e-4 + 1.0e-7 * t  # clock with no process noise: b0 + d0 t
    for o in ep.observations:
        i = int(np.flatnonzero(healthy.prn == o.prn)[0])
        tk = rx.t_k(t)
        tau, s_rx = _light_time(healthy, i, tk, r)
        dts = sat_states(healthy, tk - tau).clock_bias_s[i]
        assert o.pseudorange_m == pytest.approx(C_LIGHT * tau + C_LIGHT * (b - dts), abs=1e-3)
        assert np.allclose(o.sat_position_ecef_m, s_rx, atol=1e-3)
        los = (s_rx - r) / np.linalg.norm(s_rx - r)
        assert o.elevation_rad == pytest.approx(math.asin(los @ _normal(r)), abs=1e-9)
        # rate: derivative of c tau along the moving receiver, plus the clock drifts
        h = 0.01
        dr = (_light_time(healthy, i, tk + h, r + v * h)[0] - _light_time(healthy, i, tk - h, r - v * h)[0]) / (2 * h)
        ddts = sat_states(healthy, tk - tau).clock_drift_sps[i]
        assert o.pseudorange_rate_mps == pytest.approx(C_LIGHT * dr + C_LIGHT * (1.0e-7 - ddts), abs=2e-4)


def test_modelled_delays_are_added_and_published(alm):
    cfg = {**QUIET, "iono_vertical_delay_m": 4.0, "tropo_zenith_delay_m": 2.3}
    quiet = GnssReceiver(alm, START, GnssConfig(**QUIET)).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    ep = GnssReceiver(alm, START, GnssConfig(**cfg)).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    for o, q in zip(ep.observations, quiet.observations):
        assert o.pseudorange_m - q.pseudorange_m == pytest.approx(o.iono_delay_m + o.tropo_delay_m, abs=1e-6)
        el = o.elevation_rad
        # Klobuchar obliquity with E in semicircles; DO-229 tropo mapping
        assert o.iono_delay_m == pytest.approx(4.0 * (1 + 16 * (0.53 - el / math.pi) ** 3), rel=1e-12)
        assert o.tropo_delay_m == pytest.approx(2.3 * 1.001 / math.sqrt(0.002001 + math.sin(el) ** 2), rel=1e-12)
        assert 2.3 <= o.tropo_delay_m <= 2.3 * 6.0 and 4.0 <= o.iono_delay_m <= 4.0 * 3.1


def test_white_pseudorange_noise_is_standard_normal_after_scaling(alm):
    sw, sr = 1.3, 0.07
    noisy = GnssReceiver(alm, START, GnssConfig(**{**QUIET, "pr_sigma_m": sw, "prr_sigma_mps": sr}),
                         np.random.default_rng(11))
    quiet = GnssReceiver(alm, START, GnssConfig(**QUIET), np.random.default_rng(11))
    z, zr = [], []
    for k in range(60):
        a = noisy.epoch(10.0 * k, DATUM.origin_ecef, np.zeros(3))
        b = quiet.epoch(10.0 * k, DATUM.origin_ecef, np.zeros(3))
        for o, q in zip(a.observations, b.observations):
            kel = math.sqrt(0.5 + 0.5 / math.sin(o.elevation_rad) ** 2)
            assert o.pseudorange_sigma_m == pytest.approx(kel * sw, rel=1e-12)
            z.append((o.pseudorange_m - q.pseudorange_m) / (kel * sw))
            zr.append((o.pseudorange_rate_mps - q.pseudorange_rate_mps) / (kel * sr))
    for x in (np.array(z), np.array(zr)):
        lo, hi = stats.chi2.ppf([0.0005, 0.9995], x.size)
        assert lo < np.sum(x**2) < hi
        assert abs(x.mean()) < 4 / math.sqrt(x.size)


def test_correlated_pseudorange_error_is_gauss_markov(alm):
    sc, tau, dt = 2.0, 30.0, 5.0
    cfg = GnssConfig(**{**QUIET, "pr_correlated_sigma_m": sc, "pr_correlated_tau_s": tau})
    noisy, quiet = GnssReceiver(alm, START, cfg, np.random.default_rng(3)), GnssReceiver(alm, START, GnssConfig(**QUIET))
    series = {}
    for k in range(200):
        a = noisy.epoch(dt * k, DATUM.origin_ecef, np.zeros(3))
        b = quiet.epoch(dt * k, DATUM.origin_ecef, np.zeros(3))
        for o, q in zip(a.observations, b.observations):
            kel = math.sqrt(0.5 + 0.5 / math.sin(o.elevation_rad) ** 2)
            series.setdefault(o.prn, {})[k] = (o.pseudorange_m - q.pseudorange_m) / kel
    x0, x1 = [], []
    for s in series.values():
        x0 += [s[k] for k in s if k + 1 in s]
        x1 += [s[k + 1] for k in s if k + 1 in s]
    x0, x1 = np.array(x0), np.array(x1)
    phi = math.exp(-dt / tau)
    rho = np.sum(x0 * x1) / math.sqrt(np.sum(x0**2) * np.sum(x1**2))
    n_eff = x0.size * (1 - phi**2) / (1 + phi**2)  # AR(1): fewer independent samples
    assert abs(rho - phi) < 4 * (1 - phi**2) / math.sqrt(n_eff)
    assert np.mean(x0**2) == pytest.approx(sc**2, rel=4 * math.sqrt(2 / n_eff))


def test_receiver_clock_increments_have_the_allan_covariance():
    h0, h2, dt, n = 2e-19, 2e-20, 1.0, 4000
    rng = np.random.default_rng(8)
    xs = []
    for _ in range(n):
        c = ReceiverClock(0.0, 0.0, h0, h2, rng)
        c.advance(dt)
        xs.append([c.bias_s, c.drift_sps])
    xs = np.array(xs)
    Sf, Sg = h0 / 2, 2 * math.pi**2 * h2  # Brown & Hwang: white and random-walk frequency
    Q = np.array([[Sf * dt + Sg * dt**3 / 3, Sg * dt**2 / 2], [Sg * dt**2 / 2, Sg * dt]])
    d2 = np.einsum("ni,ij,nj->n", xs, np.linalg.inv(Q), xs)
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 2 * n)
    assert lo < d2.sum() < hi


def test_mask_and_schedule_keep_the_highest_satellites(alm):
    sched = GnssConfig(**QUIET, elevation_mask_deg=15.0, schedule_times_s=(0.0, 10.0, 20.0, 30.0),
                       schedule_counts=(-1, 4, 0, 3))
    rx = GnssReceiver(alm, START, sched)
    allrx = GnssReceiver(alm, START, GnssConfig(**QUIET, elevation_mask_deg=-5.0))
    for t, want in ((0.0, None), (10.0, 4), (25.0, 0), (30.0, 3)):
        ep = rx.epoch(t, DATUM.origin_ecef, np.zeros(3))
        every = allrx.epoch(t, DATUM.origin_ecef, np.zeros(3)).observations
        up = [o for o in every if o.elevation_rad >= math.radians(15.0)]
        assert ep.n_above_mask == len(up)
        n = len(up) if want is None else want
        assert len(ep.observations) == n
        chosen = {o.prn for o in ep.observations}
        if 0 < n < len(up):
            assert min(o.elevation_rad for o in up if o.prn in chosen) >= \
                max(o.elevation_rad for o in up if o.prn not in chosen)
        assert [o.prn for o in ep.observations] == sorted(chosen)
        assert (ep.fix is None) == (n < 4)


def test_schedule_validation():
    with pytest.raises(ValueError, match="strictly increasing"):
        VisibilitySchedule([0.0, 0.0], [1, 2])
    with pytest.raises(ValueError, match="equal length"):
        VisibilitySchedule([0.0, 1.0], [1])
    with pytest.raises(ValueError, match=">= -1"):
        VisibilitySchedule([0.0], [-2])


def test_noise_free_fix_is_the_truth_and_dops_match_the_geometry(alm):
    rx = GnssReceiver(alm, START, GnssConfig(**QUIET))
    r = DATUM0.map_to_ecef([30.0, -20.0, 0.0])
    ep = rx.epoch(0.0, r, np.zeros(3))
    assert np.linalg.norm(ep.fix.r_ecef_m - r) < 1e-3
    assert ep.fix.clock_bias_m == pytest.approx(C_LIGHT * 1.0e-4, abs=1e-3)
    up = _normal(r)
    east = np.cross([0, 0, 1.0], up)
    east /= np.linalg.norm(east)
    north = np.cross(up, east)
    H = []
    for o in ep.observations:
        los = (o.sat_position_ecef_m - r) / np.linalg.norm(o.sat_position_ecef_m - r)
        H.append([los @ east, los @ north, los @ up, 1.0])
    Qd = np.linalg.inv(np.array(H).T @ np.array(H))
    assert ep.fix.dop["pdop"] == pytest.approx(math.sqrt(np.trace(Qd[:3, :3])), rel=1e-9)
    assert ep.fix.dop["hdop"] == pytest.approx(math.sqrt(Qd[0, 0] + Qd[1, 1]), rel=1e-9)


def test_four_satellites_give_a_fix_three_do_not(alm):
    for n, has_fix in ((4, True), (3, False)):
        rx = GnssReceiver(alm, START, GnssConfig(**QUIET, schedule_counts=(n,)))
        ep = rx.epoch(0.0, DATUM.origin_ecef, np.zeros(3))
        assert len(ep.observations) == n and (ep.fix is not None) == has_fix
        if has_fix:
            assert np.linalg.norm(ep.fix.r_ecef_m - DATUM.origin_ecef) < 1e-3
        else:
            assert ep.fix_status == "too_few_satellites" and ep.velocity is None
            m = fix_msg(bag_types, 1, ep)
            assert m.status.status == -1 and m.position_covariance_type == 0
            assert all(math.isfinite(x) for x in (m.latitude, m.longitude, m.altitude))
            assert np.all(np.isfinite(m.position_covariance)) and vel_msg(bag_types, 1, ep) is None


def test_fix_and_velocity_covariances_are_consistent_nees(alm):
    cfg = GnssConfig(**{**QUIET, "pr_sigma_m": 1.0, "prr_sigma_mps": 0.05})
    rx = GnssReceiver(alm, START, cfg, np.random.default_rng(21))
    v_enu = np.array([1.5, 0.5, 0.0])
    nees_p, nees_v = [], []
    for k in range(120):
        t = 2.0 * k
        p_map = v_enu * t
        r = DATUM.map_to_ecef(p_map)
        ep = rx.epoch(t, r, DATUM.R_enu_ecef.T @ v_enu)
        lat, lon, h = ep.fix.lla
        e = rot_ecef_to_enu(math.radians(lat), math.radians(lon)) @ (geodetic_to_ecef(math.radians(lat), math.radians(lon), h) - r)
        nees_p.append(e @ np.linalg.solve(ep.fix.cov_enu_m2, e))
        # true velocity in the ENU frame at the fix (same axes as the solution's)
        R = rot_ecef_to_enu(math.radians(lat), math.radians(lon))
        ev = ep.velocity.v_enu_mps - R @ (DATUM.R_enu_ecef.T @ v_enu)
        nees_v.append(ev @ np.linalg.solve(ep.velocity.cov_enu_m2ps2, ev))
    lo, hi = stats.chi2.ppf([0.0005, 0.9995], 3 * len(nees_p))
    assert lo < np.sum(nees_p) < hi
    assert lo < np.sum(nees_v) < hi


def test_noise_free_velocity_is_the_truth(alm):
    rx = GnssReceiver(alm, START, GnssConfig(**QUIET))
    v_enu = np.array([1.5, -0.7, 0.0])
    ep = rx.epoch(0.0, DATUM.origin_ecef, DATUM.R_enu_ecef.T @ v_enu)
    assert np.allclose(ep.velocity.v_enu_mps, v_enu, atol=5e-3)
    assert ep.velocity.clock_drift_mps == pytest.approx(C_LIGHT * 1e-7, abs=5e-3)


def test_same_seed_same_measurements_whatever_the_schedule(alm):
    cfg = GnssConfig()
    a = GnssReceiver(alm, START, cfg, np.random.default_rng([5, 3])).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    b = GnssReceiver(alm, START, cfg, np.random.default_rng([5, 3])).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    c = GnssReceiver(alm, START, GnssConfig(schedule_counts=(4,)), np.random.default_rng([5, 3])).epoch(
        0.0, DATUM.origin_ecef, np.zeros(3))
    d = GnssReceiver(alm, START, cfg, np.random.default_rng([6, 3])).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    pa = {o.prn: o.pseudorange_m for o in a.observations}
    assert pa == {o.prn: o.pseudorange_m for o in b.observations}
    assert all(pa[o.prn] == o.pseudorange_m for o in c.observations)
    assert all(pa[o.prn] != o.pseudorange_m for o in d.observations)


def test_raw_epoch_message_round_trips_through_cdr(alm):
    ep = GnssReceiver(alm, START).epoch(0.0, DATUM.origin_ecef, np.zeros(3))
    msg = raw_msg(bag_types, 123_000_000_000, ep)
    ts = typestore()
    back = ts.deserialize_cdr(ts.serialize_cdr(msg, "mwcv_msgs/msg/GnssRawEpoch"), "mwcv_msgs/msg/GnssRawEpoch")
    assert back.gps_week == 1987 and back.gps_tow_s == pytest.approx(585000.0)
    assert [m.svid for m in back.measurements] == [o.prn for o in ep.observations]
    assert np.allclose(back.measurements[0].sat_position_ecef_m, ep.observations[0].sat_position_ecef_m)
    f = fix_msg(bag_types, 1, ep)
    lat, lon, _ = ep.fix.lla
    assert f.status.status == 0 and f.position_covariance_type == 3
    assert abs(f.latitude - 43.9455) < 1e-3 and abs(f.longitude + 78.8964) < 1e-3
    cov = f.position_covariance.reshape(3, 3)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)


def test_almanac_errors_are_clear(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        Almanac.load(tmp_path / "nope.yaml")
    with pytest.raises(ValueError, match="satellite #0"):
        Almanac.from_dict({"week": 1, "toa_s": 0.0, "satellites": [{"prn": 1}]})
    bad = tmp_path / "a.yaml"
    bad.write_text("week: 1\ntoa_s: 0\nsatellites: []\n")
    with pytest.raises(ValueError, match="no satellites"):
        Almanac.load(bad)
