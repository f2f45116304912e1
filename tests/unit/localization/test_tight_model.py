"""Raw GNSS in the fusion core: the pseudorange / rate model against the simulator's
independent light-time geometry, the design rows against numerical derivatives, weighting,
the 8-state GPS KF (transition vs Van Loan, LS vs the simulated receiver's own solver, clock
convergence) and the switching rule."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from mwcv_localization.core import earth
from mwcv_localization.testing import simulate as S
from mwcv_localization.testing import simulate_raw as SR
from mwcv_localization.core.fusion import Mode
from mwcv_localization.core.gnss_kf import N_GPS, GpsKF, clock_psd, transition
from mwcv_localization.core.ins import N_STATES
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.raw import RawEpoch, RawMeasurement, RawWeights, UsableSat, solve_ls
from mwcv_localization.core.rotation import exp_so3, rpy_to_dcm
from mwcv_localization.core.tight import CLK_B, CLK_D, N_TIGHT, CouplingSwitch, TightFusion

C = 299792458.0
NOISE_FREE = dict(pr_sigma_m=0.0, pr_correlated_sigma_m=0.0, prr_sigma_mps=0.0)


def _one_epoch(traj, t_s, lever_b=(0.0, 0.0, 0.0), **cfg):
    """A simulated receiver epoch for the antenna at ``lever_b`` of base_link at ``t_s``."""
    from mwcv_msgs_py.geodesy import GpsEpoch
    from mwcv_sim.core.gnss import Almanac, GnssConfig, GnssReceiver

    nav = S.truth(traj, t_s)
    C_ne = earth.rot_ecef_to_enu(nav.lat_rad, nav.lon_rad).T
    w_eb = S._euler_rates_to_body(traj.rpy(np.array([t_s])), traj.rpy_rate(np.array([t_s])))[0]
    r = earth.geodetic_to_ecef(nav.lat_rad, nav.lon_rad, nav.h_m) + C_ne @ nav.C_bn @ lever_b
    v = C_ne @ (nav.v_enu_mps + nav.C_bn @ np.cross(w_eb, lever_b))
    rx = GnssReceiver(Almanac.load(), GpsEpoch(SR.DEFAULT_WEEK, SR.DEFAULT_TOW_S),
                      GnssConfig(**cfg), np.random.default_rng(5))
    ep = rx.epoch(t_s, r, v)
    return nav, w_eb, ep, SR.raw_epoch_from_sim(10**18, ep)


def _tight_at_truth(traj, t_s, lever_b, ep, w_eb):
    p = FusionParams(mode="tight", lever_arm_m=list(lever_b))
    f = TightFusion(p)
    nav = S.truth(traj, t_s)
    f.initialize(10**18, nav, np.eye(N_STATES) * 0.01,
                 clock_m=[ep.clock_bias_s * C, ep.clock_drift_sps * C])
    # the gyro sample the lever-arm velocity uses: omega_ib = omega_eb + C^T omega_ie
    f.w_last = w_eb + nav.C_bn.T @ earth.earth_rate_enu(nav.lat_rad)
    return f


def test_raw_residuals_vanish_at_the_truth_against_the_simulators_geometry():
    """Noise-free epoch of mwcv_sim (light-time iteration with Sagnac, satellite clock, iono and
    tropo applied on its side): at the true antenna state and clock the model's pseudorange
    residuals are < 1 mm and the rate residuals < 5 mm/s (the (1 - rho_dot/c) factor on the
    satellite velocity is neglected: |u.v_s| |rho_dot| / c < 2.3 mm/s). A wrong sign of the
    satellite clock, iono or tropo, or a missing lever arm, would leave metres."""
    traj = SR.vehicle_route()
    lever = (0.6, -0.3, 1.2)
    nav, w_eb, ep_sim, ep = _one_epoch(traj, 37.0, lever, **NOISE_FREE)
    f = _tight_at_truth(traj, 37.0, lever, ep_sim, w_eb)
    sats = f.weights.select(ep, *f.gnss.antenna()[:1], nav.lat_rad, nav.lon_rad)
    assert len(sats) >= 7
    pr, prr = f.residuals(sats)
    assert max(abs(r.y) for r in pr) < 1e-3
    assert max(abs(r.y) for r in prr) < 5e-3
    # the same epoch with the lever arm ignored is metres off for some satellite
    f2 = _tight_at_truth(traj, 37.0, (0.0, 0.0, 0.0), ep_sim, w_eb)
    assert max(abs(r.y) for r in f2.residuals(sats)[0]) > 0.3


def test_tight_design_rows_match_numerical_derivatives():
    """y(x_hat + dx) = y(x_hat) - H dx to first order, for every error-state block the rows
    touch (position, velocity, attitude through the lever arm, gyro bias, clock)."""
    traj = SR.vehicle_route()
    lever = (0.8, 0.4, 1.5)
    _, w_eb, ep_sim, ep = _one_epoch(traj, 20.0, lever)
    f = _tight_at_truth(traj, 20.0, lever, ep_sim, w_eb)
    nav0, clk0 = f.nav.copy(), f.clk.copy()
    sats = f.weights.select(ep, f.gnss.antenna()[0], nav0.lat_rad, nav0.lon_rad)
    pr0, prr0 = f.residuals(sats)
    eps = {0: 1.0, 1: 1.0, 2: 1.0, 3: 0.1, 4: 0.1, 5: 0.1, 6: 1e-3, 7: 1e-3, 8: 1e-3,
           12: 1e-4, 13: 1e-4, 14: 1e-4, CLK_B: 1.0, CLK_D: 0.1}
    for i, h in eps.items():
        dx = np.zeros(N_TIGHT)
        dx[i] = h
        f.nav, f.clk = nav0.copy(), clk0.copy()
        f.nav.inject(dx[:N_STATES])
        f.clk = f.clk + dx[N_STATES:]
        pr1, prr1 = f.residuals(sats)
        for a, b in zip(pr0 + prr0, pr1 + prr1):
            num = -(b.y - a.y) / h
            tol = 2e-3 * max(1.0, abs(a.H[i])) if i >= 6 else 1e-3 * max(1.0, abs(a.H[i]))
            assert num == pytest.approx(a.H[i], abs=max(tol, 1e-6)), (i, a.kind, a.svid)


def test_weights_elevation_and_cn0_model():
    w = RawWeights(elevation_mask_deg=10.0, cn0_mask_dbhz=25.0, pr_sigma_zenith_m=1.0,
                   prr_sigma_zenith_mps=0.05, cn0_ref_dbhz=40.0)
    r = earth.geodetic_to_ecef(0.0, 0.0, 0.0)

    def meas(el_deg, cn0, sig=0.0, svid=1):
        el = math.radians(el_deg)  # satellite in the east-up plane at 2e7 m
        s = r + 2e7 * np.array([math.sin(el), math.cos(el), 0.0])
        return RawMeasurement(0, svid, 2.2e7, sig, 0.0, 0.1, cn0, s, np.zeros(3), 0.0, 0.0)

    ep = RawEpoch(0, [meas(90, 45, svid=1), meas(30, 45, svid=2), meas(30, 34, svid=3),
                      meas(5, 45, svid=4), meas(60, 20, svid=5), meas(60, 0.0, 3.0, svid=6),
                      RawMeasurement(2, 7, 2.2e7, 1.0, 0.0, 0.1, 45, r * 4, np.zeros(3), 0, 0)])
    got = {s.m.svid: s for s in w.select(ep, r, 0.0, 0.0)}
    assert set(got) == {1, 2, 3, 6}  # 4 below the mask, 5 below the C/N0 mask, 7 not GPS
    assert got[1].sigma_pr_m == pytest.approx(1.0)
    k30 = math.sqrt(0.5 + 0.5 / math.sin(math.radians(30.0)) ** 2)
    assert got[2].sigma_pr_m == pytest.approx(k30)
    assert got[3].sigma_pr_m == pytest.approx(k30 * 10 ** (6.0 / 20.0))
    assert got[3].sigma_prr_mps == pytest.approx(0.05 * k30 * 10 ** (6.0 / 20.0))
    assert got[6].sigma_pr_m == pytest.approx(3.0)  # message sigma above the model: kept
    assert [s.m.svid for s in w.select(ep, r, 0.0, 0.0)][0] == 1  # highest first


def test_gnss_kf_transition_is_the_exact_discretisation():
    """Eq. 6-4/6-5 for the constant-velocity + clock model (zeros on the velocity diagonal,
    thesis-gaps), against the Van Loan matrix exponential."""
    dt, qh, qv, h0, h2 = 0.7, 0.8, 0.05, 2e-19, 2e-20
    F = np.zeros((N_GPS, N_GPS))
    F[0:3, 3:6] = np.eye(3)
    F[6, 7] = 1.0
    Sf, Sg = clock_psd(h0, h2)
    Qc = np.diag([0, 0, 0, qh, qh, qv, Sf, Sg])
    M = np.block([[-F, Qc], [np.zeros((8, 8)), F.T]]) * dt
    E = expm(M)
    Phi_ref = E[8:, 8:].T
    Q_ref = Phi_ref @ E[:8, 8:]
    Phi, Q = transition(dt, qh, qv, h0, h2)
    assert np.allclose(Phi, Phi_ref, atol=1e-12)
    assert np.allclose(Q, Q_ref, rtol=1e-9, atol=1e-12)


def test_least_squares_matches_the_simulated_receivers_solver():
    """Our WLS (GPS KF initialisation) hands the epoch to the shared solver as the simulated
    receiver does (the solver itself: tests/unit/msgs_py/test_gnss_wls.py, against exact geometry)."""
    from mwcv_msgs_py.gnss_wls import solve_position, solve_velocity

    traj = SR.vehicle_route()
    _, _, ep_sim, ep = _one_epoch(traj, 50.0)
    sats = [UsableSat(m, 0.5, m.pseudorange_sigma_m, m.pseudorange_rate_sigma_mps)
            for m in ep.measurements]
    mine = solve_ls(sats)
    S_ = np.array([m.sat_pos_ecef_m for m in ep.measurements])
    ref = solve_position(S_, np.array([m.pr_corrected_m for m in ep.measurements]),
                         np.array([m.pseudorange_sigma_m for m in ep.measurements]))
    assert np.allclose(mine.r_ecef_m, ref.r_ecef_m, atol=1e-3)
    assert mine.clock_bias_m == pytest.approx(ref.clock_bias_m, abs=1e-3)
    assert np.allclose(mine.cov_pos_clock, ref.cov_ecef_m2, rtol=1e-6)
    vref = solve_velocity(S_, np.array([m.sat_vel_ecef_mps for m in ep.measurements]),
                          mine.r_ecef_m, np.array([m.prr_corrected_mps for m in ep.measurements]),
                          np.array([m.pseudorange_rate_sigma_mps for m in ep.measurements]))
    assert np.allclose(mine.v_ecef_mps, vref.v_ecef_mps, atol=1e-6)
    assert mine.clock_drift_mps == pytest.approx(vref.clock_drift_mps, abs=1e-6)


@pytest.fixture(scope="module")
def white_scenario():
    """Moving vehicle, 8 satellites, white pseudorange noise only (no correlated error, which
    would be absorbed as a common clock offset), 120 s."""
    return SR.make_raw_scenario(SR.vehicle_route(), 120.0, seed=3, schedule_counts=(8,),
                                imu_rate_hz=50.0, pr_correlated_sigma_m=0.0, pr_sigma_m=1.0)


def test_gnss_kf_clock_states_converge_to_the_simulated_truth(white_scenario):
    sc = white_scenario
    kf = GpsKF()
    errs = []
    for k, ep in enumerate(sc.epochs):
        g = kf.step(ep)
        assert g is not None and g.credible
        if sc.gnss_t_s[k] > 30.0:
            errs.append((g.clock_m[0] - sc.clock_bias_m[k], g.clock_m[1] - sc.clock_drift_mps[k],
                         math.sqrt(g.cov_clock[0, 0]), math.sqrt(g.cov_clock[1, 1]),
                         SR.horizontal_error(sc.traj, [sc.gnss_t_s[k]], [g.lat_deg],
                                             [g.lon_deg])[0], g.hstd_m))
    e = np.array(errs)
    # the simulated TCXO (h_-2 = 2e-20) random-walks its drift by c sqrt(2 pi^2 h_-2) =
    # 0.19 m/s per second: tracked to better than one epoch's step; the offset to < 1 m
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 1.0
    assert np.sqrt(np.mean(e[:, 1] ** 2)) < 0.12
    # consistent: the normalised errors are O(1) (chi-square 1 dof: mean ~1)
    assert np.mean((e[:, 0] / e[:, 2]) ** 2) < 3.0
    assert np.mean((e[:, 1] / e[:, 3]) ** 2) < 3.0
    assert np.sqrt(np.mean(e[:, 4] ** 2)) < 1.5
    assert kf.counters["pr_rejected"] <= 2


def test_tight_clock_states_converge_to_the_simulated_truth(white_scenario):
    sc = white_scenario
    f = TightFusion(FusionParams(mode="tight"))
    errs = []
    for stamp, kind, k in sc.events():
        if kind == 0:
            f.push_imu(stamp, sc.omega_radps[k], sc.accel_mps2[k])
        else:
            f.push_raw_epoch(sc.epochs[k])
        f.process_until(stamp + f.latency_ns)  # process everything up to this stamp
        if kind == 1 and f.kf is not None and f.kf.n == N_TIGHT and sc.gnss_t_s[k] > 30.0:
            P = f.kf.P
            errs.append((f.clk[0] - sc.clock_bias_m[k], f.clk[1] - sc.clock_drift_mps[k],
                         math.sqrt(P[CLK_B, CLK_B]), math.sqrt(P[CLK_D, CLK_D])))
    e = np.array(errs)
    assert len(e) > 80
    assert np.sqrt(np.mean(e[:, 0] ** 2)) < 1.0
    assert np.sqrt(np.mean(e[:, 1] ** 2)) < 0.12  # see the GPS KF test
    assert np.mean((e[:, 0] / e[:, 2]) ** 2) < 3.0
    assert np.mean((e[:, 1] / e[:, 3]) ** 2) < 3.0
    assert f.mode == Mode.TIGHT and f.raw_counters.tight_epochs > 100


def test_coupling_switch_hysteresis_in_count_and_time():
    s = CouplingSwitch(min_satellites=4, up_margin=1, up_epochs=3)
    seq = [8, 5, 4, 4, 3, 4, 4, 5, 5, 4, 5, 5, 5, 5, 3]
    got = [s.step(n, True).name[0] for n in seq]
    # 4 keeps LOOSE; 3 -> TIGHT at once; back needs 3 epochs in a row with >= 5
    assert "".join(got) == "LLLLTTTTTTTTLLT"
    s = CouplingSwitch(4, 0, 1)
    assert [s.step(n, ok).name[0] for n, ok in [(8, True), (8, False), (8, True), (3, True)]] \
        == list("LTLT")  # a not credible / inconsistent GPS KF also sends it tight
