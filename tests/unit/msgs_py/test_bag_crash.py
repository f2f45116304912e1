"""Crash safety of the bag writer (issue 20): a bag cut anywhere (a writer killed mid-write,
a power cut) loses at most the chunk that was cut, once `recover_bag` has rewritten it;
readers refuse an unrecovered bag and name the fix; splitting and sqlite3 storage in bag_info.

The expected content is computed independently of the writer and of the recovery: the
messages written are remembered by the test, and the chunk layout of the finished file is
read from its summary with the mcap library's seeking reader."""
from __future__ import annotations

import shutil

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import (BagError, BagWriter, bag_info, custom_data, read_messages, read_unfinished,
                              recover_bag, unfinished_files)

TOPICS = [(C.IMU.name, C.IMU.type), (C.GPS_FIX.name, C.GPS_FIX.type), ("/some/other", "std_msgs/msg/String")]


def _msg(topic, i):
    from mwcv_msgs_py import codec
    from mwcv_msgs_py.bag import typestore
    t = i * 10_000_000
    if topic == C.IMU.name:
        return codec.imu_msg(codec.bag_types, t, "imu_link", (0.01 * i, 0, 0.1), (0, 0, 9.8))
    if topic == C.GPS_FIX.name:
        import numpy as np
        return codec.navsatfix_msg(codec.bag_types, t, "gps_link", 43.0 + i * 1e-7, -79.0, 100.0 + i, np.eye(3), 2, 0, 1)
    return typestore().types["std_msgs/msg/String"](data=f"message {i} " + "x" * (i % 37))


def _write_bag(path, plan):
    """plan: list of (topic index, flush after it?) -> [(topic, t_ns, cdr)] written."""
    from mwcv_msgs_py.bag import typestore
    written = []
    with BagWriter(path, flush_period_s=3600.0, custom_data={"who": "test"}, fsync=False) as w:
        for name, typ in TOPICS:
            w.add_topic(name, typ)
        for i, (k, flush) in enumerate(plan):
            name, typ = TOPICS[k]
            data = typestore().serialize_cdr(_msg(name, i), typ)
            w.write_raw(name, 1_000_000_000 + i * 10_000_000, data)
            written.append((name, 1_000_000_000 + i * 10_000_000, bytes(data)))
            if flush:
                w.flush()
    return written


