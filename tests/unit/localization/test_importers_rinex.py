"""Broadcast ephemerides (IS-GPS-200) against the simulator's independent almanac propagation;
the walk's RINEX -> /gnss/raw importer end to end: its single-point solution against the RTK
reference, and the real three-satellite case (loose-only dead-reckons, switching does not)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_localization.core import earth
from mwcv_localization.core import satellite as SAT
from mwcv_localization.core.raw import UsableSat, solve_ls
from mwcv_localization.importers import default_data_dir


def test_ephemeris_matches_the_simulators_almanac_orbits():
    """With no harmonic corrections, delta_n, IDOT and T_GD, a broadcast ephemeris is the
    almanac model: positions to 1 mm, velocities to 1 mm/s, clocks to 1e-12 s."""
    from mwcv_sim.core.gnss import Almanac, sat_states

    alm = Almanac.load().healthy()
    for j in range(0, len(alm), 5):
        eph = SAT.Ephemeris(int(alm.prn[j]), alm.week, alm.toa_s, alm.week * SAT.WEEK_S
                            + alm.toa_s, float(alm.af0[j]), float(alm.af1[j]), 0.0, 0.0, 0.0,
                            float(alm.m0[j]), 0.0, float(alm.e[j]), 0.0, float(alm.sqrt_a[j]),
                            0.0, float(alm.omega0[j]), 0.0, float(alm.i0[j]), 0.0,
                            float(alm.w[j]), float(alm.omega_dot[j]), 0.0, 0.0)
        for tk in (-5000.0, 0.0, 1234.5, 7000.0):
            ref = sat_states(alm.select(np.arange(len(alm)) == j), tk)
            p, v, clk, drift = SAT.sat_state(eph, eph.toe_gps_s + tk)
            assert np.allclose(p, ref.pos_m[0], atol=1e-3)
            assert np.allclose(v, ref.vel_mps[0], atol=1e-3)
            assert clk == pytest.approx(float(ref.clock_bias_s[0]), abs=1e-12)
            assert drift == pytest.approx(float(ref.clock_drift_sps[0]), abs=1e-13)


def test_transmit_state_is_consistent_with_the_light_time():
    """The returned travel time closes the light-time equation for the rotated position."""
    from mwcv_sim.core.gnss import Almanac

    alm = Almanac.load().healthy()
    j = 0
    eph = SAT.Ephemeris(int(alm.prn[j]), alm.week, alm.toa_s, alm.week * SAT.WEEK_S + alm.toa_s,
                        0.0, 0.0, 0.0, 0.0, 0.0, float(alm.m0[j]), 0.0, float(alm.e[j]), 0.0,
                        float(alm.sqrt_a[j]), 0.0, float(alm.omega0[j]), 0.0, float(alm.i0[j]),
                        0.0, float(alm.w[j]), float(alm.omega_dot[j]), 0.0, 0.0)
    r = earth.geodetic_to_ecef(math.radians(40.0), math.radians(-105.0), 1600.0)
    t_rx = eph.toe_gps_s + 100.0
    p0, _, _, _ = SAT.sat_state(eph, t_rx - 0.07)
    pr = float(np.linalg.norm(p0 - r))
    st = SAT.transmit_state(eph, t_rx, pr, r)
    assert float(np.linalg.norm(st["pos"] - r)) / SAT.C_MPS == pytest.approx(st["tau_s"],
                                                                            abs=1e-12)
    assert st["t_tx"] == pytest.approx(t_rx - pr / SAT.C_MPS, abs=1e-12)  # zero sat clock


WALK = default_data_dir() / "rtklibexplorer_walk_0827"
needs_walk = pytest.mark.skipif(not (WALK / "rinex_from_ubx" / "walk.obs").is_file(),
                                reason="walk recording not in ../shared/data")


@pytest.fixture(scope="module")
def walk_raw_bag(tmp_path_factory):
    from mwcv_localization.importers_rinex import import_walk_raw

    out = tmp_path_factory.mktemp("walkraw") / "bag"
    rep = import_walk_raw(default_data_dir(), out)
    return out, rep


@needs_walk
def test_walk_raw_import_single_point_solution_against_rtk(walk_raw_bag):
    """Epochs read back from the bag (message round trip): four GPS satellites (three in a
    few epochs), and the
    least-squares solution from the written satellite states and corrections within 7 m
    horizontal RMS of the RTK reference (the data README's RTKLIB single point: ~8 m; a
    missing Sagnac rotation, relativistic clock term or satellite clock would be tens of m)."""
    from mwcv_msgs_py.bag import read_messages

    from mwcv_localization.msgconv import raw_epoch_from_msg  # RawEpoch (the fusion core type)

    bag, rep = walk_raw_bag
    assert rep.counts["/gnss/raw"] == 536 and rep.counts["/reference/fix"] == 536
    ref = {}
    for _, _, _, m in read_messages(bag, ["/reference/fix"]):
        ref[m.header.stamp.sec * 10**9 + m.header.stamp.nanosec] = (
            math.radians(m.latitude), math.radians(m.longitude), m.altitude)
    rt = np.array(sorted(ref))
    errs, x0, n4 = [], None, 0
    for _, _, _, m in read_messages(bag, ["/gnss/raw"]):
        ep = raw_epoch_from_msg(m)
        svs = {x.svid for x in ep.measurements}
        assert svs <= {10, 23, 27, 32} and len(svs) >= 3  # G23 is lost in 8 epochs
        n4 += len(svs) == 4
        if len(svs) < 4:
            continue
        ls = solve_ls([UsableSat(x, 0.0, 1.0, None) for x in ep.measurements], x0)
        x0 = np.append(ls.r_ecef_m, ls.clock_bias_m)
        k = rt[np.argmin(np.abs(rt - ep.stamp_ns))]
        assert abs(k - ep.stamp_ns) < 5_000_000  # same epoch (1 ms label difference)
        e = earth.geodetic_to_enu(*earth.ecef_to_geodetic(ls.r_ecef_m), *ref[k])
        errs.append(math.hypot(e[0], e[1]))
    assert n4 >= 520
    assert np.sqrt(np.mean(np.square(errs))) < 7.0


@needs_walk
def test_walk_three_satellites_switching_bounded_loose_only_drifts(walk_raw_bag, tmp_path):
    """G27 withheld from 20 s on: loose-only has no GPS KF fix and dead-reckons a hand-carried
    IMU; the switching filter keeps the three pseudoranges and stays within 10 m RMS."""
    from mwcv_localization.core.params import PARAMS_DIR, load_params
    from mwcv_localization.evaluate import evaluate
    from mwcv_localization.offline import fuse_bag

    bag, _ = walk_raw_bag
    rms = {}
    for mode in ("loose_raw", "switching"):
        p = load_params(PARAMS_DIR / "walk.yaml", PARAMS_DIR / "walk_raw.yaml", mode=mode,
                        raw_exclude_svids="27@20")
        s = fuse_bag(bag, tmp_path / mode, p, progress=False)
        rms[mode] = evaluate(tmp_path / mode, bag)["overall"]["horizontal_rms_m"]
        if mode == "switching":
            assert [x[1:3] for x in s["raw"]["switch_log"]][:1] == [["LOOSE", "TIGHT"]]
            assert s["raw"]["tight_epochs"] > 400
    assert rms["switching"] < 10.0
    assert rms["loose_raw"] > 3.0 * rms["switching"], rms
