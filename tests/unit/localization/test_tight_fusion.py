"""The tightly coupled filter and the switching on seeded simulated data (mwcv_sim's GPS
receiver + an IMU from the same trajectory): switches at the right satellite counts with
hysteresis, no jump at a switch, bounded error where loosely-coupled-only dead-reckons,
per-satellite outlier rejection, and the mode in the status."""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from mwcv_localization.testing import simulate_raw as SR
from mwcv_localization.core.fusion import Mode
from mwcv_localization.core.params import FusionParams
from mwcv_localization.core.raw import RawEpoch, RawMeasurement
from mwcv_localization.core.tight import TightFusion, parse_svids

IMU_HZ = 50.0  # enough for the 0.1-0.2 rad/s turns of the route, halves the test time


def _run(sc, mode, epoch_filter=None, **over):
    return SR.run_fusion(TightFusion(FusionParams(mode=mode, **over)), sc, epoch_filter)


@pytest.fixture(scope="module")
def counts_scenario():
    """8 satellites, 3 from 60 s, 4 from 120 s, 5 from 150 s (200 s, seed 1)."""
    return SR.make_raw_scenario(SR.vehicle_route(), 200.0, seed=1,
                                schedule_times_s=(0.0, 60.0, 120.0, 150.0),
                                schedule_counts=(8, 3, 4, 5), imu_rate_hz=IMU_HZ)


@pytest.fixture(scope="module")
def switching_run(counts_scenario):
    return _run(counts_scenario, "switching")


K_CORRUPT = 80  # epoch index (t = 81 s) from which the outlier and clock-jump tests alter epochs


@pytest.fixture(scope="module")
def tight_prefix(counts_scenario):
    """The tight-only filter fed up to epoch K_CORRUPT once: the clean run and the corrupted
    runs continue copies of it (SR.RunPrefix; the same inputs through the same code as a run
    from the start, test_forked_run_equals_the_straight_run) instead of fusing the same first
    81 s three times (issue 18)."""
    return SR.run_prefix(TightFusion(FusionParams(mode="tight")), counts_scenario, K_CORRUPT)


def _run_tight_from(sc, prefix, epoch_filter=None):
    return SR.run_fusion(None, sc, epoch_filter, resume=prefix)


