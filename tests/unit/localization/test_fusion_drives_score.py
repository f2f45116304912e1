"""The acceptance scorer (mwcv_localization.testing.score) on synthetic tracks whose errors are
known by construction: a reference driving east at 10 m/s, and a "fused" track displaced from
it by a chosen error; every expected number below is computed from that construction."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mwcv_localization.core import earth
from mwcv_localization.testing import score as S

LAT0, LON0, H0 = math.radians(48.1), math.radians(11.6), 500.0
NS = 1_000_000_000
T0 = 1_800_000_000 * NS


def _lla(enu):
    lat, lon, h = earth.enu_to_geodetic(enu, LAT0, LON0, H0)
    return np.stack([np.degrees(lat), np.degrees(lon), h], axis=1)


def _truth(t):
    return np.stack([10.0 * t, np.zeros_like(t), np.zeros_like(t)], axis=1)


def _reference(duration=200.0, rate=10.0):
    t = np.round(np.arange(0.0, duration + 1e-9, 1.0 / rate), 6)
    return T0 + np.round(t * NS).astype(np.int64), _lla(_truth(t)), t


def _track(t, err_north, finite=None):
    enu = _truth(t)
    enu[:, 1] += err_north
    lla = _lla(enu)
    fin = np.ones(len(t), dtype=bool) if finite is None else finite
    lla[~fin] = np.nan
    return S.Track(T0 + np.round(t * NS).astype(np.int64), lla, fin)


def test_convergence_rms_and_outage_maxima_of_a_known_error():
    ref_t, ref_lla, tr = _reference()
    t = np.round(np.arange(10.0, 200.0 + 1e-9, 0.05), 6)  # the first output 10 s in
    err = np.where((t >= 100.0) & (t < 110.0), 0.8, 0.3)
    err = np.where(t < 40.0, 2.0, err)  # not converged yet: inside the 30 s allowance
    win = [(T0 + 100 * NS, T0 + 110 * NS), (T0 + 150 * NS, T0 + 160 * NS)]
    r = S.score(_track(t, err), (ref_t, ref_lla), win)
    sel = tr >= 40.0  # 30 s after the first output (t = 10 s)
    e_ref = np.where((tr >= 100.0) & (tr < 110.0), 0.8, 0.3)[sel]
    assert r["epochs"] == sel.sum() and r["missing_epochs"] == 0
    assert math.isclose(r["convergence_share"], np.mean(e_ref <= 0.5), rel_tol=1e-12)
    assert math.isclose(r["horizontal_rms_m"], math.sqrt(np.mean(e_ref**2)), rel_tol=1e-6)
    assert math.isclose(r["rms_of_max_m"], math.sqrt((0.8**2 + 0.3**2) / 2), rel_tol=1e-6)
    assert math.isclose(r["rate_hz"], 20.0, rel_tol=1e-9)
    assert r["all_finite"]
    v = S.check(r, "fixes")
    assert v["rate"] and v["finite"] and not v["convergence"] and not v["rms"]


def test_output_gaps_count_as_not_converged_and_low_rate_and_nan_fail():
    ref_t, ref_lla, tr = _reference()
    t = np.round(np.arange(0.0, 200.0 + 1e-9, 0.05), 6)
    keep = ~((t > 120.0) & (t < 125.0))  # a 5 s hole in the output
    t = t[keep]
    fin = np.ones(len(t), dtype=bool)
    fin[len(t) // 2] = False
    r = S.score(_track(t, 0.1, fin), (ref_t, ref_lla))
    hole = (tr > 120.0) & (tr < 125.0)
    assert r["missing_epochs"] == hole.sum()
    assert math.isclose(r["convergence_share"], 1.0 - hole.sum() / (tr >= 30.0).sum())
    assert not r["all_finite"] and r["nonfinite_outputs"] == 1
    assert not S.check(r, "fixes")["finite"]
    slow = np.round(np.arange(0.0, 200.0 + 1e-9, 0.2), 6)
    r2 = S.score(_track(slow, 0.1), (ref_t, ref_lla))
    assert math.isclose(r2["rate_hz"], 5.0) and not S.check(r2, "fixes")["rate"]


def test_no_output_scores_nothing_converged():
    ref_t, ref_lla, _ = _reference(60.0)
    r = S.score(S.Track(np.zeros(0, dtype=np.int64), np.zeros((0, 3)), np.zeros(0, bool)),
                (ref_t, ref_lla), [(T0 + 10 * NS, T0 + 20 * NS)])
    assert not r["all_finite"] and r["convergence_share"] == 0.0
    assert r["rms_of_max_m"] == math.inf
    assert not any(S.check(r, "outage_10s").values())


@settings(max_examples=25, deadline=None)
@given(d=st.floats(0.0, 2.0), ang=st.floats(-math.pi, math.pi),
       lag=st.floats(0.0, 0.049))
def test_constant_offset_gives_its_size(d, ang, lag):
    """A constant horizontal offset ``d`` in any direction, output stamps shifted off the
    reference epochs: RMS = d, converged share 1 or 0 by d <= 0.5 m."""
    ref_t, ref_lla, _ = _reference(80.0)
    t = np.round(np.arange(0.0, 80.0 + 1e-9, 0.05), 9) + lag
    enu = _truth(t)
    enu[:, 0] += d * math.cos(ang)
    enu[:, 1] += d * math.sin(ang)
    tr = S.Track(T0 + np.round(t * NS).astype(np.int64), _lla(enu), np.ones(len(t), bool))
    r = S.score(tr, (ref_t, ref_lla))
    assert r["missing_epochs"] == 0
    assert abs(r["horizontal_rms_m"] - d) < 1e-4
    if abs(d - 0.5) > 1e-3:
        assert r["convergence_share"] == (1.0 if d <= 0.5 else 0.0)


def test_outage_windows_are_even_and_fit():
    w = S.outage_windows(80.0, 595.0, 11, 10.0)
    assert len(w) == 11
    starts = np.array([a for a, _ in w])
    assert starts[0] >= 80.0 and starts[-1] + 10.0 <= 595.0
    assert np.allclose(np.diff(starts), (595.0 - 80.0) / 11)


def test_score_bag_reads_gps_filtered_and_the_outages_of_mwcv_fuse(tmp_path):
    """A fused bag written here (/gps/filtered 0.2 m north of the truth at 20 Hz, 1.0 m inside
    one 10 s outage listed in custom_data as mwcv fuse writes it) against a /reference/fix bag."""
    import json

    from mwcv_msgs_py import contract as C
    from mwcv_msgs_py.bag import BagWriter

    from mwcv_localization import msgconv as M

    ref_t, ref_lla, _ = _reference(100.0)
    with BagWriter(tmp_path / "ref") as bw:
        bw.add_topic(C.REFERENCE_FIX.name, C.REFERENCE_FIX.type)
        for t, (la, lo, al) in zip(ref_t, ref_lla):
            bw.write(C.REFERENCE_FIX.name, int(t), M.navsatfix_msg(int(t), "base_link", la, lo,
                                                                   al, None, 0, 2))
    t = np.round(np.arange(0.0, 100.0 + 1e-9, 0.05), 6)
    win = (T0 + 50 * NS, T0 + 60 * NS)
    tr = _track(t, np.where((t >= 50.0) & (t < 60.0), 1.0, 0.2))
    with BagWriter(tmp_path / "fused") as bw:
        bw.add_topic(C.GPS_FILTERED.name, C.GPS_FILTERED.type)
        for k in range(len(t)):
            bw.write(C.GPS_FILTERED.name, int(tr.t_ns[k]), M.navsatfix_msg(
                int(tr.t_ns[k]), "base_link", *tr.lla[k], np.eye(3) * 0.01, 3, 0))
        bw.set_custom_data("mwcv_fuse", json.dumps({"outages_ns": [list(win)]}))
    r = S.score_bag(tmp_path / "fused", tmp_path / "ref")
    assert r["kind"] == "outage_10s" and len(r["outages"]) == 1
    assert abs(r["rms_of_max_m"] - 1.0) < 1e-4
    assert r["pass"] == {"rate": True, "finite": True, "outages": True}
    e = np.where((ref_t >= win[0]) & (ref_t < win[1]), 1.0, 0.2)[ref_t >= T0 + 30 * NS]
    assert abs(r["horizontal_rms_m"] - math.sqrt(np.mean(e**2))) < 1e-4
