"""The fusion node as a real process fed by a replayed bag: it must agree with the offline
``mwcv fuse`` of the same data (same core, same order by header stamps), and stay within a
bound of the reference. Uses the first 20 s of the shipped car recording (comma2k19).

The bound: against the recording's own reference trajectory (``/reference/fix``, the owner's
offline INS/GNSS/vision solution), the live node's ``/gps/filtered`` is no worse than the raw
u-blox fixes it fuses, scored the same way (``mwcv eval-fusion``): horizontal RMS at most the
fixes' RMS, the maximum at most the fixes' maximum plus the live-vs-offline tolerance. A filter
that drifts, rotates or lags its input fails it; the node-vs-offline check alone (same core on
both sides) would not see that."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mwcv_bringup.launch.replay import FUSION_INPUTS
from mwcv_msgs_py.bag import copy_bag, read_messages

pytestmark = pytest.mark.integration
ROOT = Path(__file__).resolve().parents[3]
COMMA = ROOT / "bags" / "comma2k19_seg40"
PARAMS = ROOT / "src" / "mwcv_localization" / "params" / "comma.yaml"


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

    rate = 2.0
    window = load_params(PARAMS).latency_window_s * rate  # as `mwcv replay` scales it
    graph = {"name": "fusion_replay", "nodes": [
        {"name": "fusion", "node": "fusion", "params_files": [str(PARAMS)],
         "parameters": {"latency_window_s": window}, "required": True}]}
    g = mwcv_graph(graph, replay=short_bag, replay_rate=rate,
                   parameters={"player": {"wait_for_subscribers": ["/imu/data"], "topics":
                                          list(FUSION_INPUTS)}},
                   record=["/odometry/filtered", "/gps/filtered", "/localization/status"])
    deadline_s = 20.0 / rate + 30.0
    import time
    t0 = time.monotonic()
    while g.alive("player") and time.monotonic() - t0 < deadline_s:
        g.check_required()
        time.sleep(0.2)
    assert not g.alive("player"), "player did not finish the bag"
    # the node's end-of-input flush (after flush_after_s = 2 s without input): waited for on its
    # own log line, not a fixed wall-clock sleep (the flush runs later on a loaded machine)
    t0 = time.monotonic()
    while "queue flushed" not in g.log("fusion") and time.monotonic() - t0 < 60.0:
        g.check_required()
        time.sleep(0.2)
    assert "queue flushed" in g.log("fusion"), "the fusion never flushed its queue after the bag ended"
    # (no wait for the recorder: /odometry/filtered is RELIABLE and g.stop() stops it last)
    g.stop()
    statuses = [m for *_x, m in read_messages(g.run_dir / "bag", ["/localization/status"])]
    status = statuses[-1] if statuses else None

    live, ref = _positions(g.run_dir / "bag"), _positions(offline)
    common = sorted(set(live) & set(ref))
    assert len(common) > 0.9 * len(ref), f"only {len(common)} of {len(ref)} offline outputs seen live"
    d = np.array([math.dist(live[t], ref[t]) for t in common])
    assert d.max() < 0.05, f"live vs offline position differs by up to {d.max():.3f} m"
    assert status is not None and status.mode_name == "LOOSE" and status.updates_rejected == 0, status

    from mwcv_localization.evaluate import evaluate
    score = evaluate(g.run_dir / "bag", short_bag)
    fused, raw = score["overall"], score["gnss_fix"]
    assert score["reference_topic"] == "/reference/fix" and fused["n"] > 0.9 * len(ref) and raw["n"] > 100
    assert fused["horizontal_rms_m"] <= raw["horizontal_rms_m"], (fused, raw)
    assert fused["horizontal_max_m"] <= raw["horizontal_max_m"] + 0.05, (fused, raw)
