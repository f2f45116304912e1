"""Fault injection core (mwcv_bringup.faults.plan): the fault file, its errors, the per-message
decisions, the CDR stamp access and the wiring into a graph. No rclpy, no processes."""
from __future__ import annotations

import json
import math
import random
import signal
from pathlib import Path

import pytest

from mwcv_bringup.faults import plan as F
from mwcv_bringup.graph import load_graph
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore

SHIPPED = sorted(Path(F.builtin_faults("combined")).parent.glob("*.yaml"))
NS = 1_000_000_000


def _plan(*entries, seed=0, nodes=None):
    return F.parse({"seed": seed, "faults": list(entries)}, "f.yaml", nodes)


def _imu_cdr(t_ns: int, wz: float = 0.1) -> bytes:
    from mwcv_msgs_py.codec import bag_types, imu_msg
    return bytes(typestore().serialize_cdr(imu_msg(bag_types, t_ns, C.FRAME_IMU, (0.0, 0.0, wz), (0.0, 0.0, 9.8)), C.IMU.type))


# ----------------------------------------------------------------------------- the files
def test_every_shipped_file_parses_and_is_documented():
    assert {p.stem for p in SHIPPED} >= {"gnss_outage", "satellites", "imu_spikes", "imu_nan", "frozen", "drop",
                                         "delay", "kill", "combined"}
    for p in SHIPPED:
        plan = F.load(p)
        assert plan.topic_faults or plan.satellites or plan.kills, p
        assert p.read_text().lstrip().startswith("#"), f"{p.name} has no header comment"
    combined = F.load("combined")  # the shipped name resolves like a graph name
    kinds = {f.kind for f in combined.topic_faults}
    assert kinds == {"drop", "delay", "freeze", "nan", "spike"}
    assert combined.satellites and combined.kills
    assert set(F.GNSS_TOPICS) <= set(combined.topics)
    assert F.load("combined", node_names=[n.name for n in load_graph("mission").nodes]).kills


def test_gnss_outage_expands_to_the_three_gnss_topics():
    plan = _plan({"kind": "gnss_outage", "start_s": 15.0, "end_s": 25.0})
    assert plan.topics == [C.GPS_FIX.name, C.GPS_VEL.name, C.GNSS_RAW.name]
    for t in plan.topics:
        tf = plan.for_topic(t)
        rng = random.Random(0)
        assert tf.decide(int(14.99 * NS), rng).passthrough
        assert tf.decide(15 * NS, rng).drop and tf.decide(25 * NS, rng).drop  # closed window
        assert tf.decide(25 * NS + 1, rng).passthrough


@pytest.mark.parametrize("data, key", [
    ({"faults": [{"kind": "blackout"}]}, "faults[0].kind"),
    ({"faults": [{"kind": "drop"}]}, "faults[0].topic"),
    ({"faults": [{"kind": "drop", "topic": "/imu/dta"}]}, "faults[0].topic"),
    ({"faults": [{"kind": "drop", "topic": "/clock"}]}, "faults[0].topic"),
    ({"faults": [{"kind": "drop", "topic": "/imu/data", "probability": 1.5}]}, "faults[0].probability"),
    ({"faults": [{"kind": "drop", "topic": "/imu/data", "probablity": 0.5}]}, "faults[0].probablity"),
    ({"faults": [{"kind": "drop", "topic": "/imu/data", "start_s": 5.0, "end_s": 4.0}]}, "faults[0].end_s"),
    ({"faults": [{"kind": "drop", "topic": "/imu/data", "start_s": "soon"}]}, "faults[0].start_s"),
    ({"faults": [{"kind": "delay", "topic": "/gps/fix"}]}, "faults[0].delay_s"),
    ({"faults": [{"kind": "delay", "topic": "/gps/fix", "delay_s": -1.0}]}, "faults[0].delay_s"),
    ({"faults": [{"kind": "spike", "topic": "/imu/data"}]}, "faults[0].magnitude"),
    ({"faults": [{"kind": "nan", "topic": "/imu/data", "fields": ["angular_velocity.w"]}]}, "faults[0].fields"),
    ({"faults": [{"kind": "nan", "topic": "/imu/data", "fields": ["header.frame_id"]}]}, "faults[0].fields"),
    ({"faults": [{"kind": "nan", "topic": "/localization/status"}]}, "faults[0].fields"),
    ({"faults": [{"kind": "freeze", "topic": "/odometry/filtered", "start_s": 1.0, "restamp": "yes"}]},
     "faults[0].restamp"),
    ({"faults": [{"kind": "satellites", "times_s": [0.0, 10.0], "counts": [8]}]}, "faults[0].counts"),
    ({"faults": [{"kind": "satellites", "times_s": [0.0, 10.0], "counts": [8, -2]}]}, "faults[0].counts[1]"),
    ({"faults": [{"kind": "satellites", "times_s": [0.0, 0.0], "counts": [8, 3]}]}, "faults[0].times_s[1]"),
    ({"faults": [{"kind": "kill", "node": "heading_ctrl"}]}, "faults[0].at_s"),
    ({"faults": [{"kind": "kill", "node": "heading_ctl", "at_s": 3.0}]}, "faults[0].node"),
    ({"faults": [{"kind": "kill", "node": "heading_ctrl", "at_s": 3.0, "signal": "SIGFOO"}]}, "faults[0].signal"),
    ({"faults": [{"kind": "gnss_outage", "start_s": 1.0}]}, "faults[0].end_s"),
    ({"faults": [{"kind": "drop", "topic": "/imu/data"}, "oops"]}, "faults[1]"),
    ({"seed": 1.5}, "seed"),
    ({"fault": []}, "fault"),
    ({"faults": {"kind": "drop"}}, "faults"),
])
def test_a_bad_file_gives_one_line_naming_the_key(data, key):
    with pytest.raises(F.FaultError) as ei:
        F.parse(data, "bad.yaml", node_names=["plant", "fusion", "heading_ctrl"])
    msg = str(ei.value)
    assert msg.startswith(f"bad.yaml: {key}:"), msg
    assert "\n" not in msg


