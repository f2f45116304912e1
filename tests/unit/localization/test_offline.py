"""`mwcv fuse` / `mwcv eval-fusion` on the shipped bags (bags/*), through the CLI verbs.

Accuracy bounds come from the receivers, not from this code's output:

* comma2k19 (u-blox M8, standalone): data sheet 2.5 m CEP horizontal = 3.0 m 2-D RMS. With
  fixes decimated to 1 Hz (as in the thesis field test) the fused track must be at least as
  good as the receiver alone: horizontal RMS < 3.0 m against the reference.
* a 10 s GNSS outage with a consumer MEMS IMU: after convergence the residual specific-force
  error is below 0.2 m/s^2 (20 mg: tilt + accelerometer bias), so the position error grows by
  less than 0.5 * 0.2 * 10^2 = 10 m.
* the walk (u-blox X20 RTK, 1-2 cm sigmas at 4 Hz): between fixes the INS predicts 0.25 s at
  walking dynamics; the fused track must stay within 0.1 m RMS of the RTK reference.
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import bag_info, read_messages
from mwcv_localization.cli import register
from mwcv_localization.core.params import PARAMS_DIR

REPO = Path(__file__).resolve().parents[3]
COMMA = REPO / "bags" / "comma2k19_seg40"
WALK = REPO / "bags" / "walk_0827"


def _cli(argv):
    ap = argparse.ArgumentParser(prog="mwcv")
    register(ap.add_subparsers(dest="verb", required=True))
    args = ap.parse_args(argv)
    return args.func(args)


@pytest.fixture(scope="module")
def comma_1hz_outage(tmp_path_factory):
    out = tmp_path_factory.mktemp("f") / "comma_fused"
    rc = _cli(["fuse", str(COMMA), "--out", str(out), "--params",
               str(PARAMS_DIR / "comma.yaml"), "--gps-rate", "1", "--outage", "20:10",
               "--quiet"])
    assert rc == 0
    return out


def test_fuse_shipped_bags_exist_and_are_small():
    for bag in (COMMA, WALK):
        info = bag_info(bag, verify=False)
        assert {C.IMU.name, C.GPS_FIX.name, C.GPS_VEL.name, C.REFERENCE_FIX.name} <= set(
            info["topics"])
        size = sum(p.stat().st_size for p in bag.iterdir())
        assert size < 8e6


def test_fuse_comma_1hz_within_receiver_accuracy(comma_1hz_outage, capsys):
    rc = _cli(["eval-fusion", str(comma_1hz_outage), "--reference", str(COMMA), "--json"])
    assert rc == 0
    r = json.loads(capsys.readouterr().out)
    o = r["overall"]
    assert o["n"] > 1000  # 20 Hz output over 60 s
    assert o["horizontal_rms_m"] < 3.0
    (d,) = r["outages"]
    assert d["start_s"] == pytest.approx(20.0) and d["length_s"] == pytest.approx(10.0)
    assert d["horizontal_max_m"] < d["horizontal_error_at_start_m"] + 10.0
    assert r["fuse"]["gps_rate_hz"] == 1.0


def test_fuse_outputs_follow_the_contract(comma_1hz_outage):
    info = bag_info(comma_1hz_outage)
    t = info["topics"]
    assert t[C.ODOM_FILTERED.name]["type"] == C.ODOM_FILTERED.type
    assert t[C.GPS_FILTERED.name]["rate_hz"] >= 10.0
    assert t[C.LOC_STATUS.name]["type"] == "mwcv_msgs/msg/LocalizationStatus"
    odo = [m for _, _, _, m in read_messages(comma_1hz_outage, [C.ODOM_FILTERED.name])]
    assert odo[0].header.frame_id == C.FRAME_MAP and odo[0].child_frame_id == C.FRAME_BASE
    for m in odo[::50]:
        cov = np.asarray(m.pose.covariance).reshape(6, 6)
        assert np.all(np.isfinite(cov)) and np.all(np.linalg.eigvalsh(cov) > 0)
        assert m.twist.twist.linear.x > 5.0  # body-frame forward speed of the car (8-20 m/s)
    st = [m for _, _, _, m in read_messages(comma_1hz_outage, [C.LOC_STATUS.name])]
    t0 = st[0].header.stamp.sec + st[0].header.stamp.nanosec * 1e-9
    modes = {round(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 - t0): m.mode_name
             for m in st}
    assert modes[26] == "DEAD_RECKONING" and modes[40] == "LOOSE"
    assert all(m.covariance_ok for m in st)


def test_fuse_is_deterministic_and_cli_reports_json(comma_1hz_outage, tmp_path, capsys):
    out = tmp_path / "again"
    assert _cli(["fuse", str(COMMA), "--out", str(out), "--params",
                 str(PARAMS_DIR / "comma.yaml"), "--gps-rate", "1", "--outage", "20:10",
                 "--json", "--quiet"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["messages_in"] == 6256 + 579 * 2 + 1244 and s["counters"]["imu"] == 6256
    # the CAN wheel speed (21 Hz) drives the odometer updates at odom_rate_hz (10 Hz)
    assert s["counters"]["odom_speeds"] == 1244 and 500 < s["counters"]["odom"] < 600
    t0 = bag_info(COMMA, verify=False)["start_ns"]
    in_window = sum(1 for _, _, _, m in read_messages(COMMA, [C.GPS_FIX.name, C.GPS_VEL.name])
                    if 20e9 <= m.header.stamp.sec * 1e9 + m.header.stamp.nanosec - t0 < 30e9)
    assert s["dropped_gnss"]["outage"] == in_window > 150  # ~10 s of 10 Hz fixes + velocities
    outs = [[(t, m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.orientation.z)
             for _, _, t, m in read_messages(b, [C.ODOM_FILTERED.name])]
            for b in (comma_1hz_outage, out)]
    assert outs[0] == outs[1]
    assert _cli(["fuse", str(COMMA), "--out", str(out), "--quiet"]) == 2
    assert "already exists" in capsys.readouterr().err
    assert _cli(["fuse", str(COMMA), "--out", str(tmp_path / "x"), "--outage", "5", "--quiet"]) == 2
    assert "START:LEN" in capsys.readouterr().err


def test_fuse_walk_follows_rtk(tmp_path, capsys):
    out = tmp_path / "walk_fused"
    assert _cli(["fuse", str(WALK), "--out", str(out), "--params", str(PARAMS_DIR / "walk.yaml"),
                 "--quiet"]) == 0
    capsys.readouterr()
    assert _cli(["eval-fusion", str(out), "--reference", str(WALK), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert r["overall"]["horizontal_rms_m"] < 0.1
    assert r["fuse"]["final_mode"] == "LOOSE"



def test_fuse_compiles_the_kernels_only_for_long_inputs(tmp_path, monkeypatch):
    """`mwcv fuse` asks for the numba kernels only from JIT_MIN_IMU_SAMPLES IMU samples on (below,
    numba's load costs more than it saves): the 60 s comma segment runs the Python kernels, and
    the same bag with the threshold at 1 sample asks for the compiled ones (MWCV_FUSION_JIT's
    override of that default: test_fusion_jit.py).

    What is asserted is the question fuse_bag asks make_fusion, which it asks once, from the
    bag's counts, before it reads a message to fuse: the stand-in records it and stops the run
    there (_Asked), instead of fusing the 60 s segment twice with the Python kernels for
    nothing this test looks at (issue 18). A threshold compared the wrong way, or a fixed
    answer (jit always on, always off), still gives another list (planted and seen)."""
    from mwcv_localization import offline
    asked = []

    class _Asked(Exception):
        pass

    def make_fusion(params, jit=None):
        asked.append(jit)
        raise _Asked

    monkeypatch.setattr(offline, "jit_wanted", lambda default: default)  # no environment override
    monkeypatch.setattr(offline, "make_fusion", make_fusion)
    with pytest.raises(_Asked):
        offline.fuse_bag(COMMA, tmp_path / "short", progress=False)
    monkeypatch.setattr(offline, "JIT_MIN_IMU_SAMPLES", 1)
    with pytest.raises(_Asked):
        offline.fuse_bag(COMMA, tmp_path / "long", progress=False)
    assert asked == [False, True]