def test_forked_run_equals_the_straight_run():
    """SR.run_fusion resumed from a SR.run_prefix gives exactly the run from the start, outputs
    and counters, with an epoch filter from the fork on (a prefix whose copy lost or shared
    state, or a fork at the wrong event, would not; checked by planting both); and refuses a
    filter that alters an epoch before the fork. Short, so that it costs less than it saves."""
    sc = SR.make_raw_scenario(SR.vehicle_route(), 20.0, seed=5, schedule_times_s=(0.0, 8.0),
                              schedule_counts=(8, 3), imu_rate_hz=IMU_HZ)

    def shift(k, ep):
        if k < 12:
            return ep
        ms = [RawMeasurement(**{**m.__dict__, "pseudorange_m": m.pseudorange_m + 30.0})
              if i == 0 else m for i, m in enumerate(ep.measurements)]
        return RawEpoch(ep.stamp_ns, ms, ep.gps_week, ep.gps_tow_s)

    pre = SR.run_prefix(TightFusion(FusionParams(mode="tight")), sc, 12)
    at_fork = (pre.fusion.time_ns, copy.deepcopy(pre.fusion.raw_counters), len(pre.rows))
    a, b = _run_tight_from(sc, pre, shift), _run(sc, "tight", shift)
    # the prefix is untouched by a run from it (the next run starts from the same state)
    assert (pre.fusion.time_ns, pre.fusion.raw_counters, len(pre.rows)) == at_fork
    for k in ("t_s", "lat_deg", "lon_deg", "mode", "hstd_m", "err_h_m"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.fusion.raw_counters == b.fusion.raw_counters
    assert a.fusion.raw_counters.pr_rejected > 0 and set(a.mode[a.t_s > 8.5]) == {Mode.TIGHT}
    with pytest.raises(ValueError, match="before the prefix"):
        _run_tight_from(sc, pre, lambda k, ep: shift(k + 5, ep))


@pytest.fixture(scope="module")
def tight_run(counts_scenario, tight_prefix):
    """The clean tight-only run the corrupted ones are compared with."""
    return _run_tight_from(counts_scenario, tight_prefix)


def test_switch_happens_at_the_right_satellite_counts_with_hysteresis(counts_scenario,
                                                                       switching_run):
    """Expected from the rule and the schedule alone: TIGHT at the first 3-satellite epoch
    (t = 60 s); 4 satellites (>= switch_min_satellites, < 4 + switch_up_margin) keep it TIGHT;
    LOOSE after switch_up_epochs = 5 epochs with 5 satellites: 150, 151, ..., 154 s."""
    f = switching_run.fusion
    sc = counts_scenario
    log = [((s - sc.t0_ns) / 1e9, a, b, n) for s, a, b, n, _ in f.switch_log]
    assert log == [(pytest.approx(60.0), "LOOSE", "TIGHT", 3),
                   (pytest.approx(154.0), "TIGHT", "LOOSE", 5)]
    t, mode = switching_run.t_s, switching_run.mode
    ready = t > 5.0  # after the self-initialisation
    assert set(mode[ready & (t < 60.0)]) == {Mode.LOOSE}
    assert set(mode[(t > 60.2) & (t < 154.0)]) == {Mode.TIGHT}
    assert set(mode[t > 154.2]) == {Mode.LOOSE}
    st = f.status()
    assert st.mode == Mode.LOOSE and st.satellites_visible == 5


def test_no_jump_in_the_output_at_a_switch(counts_scenario, switching_run):
    """Across each GNSS epoch the output moves by the vehicle's motion plus the update's
    correction. At the two switch epochs the correction (change of the error vector against
    the truth across the epoch) is no larger than 3 sigma of the position before it, and no
    larger than the largest correction of the ordinary epochs of the same coupling."""
    sc, r = counts_scenario, switching_run
    f = r.fusion
    truth = sc.truth_enu(r.t_s)[:, :2]
    lat0, lon0 = math.radians(r.lat_deg[0]), math.radians(r.lon_deg[0])
    from mwcv_localization.core import earth

    enu = earth.geodetic_to_enu(np.radians(r.lat_deg), np.radians(r.lon_deg),
                                np.zeros_like(r.t_s), lat0, lon0, 0.0)[:, :2]
    d0 = truth[0] - enu[0]
    err = enu - truth + d0  # error vector up to the datum offset (constant)
    steps = []
    for k, tk in enumerate(sc.gnss_t_s[10:], start=10):
        i = np.searchsorted(r.t_s, tk - 0.05)  # output just before the epoch
        j = np.searchsorted(r.t_s, tk + 0.06)  # first output after it
        if i < 1 or j >= len(r.t_s):
            continue
        steps.append((tk, float(np.linalg.norm(err[j] - err[i])), r.hstd_m[i]))
    steps = np.array(steps)
    sw = [(s - sc.t0_ns) / 1e9 for s, *_ in f.switch_log]
    for ts in sw:
        k = int(np.argmin(np.abs(steps[:, 0] - ts)))
        assert abs(steps[k, 0] - ts) < 1e-6
        assert steps[k, 1] <= 3.0 * steps[k, 2], (ts, steps[k])
        others = np.abs(steps[:, 0] - ts) > 1.5
        assert steps[k, 1] <= steps[others, 1].max(), ts


@pytest.fixture(scope="module")
def hard_scenario():
    """8 satellites for 90 s, then 2 satellites for 90 s (seed 2)."""
    return SR.make_raw_scenario(SR.vehicle_route(), 180.0, seed=2,
                                schedule_times_s=(0.0, 90.0), schedule_counts=(8, 2),
                                imu_rate_hz=IMU_HZ)


def test_switching_stays_bounded_where_loosely_coupled_only_drifts(hard_scenario):
    """With 2 satellites the loose filter has no fix and dead-reckons; the switching filter
    keeps correcting with the 2 pseudoranges and rates. Its error stays within 5 m (twice the
    error level of the 8-satellite phase of both) while loose-only ends up at least 1.5x
    further off."""
    sc = hard_scenario
    loose = _run(sc, "loose_raw")
    sw = _run(sc, "switching")
    good = (loose.t_s > 20.0) & (loose.t_s < 90.0)
    base = max(loose.err_h_m[good].max(), sw.err_h_m[(sw.t_s > 20.0) & (sw.t_s < 90.0)].max())
    ph_l, ph_s = loose.t_s >= 90.0, sw.t_s >= 90.0
    assert set(loose.mode[loose.t_s > 93.0]) == {Mode.DEAD_RECKONING}
    assert set(sw.mode[sw.t_s > 90.5]) == {Mode.TIGHT}
    e_sw, e_lo = sw.err_h_m[ph_s].max(), loose.err_h_m[ph_l].max()
    assert e_sw < min(5.0, 2.5 * base), (e_sw, base)
    assert e_lo > 1.5 * e_sw, (e_lo, e_sw)
    assert sw.fusion.raw_counters.tight_epochs >= 89


def test_outlier_on_one_satellite_is_rejected_alone(counts_scenario, tight_prefix, tight_run):
    """A 40 m error on one satellite's pseudorange for 20 epochs of the tight phase: exactly
    those pseudoranges are rejected, the others of the same epochs are used, and the error
    stays within 1 m of the clean run's, while a filter without the gate is pulled off by
    metres."""
    sc = counts_scenario
    bad = set(range(K_CORRUPT, 100))  # epoch indices (t = 81..100 s), 3 satellites each
    prn = sc.epochs[85].measurements[0].svid

    def corrupt(k, ep):
        if k not in bad:
            return ep
        ms = [RawMeasurement(**{**m.__dict__, "pseudorange_m": m.pseudorange_m + 40.0})
              if m.svid == prn else m for m in ep.measurements]
        return RawEpoch(ep.stamp_ns, ms, ep.gps_week, ep.gps_tow_s)

    clean = tight_run
    dirty = _run_tight_from(sc, tight_prefix, corrupt)
    c0, c1 = clean.fusion.raw_counters, dirty.fusion.raw_counters
    assert c1.pr_rejected - c0.pr_rejected == len(bad)
    assert c1.pr_accepted == c0.pr_accepted - len(bad)
    win = (dirty.t_s > 80.0) & (dirty.t_s < 102.0)
    # losing one of three satellites for 20 s costs some accuracy, a used outlier far more
    dev = np.max(np.abs(dirty.err_h_m[win] - clean.err_h_m[win]))
    # the filter without the gate: the same prefix with the gate switched off at the fork (the
    # outlier starts there), fed only until 3 s past the window it is judged on (a run in time
    # order: its outputs up to 102 s depend on no later input). Issue 18: instead of an ungated
    # run over the whole 200 s from the start (3.2 against 0.4 CPU s); both give the same
    # deviation in the window, 15.19 m (no clean pseudorange reaches the gate before epoch 80)
    ungated_from = copy.deepcopy(tight_prefix)
    _ungate(ungated_from.fusion)
    ungated = SR.run_fusion(None, _until(sc, 105.0), corrupt, resume=ungated_from)
    wu = (ungated.t_s > 80.0) & (ungated.t_s < 102.0)
    assert np.array_equal(ungated.t_s[wu], clean.t_s[win])
    dev_ungated = np.max(np.abs(ungated.err_h_m[wu] - clean.err_h_m[win]))
    assert dev < 1.0 and dev_ungated > 2.0 and dev_ungated > 4.0 * dev, (dev, dev_ungated)


def _until(sc, t_end_s: float):
    """The scenario's inputs up to ``t_end_s``: its events are the first ones of ``sc``'s, so a
    :class:`SR.RunPrefix` of ``sc`` before that time resumes on it."""
    n = int(np.searchsorted(sc.imu_t_s, t_end_s, side="right"))
    m = int(np.searchsorted(sc.gnss_t_s, t_end_s, side="right"))
    return dataclasses.replace(sc, imu_t_s=sc.imu_t_s[:n], omega_radps=sc.omega_radps[:n],
                               accel_mps2=sc.accel_mps2[:n], gnss_t_s=sc.gnss_t_s[:m],
                               epochs=sc.epochs[:m])


C_MPS = 299_792_458.0


def test_receiver_clock_jump_is_reanchored_once_and_the_pseudoranges_stay_in_use(
        counts_scenario, tight_prefix, tight_run):
    """A receiver that steers its clock in whole milliseconds: from t = 81 s every pseudorange
    is 1 ms x c = 299.8 km longer (the rates, from the Doppler, do not change). Through the
    public API only: the filter re-anchors its clock bias once, keeps using every pseudorange
    after the jump (a filter that only gates them would reject all, for good) and its error
    stays that of the run without the jump."""
    sc = counts_scenario
    k_jump = K_CORRUPT  # epoch index (t = 81 s): the tight phase (3 satellites from 60 s)

    def jump(k, ep):
        if k < k_jump:
            return ep
        ms = [RawMeasurement(**{**m.__dict__, "pseudorange_m": m.pseudorange_m + 1e-3 * C_MPS})
              for m in ep.measurements]
        return RawEpoch(ep.stamp_ns, ms, ep.gps_week, ep.gps_tow_s)

    clean = tight_run
    jumped = _run_tight_from(sc, tight_prefix, jump)
    c0, c1 = clean.fusion.raw_counters, jumped.fusion.raw_counters
    after = jumped.t_s > 81.0
    dev = np.max(np.abs(jumped.err_h_m[after] - clean.err_h_m[after]))
    assert dev < 0.1, dev
    n_epoch = len(sc.epochs[k_jump].measurements)
    # every pseudorange after the jump is used; at most the jump epoch's first pass is rejected
    assert c1.pr_accepted >= c0.pr_accepted and c1.pr_rejected - c0.pr_rejected <= n_epoch, (c0, c1)
    assert c1.clock_reanchor - c0.clock_reanchor == 1, (c0.clock_reanchor, c1.clock_reanchor)


def _ungate(f):
    f.gnss.sat_gate = math.inf  # no per-satellite outlier rejection


def test_exclusion_parameter_and_raw_input_checks():
    assert parse_svids("") == (set(), 0.0)
    assert parse_svids("G10, 27@20") == ({10, 27}, 20.0)
    with pytest.raises(ValueError, match="PRN"):
        parse_svids("x1")
    with pytest.raises(ValueError, match="mode"):
        TightFusion(FusionParams(mode="loose"))
    with pytest.raises(ValueError, match="mode"):
        FusionParams(mode=3)


def test_offline_fuse_switching_records_the_mode_in_the_status_topic(tmp_path):
    """``mwcv fuse --mode switching`` on a bag with /imu/data + /gnss/raw: the status topic of
    the output bag says LOOSE before the drop to 3 satellites and TIGHT after it."""
    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import BagWriter, read_messages

    from mwcv_localization import msgconv as M
    from mwcv_localization.offline import fuse_bag
    from mwcv_localization.msgconv import raw_epoch_msg

    sc = SR.make_raw_scenario(SR.vehicle_route(), 60.0, seed=4, schedule_times_s=(0.0, 40.0),
                              schedule_counts=(8, 3), imu_rate_hz=IMU_HZ)
    bag = tmp_path / "in"
    with BagWriter(bag) as bw:
        for t in (C.IMU, C.GNSS_RAW):
            bw.add_topic(t.name, t.type, t.qos)
        for stamp, kind, k in sc.events():
            if kind == 0:
                bw.write(C.IMU.name, stamp, M.imu_msg(stamp, C.IMU.frame_id, sc.omega_radps[k],
                                                      sc.accel_mps2[k]))
            else:
                bw.write(C.GNSS_RAW.name, stamp, raw_epoch_msg(sc.epochs[k]))
    s = fuse_bag(bag, tmp_path / "out", FusionParams(mode="switching"), progress=False)
    assert s["mode"] == "switching" and s["raw"]["switches_to_tight"] == 1
    modes = [((M.stamp_ns(m.header) - sc.t0_ns) / 1e9, m.mode_name, m.satellites_visible)
             for _, _, _, m in read_messages(tmp_path / "out", [C.LOC_STATUS.name])]
    assert {n for t, n, _ in modes if 5.0 < t < 39.5} == {"LOOSE"}
    assert {n for t, n, _ in modes if t > 40.5} == {"TIGHT"}
    assert {v for t, _, v in modes if t > 40.5} == {3}
    with pytest.raises(ValueError, match="gnss/raw"):
        fuse_bag(Path(__file__).resolve().parents[3] / "bags" / "walk_0827",
                 tmp_path / "out2", FusionParams(mode="tight"), progress=False)