def _chunks(mcap_path):
    """(end offset, [log_time...]) per chunk, from the finished file's summary (mcap library)."""
    from mcap.reader import make_reader
    with open(mcap_path, "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        out = []
        for ci in summ.chunk_indexes:
            end = ci.chunk_start_offset + ci.chunk_length
            out.append((end, ci.message_start_time, ci.message_end_time))
        return out


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(plan=st.lists(st.tuples(st.integers(0, 2), st.booleans()), min_size=1, max_size=120),
       cut=st.floats(0.0, 1.0, exclude_max=True))
def test_a_bag_cut_anywhere_loses_at_most_the_cut_chunk(tmp_path, plan, cut):
    bag = tmp_path / "b"
    shutil.rmtree(bag, ignore_errors=True)
    written = _write_bag(bag, plan)
    mcap = next(bag.glob("*.mcap"))
    chunks = _chunks(mcap)
    data = mcap.read_bytes()
    offset = int(cut * len(data))
    mcap.write_bytes(data[:offset])
    assert unfinished_files(bag) == [mcap]
    with pytest.raises(BagError, match="mwcv bag recover"):
        list(read_messages(bag))
    # whole chunks before the cut are kept; a message is in a chunk by its (unique) time
    kept_t = [(t0, t1) for end, t0, t1 in chunks if end <= offset]
    expect = [m for m in written if any(t0 <= m[1] <= t1 for t0, t1 in kept_t)]
    if offset >= len(data) - 8 - 1 and chunks:  # only the footer/magic was cut: everything
        expect = written
    # the live reader sees the same, before any recovery, and changes nothing
    types = dict(TOPICS)
    assert list(read_unfinished(bag)) == [(n, types[n], t, raw) for n, t, raw in expect]
    assert mcap.read_bytes() == data[:offset]
    rep = recover_bag(bag, fsync=False)
    got = [(topic, t, bytes(raw)) for topic, t, raw in _raw(bag)]
    assert got == expect
    assert rep["message_count"] == len(expect)
    assert unfinished_files(bag) == []
    assert custom_data(bag) == {"who": "test"}


def _raw(bag):
    from mwcv_msgs_py.bag import _open_reader
    r = _open_reader(bag)
    try:
        yield from ((c.topic, t, raw) for c, t, raw in r.messages())
    finally:
        r.close()


def test_read_unfinished_reads_a_bag_being_written_and_a_finished_one(tmp_path):
    """While the writer is open: the flushed chunks (nothing of the unflushed tail, no error);
    filtered by topic; once finished: every message, as read_messages gives them."""
    from mwcv_msgs_py.bag import typestore
    bag = tmp_path / "b"
    w = BagWriter(bag, flush_period_s=3600.0, fsync=False)
    w.__enter__()
    for name, typ in TOPICS[:2]:
        w.add_topic(name, typ)
    raws = {n: bytes(typestore().serialize_cdr(_msg(n, 1), t)) for n, t in TOPICS[:2]}
    for i in range(6):
        w.write_raw(TOPICS[i % 2][0], i, raws[TOPICS[i % 2][0]])
    w.flush()
    w.write_raw(C.IMU.name, 6, raws[C.IMU.name])  # not flushed: not on disk as a chunk
    assert not (bag / "metadata.yaml").exists() or unfinished_files(bag)
    assert [t for *_, t, _r in read_unfinished(bag)] == [0, 1, 2, 3, 4, 5]
    assert [(n, ty, t) for n, ty, t, _r in read_unfinished(bag, [C.GPS_FIX.name])] == \
        [(C.GPS_FIX.name, C.GPS_FIX.type, t) for t in (1, 3, 5)]
    w.close()
    assert list(read_unfinished(bag)) == [(n, ty, t, bytes(r)) for n, ty, t, r in read_messages(bag, decode=False)]
    assert len(list(read_unfinished(bag))) == 7
    with pytest.raises(BagError, match="does not exist"):
        list(read_unfinished(tmp_path / "nope"))


def test_a_finished_bag_is_not_touched_by_recover(tmp_path):
    bag = tmp_path / "b"
    _write_bag(bag, [(0, False)] * 10)
    before = {f.name: f.read_bytes() for f in bag.iterdir()}
    with pytest.raises(BagError, match="mwcv bag recover"):  # a bag without its metadata.yaml
        moved = bag / "metadata.yaml"
        moved.rename(tmp_path / "m.yaml")
        bag_info(bag)
    (tmp_path / "m.yaml").rename(bag / "metadata.yaml")
    rep = recover_bag(bag)
    assert not rep["changed"] and rep["message_count"] == 10
    assert {f.name: f.read_bytes() for f in bag.iterdir()} == before


def test_unflushed_messages_are_on_disk_after_the_flush_period(tmp_path):
    """A writer that is never closed (killed) still leaves what it wrote a period ago."""
    import time
    from mwcv_msgs_py.bag import typestore
    bag = tmp_path / "b"
    w = BagWriter(bag, flush_period_s=0.05)
    w.__enter__()
    w.add_topic(C.IMU.name, C.IMU.type)
    data = typestore().serialize_cdr(_msg(C.IMU.name, 1), C.IMU.type)
    for i in range(5):
        w.write_raw(C.IMU.name, i, data)
    time.sleep(0.06)
    w.write_raw(C.IMU.name, 5, data)  # the write after the period writes the chunk (all 6)
    copy = tmp_path / "copy"
    shutil.copytree(bag, copy)  # what a crash right now would leave
    recover_bag(copy)
    assert [t for _, t, _ in _raw(copy)] == [0, 1, 2, 3, 4, 5]


def test_split_by_duration_and_size_gives_several_files_one_bag(tmp_path):
    from mwcv_msgs_py.bag import typestore
    data = typestore().serialize_cdr(_msg(C.IMU.name, 1), C.IMU.type)
    bag = tmp_path / "d"
    with BagWriter(bag, max_bag_duration_s=1.0) as w:
        w.add_topic(C.IMU.name, C.IMU.type)
        for i in range(35):  # 0 .. 3.4 s: four files of <= 1 s
            w.write_raw(C.IMU.name, i * 100_000_000, data)
    files = sorted(p.name for p in bag.glob("*.mcap"))
    assert files == [f"d_{i}.mcap" for i in range(4)]
    info = bag_info(bag)
    assert info["message_count"] == 35 and info["files"] == files
    assert [t for _, t, _ in _raw(bag)] == [i * 100_000_000 for i in range(35)]
    bag = tmp_path / "s"
    with BagWriter(bag, max_bag_size_bytes=4000, flush_period_s=0.0, fsync=False) as w:
        w.add_topic(C.IMU.name, C.IMU.type)
        for i in range(100):
            w.write_raw(C.IMU.name, i, data)
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) > 2 and bag_info(bag)["message_count"] == 100
    from mcap.reader import make_reader
    for f in files[:-1]:  # each file but the last was closed at the first chunk past the limit
        with open(f, "rb") as fh:
            last = make_reader(fh).get_summary().chunk_indexes[-1]
        assert last.chunk_start_offset < 4000 <= (last.chunk_start_offset + last.chunk_length
                                                  + last.message_index_length)


def test_a_killed_split_bag_recovers_every_file(tmp_path):
    from mwcv_msgs_py.bag import typestore
    data = typestore().serialize_cdr(_msg(C.IMU.name, 1), C.IMU.type)
    bag = tmp_path / "k"
    w = BagWriter(bag, max_bag_duration_s=1.0, flush_period_s=0.0, fsync=False)
    w.__enter__()
    w.add_topic(C.IMU.name, C.IMU.type)
    for i in range(25):
        w.write_raw(C.IMU.name, i * 100_000_000, data)
    # killed here: files 0 and 1 are finished, file 2 holds 5 flushed messages
    rep = recover_bag(bag)
    assert rep["message_count"] == 25
    assert [t for _, t, _ in _raw(bag)] == [i * 100_000_000 for i in range(25)]


def test_bag_info_reports_sqlite3_storage(tmp_path):
    from rosbags.rosbag2 import StoragePlugin, Writer
    from mwcv_msgs_py.bag import typestore
    bag = tmp_path / "q"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as w:
        c = w.add_connection(C.IMU.name, C.IMU.type, typestore=typestore())
        w.write(c, 5, typestore().serialize_cdr(_msg(C.IMU.name, 1), C.IMU.type))
    info = bag_info(bag)
    assert info["storage"] == "sqlite3" and info["message_count"] == 1
    assert info["size_bytes"] == sum(p.stat().st_size for p in bag.glob("*.db3")) > 0
