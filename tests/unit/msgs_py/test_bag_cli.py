"""`mwcv bag` verbs and the record/replay option helpers (rosbag2 conventions), on generated
inputs: topic selection, QoS adaptation and overrides, recover/filter/info through the CLI."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from hypothesis import given, settings, strategies as st

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagWriter, bag_info, read_messages



def _word(chars: str):
    # sampled characters joined, not st.from_regex/st.text: those build hypothesis's Unicode
    # tables (unicode_data/, ~5 s per worker on a fresh clone at load 10)
    return st.lists(st.sampled_from(chars), min_size=1, max_size=4).map("".join)


_LOWER = "abcdefghijklmnopqrstuvwxyz"
# the names of r"/[a-z]{1,4}(/[a-z_]{1,4})?"
NAMES = st.lists(st.builds(lambda a, b: f"/{a}" + (f"/{b}" if b else ""), _word(_LOWER),
                           st.none() | _word(_LOWER + "_")), min_size=1, max_size=8, unique=True)


@settings(max_examples=60, deadline=None)
@given(names=NAMES, data=st.data())
def test_topic_selection_is_list_or_regex_minus_exclusion(names, data):
    import re
    from mwcv_bringup.nodes.player import select_topics
    listed = data.draw(st.lists(st.sampled_from(names), unique=True))
    regex = data.draw(st.sampled_from(["", "^/a", "b", "_"]))
    exclude = data.draw(st.sampled_from(["", "^/b", "a$"]))
    got = select_topics(names, listed, regex, exclude)
    for n in names:  # the rule, spelled out independently
        chosen = (not listed and not regex) or n in listed or (bool(regex) and re.search(regex, n) is not None)
        excluded = bool(exclude) and re.search(exclude, n) is not None
        assert (n in got) == (chosen and not excluded), n
    with pytest.raises(ValueError, match="bad regex"):
        select_topics(names, [], "(", "")


def test_adapted_qos_is_reliable_or_latched_only_when_every_publisher_is():
    from rclpy.qos import DurabilityPolicy as D, QoSProfile, ReliabilityPolicy as R
    from mwcv_bringup.nodes.recorder import adapted_qos
    from mwcv_bringup.nodes.player import qos_from_offered
    from mwcv_bringup.nodes.recorder import to_rosbags_qos
    rel_tl = QoSProfile(depth=1, reliability=R.RELIABLE, durability=D.TRANSIENT_LOCAL)
    be_vol = QoSProfile(depth=5, reliability=R.BEST_EFFORT, durability=D.VOLATILE)
    rel_vol = QoSProfile(depth=10, reliability=R.RELIABLE, durability=D.VOLATILE)
    for offered, want in [([rel_tl], (R.RELIABLE, D.TRANSIENT_LOCAL)), ([rel_tl, rel_vol], (R.RELIABLE, D.VOLATILE)),
                          ([rel_tl, be_vol], (R.BEST_EFFORT, D.VOLATILE)), ([be_vol], (R.BEST_EFFORT, D.VOLATILE))]:
        q = adapted_qos(offered)
        assert (q.reliability, q.durability) == want
        p = qos_from_offered([to_rosbags_qos(o) for o in offered])  # the player's reading of the bag
        assert (p.reliability, p.durability) == want and p.depth == max(o.depth for o in offered)
    assert qos_from_offered([]) is None


def test_qos_overrides_in_rosbag2_format(tmp_path):
    from rclpy.qos import DurabilityPolicy as D, HistoryPolicy as H, ReliabilityPolicy as R
    from mwcv_bringup.nodes.player import load_qos_overrides
    f = tmp_path / "o.yaml"
    # the example of rosbag2's README (--qos-profile-overrides-path)
    f.write_text("/imu/data:\n  history: keep_all\n  reliability: reliable\n  durability: transient_local\n"
                 "  deadline:\n    sec: 2\n    nsec: 500\n/gps/fix:\n  depth: 3\n  reliability: best_effort\n")
    o = load_qos_overrides(f)
    assert (o["/imu/data"].history, o["/imu/data"].reliability, o["/imu/data"].durability) == \
        (H.KEEP_ALL, R.RELIABLE, D.TRANSIENT_LOCAL)
    assert o["/imu/data"].deadline.nanoseconds == 2_000_000_500
    assert (o["/gps/fix"].depth, o["/gps/fix"].reliability) == (3, R.BEST_EFFORT)
    f.write_text("/imu/data:\n  reliabilty: reliable\n")
    with pytest.raises(ValueError, match="keys must be among"):
        load_qos_overrides(f)
    f.write_text("/imu/data:\n  reliability: sometimes\n")
    with pytest.raises(ValueError, match="unknown value"):
        load_qos_overrides(f)


def _bag(path, n=50):
    from mwcv_msgs_py import codec
    with BagWriter(path, custom_data={"origin": "test"}) as w:
        w.add_topic(C.IMU.name, C.IMU.type)
        w.add_topic(C.GPS_FIX.name, C.GPS_FIX.type)
        for i in range(n):
            t = 5_000_000_000 + i * 100_000_000
            w.write(C.IMU.name, t, codec.imu_msg(codec.bag_types, t, "imu_link", (0, 0, 0.1), (0, 0, 9.8)))
            if i % 10 == 0:
                import numpy as np
                w.write(C.GPS_FIX.name, t, codec.navsatfix_msg(codec.bag_types, t, "gps_link", 43.0, -79.0, 100.0, np.eye(3), 2, 0, 1))


def _mwcv(*args):
    return subprocess.run([sys.executable, "-m", "mwcv_bringup.cli", *args], capture_output=True, text=True,
                          timeout=120)


def _mwcv_here(capsys, *args):
    """``mwcv ARGS`` through the entry point's ``main`` in this process, as ``_mwcv`` reports it
    (exit code, stdout, stderr): what ``python -m mwcv_bringup.cli`` runs, less the interpreter
    start (``sys.exit(main())``; an argparse error's SystemExit is its exit code)."""
    from mwcv_bringup.cli import main

    capsys.readouterr()
    try:
        rc = main(list(args))
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    out = capsys.readouterr()
    return subprocess.CompletedProcess(list(args), rc, out.out, out.err)


def test_bag_verbs_info_filter_recover_through_the_cli(tmp_path, capsys):
    """The first verb as a fresh ``python -m mwcv_bringup.cli`` process (the command a user
    types: its exit code and output), the others through the same ``main`` in this process:
    each fresh process cost ~0.7 CPU s of interpreter and imports (issue 18: seven of them were
    4.5 of the test's CPU s), and the verbs' exit codes and messages are main's either way."""
    src = tmp_path / "src"
    _bag(src)
    r = _mwcv("bag", "info", str(src))
    assert r.returncode == 0, r.stderr
    for want in ("Storage id:        mcap", "Bag size:", "/imu/data", "BEST_EFFORT", "origin: test", "Messages:          55"):
        assert want in r.stdout, (want, r.stdout)
    out = tmp_path / "cut"
    r = _mwcv_here(capsys, "bag", "filter", str(src), str(out), "--topics", "/imu/data", "--start", "1.0",
                   "--end", "2.0")
    assert r.returncode == 0, r.stderr
    got = [t for _tp, _ty, t, _m in read_messages(out)]
    assert got == [5_000_000_000 + i * 100_000_000 for i in range(10, 20)]  # [1 s, 2 s) of the bag
    assert {tp for tp, *_ in read_messages(out)} == {"/imu/data"}
    cd = bag_info(out)["custom_data"]
    assert cd["origin"] == "test" and json.loads(cd["mwcv_filter"])["topics"] == ["/imu/data"]
    assert _mwcv_here(capsys, "bag", "filter", str(src), str(tmp_path / "x"), "--topics",
                      "/nope").returncode == 1
    # a killed writer's bag: info says to recover, recover says what it kept
    mcap = next(src.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) - 200])
    r = _mwcv_here(capsys, "bag", "info", str(src))
    assert r.returncode == 1 and "mwcv bag recover" in r.stderr
    r = _mwcv_here(capsys, "bag", "recover", str(src))
    assert r.returncode == 0 and "recovered 55 messages" in r.stdout, r.stdout + r.stderr
    r = _mwcv_here(capsys, "bag", "recover", str(src))
    assert r.returncode == 0 and "nothing to recover" in r.stdout