def test_bad_yaml_and_missing_file_are_one_line_errors(tmp_path):
    p = tmp_path / "f.yaml"
    p.write_text("faults: [kind: drop\n  topic: x")
    with pytest.raises(F.FaultError, match="not valid YAML") as ei:
        F.load(p)
    assert "\n" not in str(ei.value)
    with pytest.raises(F.FaultError, match="fault file not found"):
        F.load(tmp_path / "nope.yaml")


# ----------------------------------------------------------------------------- decisions
def test_probabilistic_drop_rate_matches_the_probability_and_the_seed_repeats_it():
    p, n = 0.25, 4000
    tf = _plan({"kind": "drop", "topic": "/imu/data", "probability": p}).for_topic("/imu/data")

    def run(seed):
        rng = random.Random(seed)
        return [tf.decide(k * 10_000_000, rng).drop for k in range(n)]

    a = run(3)
    assert abs(sum(a) - p * n) < 4 * math.sqrt(n * p * (1 - p))  # binomial, 4 sigma
    assert a == run(3) and a != run(4)


def test_drop_wins_freeze_skips_corruption_and_delays_combine():
    plan = _plan({"kind": "spike", "topic": "/imu/data", "magnitude": 2.0, "fields": ["angular_velocity.z"]},
                 {"kind": "delay", "topic": "/imu/data", "delay_s": 0.3},
                 {"kind": "freeze", "topic": "/imu/data", "start_s": 10.0, "end_s": 11.0, "restamp": True},
                 {"kind": "drop", "topic": "/imu/data", "start_s": 20.0, "end_s": 21.0})
    tf, rng = plan.for_topic("/imu/data"), random.Random(0)
    d = tf.decide(5 * NS, rng)
    assert d.corrupt == (("angular_velocity.z", 2.0),) or d.corrupt == (("angular_velocity.z", -2.0),)
    assert d.delay_ns == 300_000_000 and not d.drop and not d.freeze and set(d.faults) == {0, 1}
    d = tf.decide(10 * NS, rng)
    assert d.freeze and d.restamp and not d.corrupt and d.delay_ns == 300_000_000
    d = tf.decide(20 * NS, rng)
    assert d.drop and d.faults == (3,)


def test_spikes_have_both_signs_and_the_magnitude_nan_sets_every_default_field():
    tf = _plan({"kind": "spike", "topic": "/imu/data", "magnitude": 5.0}).for_topic("/imu/data")
    rng = random.Random(1)
    signs = set()
    for k in range(50):
        d = tf.decide(k, rng)
        assert [p for p, _ in d.corrupt] == list(F.DEFAULT_FIELDS[C.IMU.type])
        assert {abs(v) for _, v in d.corrupt} == {5.0}
        signs.add(d.corrupt[0][1] > 0)
    assert signs == {True, False}
    d = _plan({"kind": "nan", "topic": "/imu/data"}).for_topic("/imu/data").decide(0, rng)
    assert len(d.corrupt) == 6 and all(math.isnan(v) for _, v in d.corrupt)


def test_outside_every_window_a_message_passes_untouched_without_drawing():
    tf = _plan({"kind": "drop", "topic": "/gps/fix", "start_s": 1.0, "end_s": 2.0, "probability": 0.5}
               ).for_topic("/gps/fix")
    rng = random.Random(0)
    state = rng.getstate()
    assert tf.decide(0, rng) is F.PASS and tf.decide(3 * NS, rng) is F.PASS
    assert rng.getstate() == state


# ----------------------------------------------------------------------------- bytes, fields
def test_stamp_read_and_rewritten_in_the_cdr_bytes():
    t = 12 * NS + 345_678_901
    raw = _imu_cdr(t, wz=0.25)
    assert F.header_stamp_ns(raw) == t
    raw2 = F.with_stamp(raw, 99 * NS + 1)
    assert len(raw2) == len(raw) and F.header_stamp_ns(raw2) == 99 * NS + 1
    m = typestore().deserialize_cdr(raw2, C.IMU.type)
    assert m.header.frame_id == C.FRAME_IMU and m.angular_velocity.z == 0.25  # payload untouched
    # the stamp offset holds for every faultable contract type (they all start with a Header)
    from mwcv_msgs_py.codec import bag_types, navsatfix_msg
    fix = bytes(typestore().serialize_cdr(navsatfix_msg(bag_types, t, C.FRAME_GPS, 43.9, -78.9, 84.0), C.GPS_FIX.type))
    assert F.header_stamp_ns(fix) == t


