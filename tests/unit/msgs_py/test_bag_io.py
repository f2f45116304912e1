"""mwcv_msgs_py.bag: typestore with the custom types, MCAP writer/reader round trips, QoS in the
metadata, bag_info, and clear errors for missing/truncated/corrupt bags."""
from __future__ import annotations

import numpy as np
import pytest
import yaml

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import (BagError, BagWriter, bag_info, custom_data, msg_types,
                              read_messages, typestore)


def _value(typ, rng, depth=0):
    """A non-default value for a rosbags field type description."""
    kind, arg = typ[0], typ[1]
    # rosbags Nodetype: 1 BASE, 2 NAME, 3 ARRAY, 4 SEQUENCE
    if kind == 1:
        name = arg[0]
        if name == "string":
            return f"s{rng.integers(1000)}"
        if name == "bool":
            return bool(rng.integers(2))
        if name.startswith("float"):
            return float(np.float32(rng.normal() * 10))
        if name.startswith("uint") or name in ("byte", "char"):
            return int(rng.integers(1, 200))
        return int(rng.integers(-100, 100))
    if kind == 2:
        return _build(arg, rng, depth + 1)
    if kind in (3, 4):
        sub, n = arg
        count = n if kind == 3 else 2
        if sub[0] == 1 and sub[1][0] not in ("string", "bool"):
            dtype = {"float64": np.float64, "float32": np.float32, "uint8": np.uint8,
                     "uint16": np.uint16, "uint32": np.uint32, "int32": np.int32,
                     "int8": np.int8, "int16": np.int16, "int64": np.int64,
                     "uint64": np.uint64}[sub[1][0]]
            return np.array([_value(sub, rng, depth) for _ in range(count)], dtype=dtype)
        return [_value(sub, rng, depth) for _ in range(count)]
    raise AssertionError(f"unknown field type {typ}")


def _build(type_name, rng, depth=0):
    ts = typestore()
    consts, fields = ts.fielddefs[type_name]
    kw = {name: _value(t, rng, depth) for name, t in fields}
    return ts.types[type_name](**kw)


def _equal(a, b):
    if hasattr(a, "__msgtype__"):
        return all(_equal(getattr(a, f), getattr(b, f)) for f in a.__dataclass_fields__
                   if f != "__msgtype__")
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    if isinstance(a, list):
        return len(a) == len(b) and all(_equal(x, y) for x, y in zip(a, b))
    return a == b


def test_bag_typestore_has_every_custom_type():
    names = msg_types()
    assert "mwcv_msgs/msg/LocalizationStatus" in names and len(names) == 7
    ts = typestore()
    for n in names:
        assert n in ts.types


@pytest.mark.parametrize("type_name", msg_types())
def test_bag_round_trip_of_each_custom_type(tmp_path, type_name):
    rng = np.random.default_rng(0)
    msgs = [_build(type_name, rng) for _ in range(3)]
    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        w.add_topic("/x", type_name)
        for i, m in enumerate(msgs):
            w.write("/x", 1_000 + i, m)
    got = list(read_messages(bag))
    assert [g[2] for g in got] == [1000, 1001, 1002]
    assert all(g[0] == "/x" and g[1] == type_name for g in got)
    for m, g in zip(msgs, got):
        assert _equal(m, g[3])


def test_bag_sensor_topics_offer_the_sensor_data_qos(tmp_path):
    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        w.add_topic(C.IMU.name, C.IMU.type)
        w.add_topic(C.LOC_STATUS.name, C.LOC_STATUS.type)
        w.add_topic(C.OBSTACLES.name, C.OBSTACLES.type)
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["storage_identifier"] == "mcap" and meta["version"] == 9
    q = {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"][0]
         for t in meta["topics_with_message_count"]}
    assert (q[C.IMU.name]["reliability"], q[C.IMU.name]["depth"],
            q[C.IMU.name]["durability"], q[C.IMU.name]["history"]) == (
        "best_effort", 5, "volatile", "keep_last")
    assert q[C.LOC_STATUS.name]["reliability"] == "reliable"
    assert q[C.OBSTACLES.name]["durability"] == "transient_local"


def test_bag_info_and_custom_data(tmp_path):
    bag = tmp_path / "b"
    ts = typestore()
    with BagWriter(bag, custom_data={"origin": "test"}) as w:
        w.add_topic(C.CLOCK.name, C.CLOCK.type)
        Clock, Time = ts.types["rosgraph_msgs/msg/Clock"], ts.types["builtin_interfaces/msg/Time"]
        for i in range(11):
            w.write(C.CLOCK.name, 5_000_000_000 + i * 100_000_000,
                    Clock(clock=Time(sec=5, nanosec=i)))
        w.set_custom_data("late", {"a": 1})
    info = bag_info(bag)
    assert info["duration_s"] == pytest.approx(1.0)
    assert info["start_ns"] == 5_000_000_000 and info["end_ns"] == 6_000_000_000
    t = info["topics"][C.CLOCK.name]
    assert t["count"] == 11 and t["rate_hz"] == pytest.approx(10.0) and t["type"] == C.CLOCK.type
    assert custom_data(bag) == {"origin": "test", "late": '{"a": 1}'}


def test_bag_writer_refuses_an_existing_path(tmp_path):
    (tmp_path / "b").mkdir()
    with pytest.raises(FileExistsError, match="already exists"):
        BagWriter(tmp_path / "b")


def test_bag_missing_truncated_and_corrupt_give_clear_errors(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        bag_info(tmp_path / "nope")
    bag = tmp_path / "b"
    from mwcv_msgs_py import codec

    with BagWriter(bag) as w:
        w.add_topic(C.IMU.name, C.IMU.type)
        for i in range(2000):
            w.write(C.IMU.name, i * 10_000_000, codec.imu_msg(codec.bag_types, i * 10_000_000, "imu_link",
                                                          (0, 0, 0.1), (0, 0, 9.8)))
    assert bag_info(bag)["message_count"] == 2000
    mcap = next(bag.glob("*.mcap"))
    data = mcap.read_bytes()
    mcap.write_bytes(data[: len(data) // 2])  # truncated, e.g. a recorder that was killed
    with pytest.raises(BagError, match="truncated or corrupt"):
        bag_info(bag)
    with pytest.raises(BagError, match="truncated or corrupt"):
        list(read_messages(bag))
    mcap.write_bytes(b"\x00" * 64 + data[64:])  # corrupt magic
    with pytest.raises(BagError, match="truncated or corrupt"):
        bag_info(bag)


def test_bag_is_readable_by_the_mcap_library(tmp_path):
    """An independent reader (mcap + mcap-ros2-support) decodes what we wrote."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from mwcv_msgs_py import codec

    bag = tmp_path / "b"
    with BagWriter(bag) as w:
        w.add_topic(C.GPS_FIX.name, C.GPS_FIX.type)
        w.write(C.GPS_FIX.name, 7, codec.navsatfix_msg(codec.bag_types, 7, "gps_link", 43.9, -78.9, 100.5,
                                                   np.diag([1.0, 2.0, 3.0]), 3, 0, 1))
    with open(next(bag.glob("*.mcap")), "rb") as f:
        r = make_reader(f, decoder_factories=[DecoderFactory()])
        (schema, channel, message, decoded), = list(r.iter_decoded_messages())
    assert channel.topic == C.GPS_FIX.name and message.log_time == 7
    assert decoded.latitude == 43.9 and decoded.altitude == 100.5
    assert list(decoded.position_covariance)[4] == 2.0
