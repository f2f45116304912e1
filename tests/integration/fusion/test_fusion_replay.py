"""The fusion node as a real process fed by a replayed bag: it must agree with the offline
``mwcv fuse`` of the same data (same core, same order by header stamps), and stay within a
bound of the reference. Uses the first 20 s of the shipped car recording (comma2k19).

The bound: against the recording's own reference trajectory (``/reference/fix``, the owner's
offline INS/GNSS/vision solution), the live node's ``/gps/filtered`` is no worse than the raw
u-blox fixes it fuses, scored the same way (``mwcv eval-fusion``): horizontal RMS at most the
fixes' RMS, the maximum at most the fixes' maximum plus the live-vs-offline tolerance (scored on
the offline run, every output, plus the largest live-vs-offline difference). A filter
that drifts, rotates or lags its input fails it; the node-vs-offline check alone (same core on
both sides) would not see that."""
from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from mwcv_bringup.launch.replay import FUSION_INPUTS
from mwcv_msgs_py.bag import bag_info, copy_bag, read_messages

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[3]
COMMA = ROOT / "bags" / "comma2k19_seg40"
PARAMS = ROOT / "src" / "mwcv_localization" / "params" / "comma.yaml"


def _stamp(m) -> int:
    return m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec


def _positions(bag: Path) -> dict[int, tuple[float, float]]:
    out = {}
    for _t, _ty, _ns, m in read_messages(bag, ["/odometry/filtered"]):
        st = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        out[st] = (m.pose.pose.position.x, m.pose.pose.position.y)
    return out


@pytest.fixture(scope="module")
def short_bag(tmp_path_factory):
    if not COMMA.exists():
        pytest.fail(f"shipped bag {COMMA} missing")
    p = tmp_path_factory.mktemp("comma") / "comma20"
    copy_bag(COMMA, p, duration_s=20.0)
    return p