def test_corruption_applies_to_message_objects():
    from mwcv_msgs_py.codec import bag_types, imu_msg
    m = imu_msg(bag_types, 0, C.FRAME_IMU, (0.0, 0.0, 0.1), (0.0, 0.0, 9.8))
    F.apply_corruption(m, [("angular_velocity.z", 2.0), ("linear_acceleration.x", math.nan)])
    assert m.angular_velocity.z == pytest.approx(2.1) and math.isnan(m.linear_acceleration.x)
    assert m.linear_acceleration.z == 9.8


# ----------------------------------------------------------------------------- graph wiring
def _small_graph():
    g = load_graph("mission")
    g.nodes = [n for n in g.nodes if n.name in ("plant", "fusion", "heading_ctrl")]
    return g


def test_apply_to_graph_remaps_producers_inserts_the_relay_and_sets_the_plant_schedule():
    g = _small_graph()
    plan = F.parse({"seed": 5, "faults": [
        {"kind": "nan", "topic": "/imu/data", "start_s": 1.0, "end_s": 2.0},
        {"kind": "freeze", "topic": "/odometry/filtered", "start_s": 3.0},
        {"kind": "satellites", "times_s": [0.0, 30.0], "counts": [-1, 3]},
        {"kind": "kill", "node": "heading_ctrl", "at_s": 12.0}]}, "f.yaml", [n.name for n in g.nodes])
    kills = F.apply_to_graph(g, plan)
    assert kills == [(12.0, "heading_ctrl", int(signal.SIGKILL))]
    relay = g.nodes[0]
    assert relay.name == "fault_injector" and relay.node == "fault_injector" and relay.required
    back = F.FaultPlan.from_relay_json(relay.parameters["plan"])
    assert back.seed == 5 and back.topic_faults == plan.topic_faults
    assert g.node("plant").remap["imu/data"] == "faults/in/imu/data"
    assert g.node("fusion").remap["odometry/filtered"] == "faults/in/odometry/filtered"
    assert "imu/data" not in g.node("fusion").remap and not g.node("heading_ctrl").remap
    assert g.node("plant").parameters["gnss_schedule_times_s"] == [0.0, 30.0]
    assert g.node("plant").parameters["gnss_schedule_counts"] == [-1, 3]
    json.loads(relay.parameters["plan"])  # a plain JSON string parameter


def test_apply_to_graph_errors_name_the_fault():
    g = _small_graph()
    with pytest.raises(F.FaultError, match=r"faults\[0\]\.topic: no node of the graph publishes /heading_ref"):
        F.apply_to_graph(g, _plan({"kind": "drop", "topic": "/heading_ref"}))
    with pytest.raises(F.FaultError, match=r"faults\[0\]\.node: no node 'planner'"):
        F.apply_to_graph(_small_graph(), _plan({"kind": "kill", "node": "planner", "at_s": 1.0}))
    no_plant = _small_graph()
    no_plant.nodes = [n for n in no_plant.nodes if n.node != "plant"]
    with pytest.raises(F.FaultError, match="satellites: the graph has no plant"):
        F.apply_to_graph(no_plant, _plan({"kind": "satellites", "times_s": [0.0], "counts": [3]}))
    # an explicit producer overrides the contract's publisher column
    g = _small_graph()
    F.apply_to_graph(g, _plan({"kind": "drop", "topic": "/heading_ref", "producer": "plant"},
                              nodes=[n.name for n in g.nodes]))
    assert g.node("plant").remap["heading_ref"] == "faults/in/heading_ref"


# ----------------------------------------------------------------------------- CLI
def test_up_help_documents_faults(capsys):
    from mwcv_bringup.cli import main
    with pytest.raises(SystemExit):
        main(["up", "--help"])
    out = " ".join(capsys.readouterr().out.split())
    assert "--faults FILE.yaml" in out and "GNSS outages" in out and "config/faults" in out


def test_up_with_a_bad_fault_file_fails_before_any_node_starts(tmp_path, capsys):
    from mwcv_bringup.cli import main
    bad = tmp_path / "bad.yaml"
    bad.write_text("faults:\n  - {kind: drop, topic: /imu/data, probability: 2.0}\n")
    run = tmp_path / "run"
    assert main(["up", "mission", "--faults", str(bad), "--run-dir", str(run), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"error: {bad}: faults[0].probability: must be in [0.0, 1.0], got 2.0"
    assert not run.exists()  # nothing was started (the run folder is made before the first node)
    bad.write_text("faults:\n  - {kind: kill, node: nobody, at_s: 1.0}\n")
    assert main(["up", "mission", "--faults", str(bad), "--run-dir", str(run), "--quiet"]) == 2
    assert "faults[0].node: no node 'nobody' in the graph" in capsys.readouterr().err