def test_replay_through_the_fusion_node_agrees_with_offline_fuse(mwcv_graph, short_bag, tmp_path):
    from mwcv_localization.core.params import load_params
    from mwcv_localization.offline import fuse_bag
    offline = tmp_path / "offline"
    fuse_bag(short_bag, offline, load_params(PARAMS), progress=False)

    # Same inputs as offline is the premise, so the live node is given the time a loaded machine
    # takes from it: a latency window of 2 wall seconds (late_s data seconds at the play rate;
    # offline, order is by stamp alone; live, a subscription serviced that late behind another
    # still counts, and the window changes only when outputs leave, not what they are; a 2x
    # play with a 2-data-second window, at load 13-15, dropped 28 measurements late and lost
    # IMU stretches), and flush_after_s (wall) long enough that a player stalled by the load is
    # not taken for the end of the bag. Played at 2x (issue 18, suite time; was 1x): with the
    # window in wall seconds, 10 of 10 runs passed beside two busy loops at load 12-18
    # (2026-12-18), the node's waits are on evidence (matched subscriptions, its flush line, the
    # last offline period's output), and an output it missed must be one it lacked input for.
    rate = 2.0
    late_s, idle_s = 2.0 * rate, 5.0
    graph = {"name": "fusion_replay", "nodes": [
        {"name": "fusion", "node": "fusion", "params_files": [str(PARAMS)],
         "parameters": {"latency_window_s": late_s, "flush_after_s": idle_s}, "required": True}]}
    # The live node must see the offline run's inputs and every one of its outputs must be caught:
    # the player starts paused and plays once the evidence is in, not after a fixed delay (under
    # load a new subscription matches seconds late, and the outputs of those seconds were lost:
    # "only N of M offline outputs seen live" in fresh-clone runs): every played topic matched by
    # the fusion (the player's wait_for_subscribers counts matched subscriptions), and the test's
    # RELIABLE subscriptions of the outputs matched to the fusion's publishers (DDS's own count:
    # the recorder's match cannot be seen from here, so the outputs are taken by the probe)
    played = [t for t in FUSION_INPUTS if t in bag_info(short_bag)["topics"]]
    control = tmp_path / "player.ctl"
    g = mwcv_graph(graph, replay=short_bag, replay_rate=rate,
                   parameters={"player": {"wait_for_subscribers": played, "topics": list(FUSION_INPUTS),
                                          "start_paused": True, "control_file": str(control)}})
    outs = {t: g.topic(t, reliable=True) for t in ("/odometry/filtered", "/gps/filtered", "/localization/status")}
    g.topic("/diagnostics")
    for t in outs:
        g.wait_matched(t)
    control.write_text("resume\n")
    import time
    deadline_s = 20.0 / rate + 60.0
    t0 = time.monotonic()
    while g.alive("player") and time.monotonic() - t0 < deadline_s:
        g.check_required()
        time.sleep(0.2)
    assert not g.alive("player"), "player did not finish the bag"
    # the node's end-of-input flush (after flush_after_s without input): waited for on its own log
    # line, not a fixed wall-clock sleep (the flush runs later on a loaded machine); then a
    # "fusion: filter" diagnostic published after it (so after the last input: imu_received final)
    t0 = time.monotonic()
    while "queue flushed" not in g.log("fusion") and time.monotonic() - t0 < 60.0:
        g.check_required()
        time.sleep(0.2)
    assert "queue flushed" in g.log("fusion"), "the fusion never flushed its queue after the bag ended"
    diag = g.wait_for_diagnostic("fusion: filter", lambda _lv: True, timeout=30.0)
    # the flushed outputs are on their way (RELIABLE, every one caught): the last output period's
    # output of the offline run, or its status, marks the end
    ref = _positions(offline)
    last_ns = max(ref)
    g.wait_for("/odometry/filtered", lambda m: _stamp(m) >= last_ns - round(1e9 / load_params(PARAMS).output_rate_hz),
               timeout=30.0, since_now=False, description="the live output of the last offline period")
    status = outs["/localization/status"].latest()
    g.assert_exit_codes()

    live = {_stamp(m): (m.pose.pose.position.x, m.pose.pose.position.y) for m in outs["/odometry/filtered"].messages()}
    print(f"\nlive {len(live)} offline {len(ref)} common {len(set(live) & set(ref))}; "
          f"status {status.message if status else None}")
    assert status is not None and status.mode_name == "LOOSE" and status.updates_rejected == 0, status
    # Same core, same inputs: an output in every output period of the offline run, at the same
    # position. The core outputs at the first IMU sample of each period (outputs.Schedule), so a
    # sample the loaded node did not get moves that period's output to the next sample's stamp:
    # matched by period, compared with the offline track at the live stamp (20 Hz, linear: mm).
    # A period with no live output at all needs every IMU sample of it lost (or dropped late),
    # so there are at most as many as the node's own counters say it lacked: the bag's samples
    # less the ones it received ("fusion: filter" diagnostic, imu_received, after the end of the
    # bag), plus its late drops. A node that publishes nothing, or outputs on another grid, fails.
    received = int({kv.key: kv.value for kv in diag.values}["imu_received"])
    n_imu = bag_info(short_bag)["topics"]["/imu/data"]["count"]
    late = int(m.group(1)) if (m := re.search(r"\blate=(\d+)", status.message)) else 0
    assert received <= n_imu, (received, n_imu)
    period_ns = round(1e9 / load_params(PARAMS).output_rate_hz)
    by_period = {}
    for t in sorted(live):
        by_period.setdefault(t // period_ns, t)
    missing = sorted({t // period_ns for t in ref} - set(by_period))
    k0 = min(t // period_ns for t in ref)
    print(f"imu {received} of {n_imu} received, late {late}, {len(missing)} periods without a live output"
          + (f" (periods {missing[0] - k0}..{missing[-1] - k0} of {len(ref)})" if missing else ""))
    assert len(missing) <= n_imu - received + late, \
        (f"{len(missing)} of {len(ref)} offline output periods without a live output; the node lacked only "
         f"{n_imu - received} IMU samples and dropped {late} late: {status.message}")
    rt = np.array(sorted(ref))
    rx, ry = np.array([ref[t] for t in rt]).T
    on = [by_period[k] for k in {t // period_ns for t in ref} if k in by_period and rt[0] <= by_period[k] <= rt[-1]]
    d = np.array([math.hypot(live[t][0] - np.interp(t, rt, rx), live[t][1] - np.interp(t, rt, ry)) for t in on])
    assert d.max() < 0.05, f"live vs offline position differs by up to {d.max():.3f} m"
    # one /gps/filtered per /odometry/filtered (the same FusionOutput), at the same stamps
    fixes = {_stamp(m) for m in outs["/gps/filtered"].messages()}
    assert fixes == set(live), (len(fixes), len(live))

    # against the reference: the live track is the offline one within d.max() (all periods,
    # checked above), so the offline run's score stands for it, on every output
    from mwcv_localization.evaluate import evaluate
    score = evaluate(offline, short_bag)
    fused, raw = score["overall"], score["gnss_fix"]
    print(f"offline vs reference: {fused}; raw fixes {raw}; live - offline <= {d.max():.4f} m")
    assert score["reference_topic"] == "/reference/fix" and fused["n"] > 0.9 * len(ref) and raw["n"] > 100
    assert fused["horizontal_rms_m"] + d.max() <= raw["horizontal_rms_m"], (fused, raw)
    assert fused["horizontal_max_m"] + d.max() <= raw["horizontal_max_m"] + 0.05, (fused, raw)
