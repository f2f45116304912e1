"""The project's rosbag2 I/O (pure Python, no rclpy): the ``mcap`` library writes, rosbags reads.

* :func:`typestore` - ROS 2 Jazzy types plus every ``mwcv_msgs/msg/*`` type, parsed from the
  ``.msg`` files of this package (so bags can be written before the interfaces are generated).
* :class:`BagWriter` - writes a new rosbag2 bag (metadata version 9, MCAP storage, files
  ``<bag>_<i>.mcap`` split by duration/size) that survives a killed writer: chunks reach the
  disk at least every ``flush_period_s``, ``metadata.yaml`` is written early and at the end;
  refuses an existing path. Topics are registered with the offered QoS of their contract class
  (sensor topics get the sensor-data profile) or the QoS the publishers offered; messages are
  written decoded (:meth:`BagWriter.write`) or as CDR bytes (:meth:`BagWriter.write_raw`).
* :func:`read_messages` - ``(topic, type, t_ns, msg)`` in receive-time order via
  ``rosbags.highlevel.AnyReader`` (custom types are taken from the bag itself).
* :func:`bag_info` - storage, files, size, duration, start/end, custom_data and per-topic type,
  count, rate, QoS and type hash; raises :class:`BagError` with a clear message for a missing,
  truncated or corrupt bag, naming ``mwcv bag recover`` for one whose writer died.
* :func:`recover_bag` - makes such a bag whole in place (the mcap library's sequential reader);
  :func:`filter_bag` / :func:`copy_bag` - topics and a time window into a new bag.

Example::

    with BagWriter("out_bag") as w:
        w.add_topic(contract.IMU.name, contract.IMU.type, qos=contract.IMU.qos)
        w.write(contract.IMU.name, t_ns, imu_msg)   # imu_msg from typestore().types[...]
"""
from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path
from typing import Any, Iterator, Sequence

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import Stores, get_typestore, get_types_from_msg

from .contract import BY_NAME, QosClass

MSG_DIR = Path(__file__).resolve().parent / "interfaces" / "mwcv_msgs" / "msg"
PACKAGE = "mwcv_msgs"


class BagError(RuntimeError):
    """A bag could not be opened or read (missing, truncated, corrupt) or written."""


@lru_cache(maxsize=1)
def typestore():
    """Stores.ROS2_JAZZY with all mwcv_msgs types registered ('mwcv_msgs/msg/<Name>')."""
    ts = get_typestore(Stores.ROS2_JAZZY)
    types: dict = {}
    for path in sorted(MSG_DIR.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{PACKAGE}/msg/{path.stem}"))
    ts.register(types)
    return ts


def msg_types() -> list[str]:
    """Names of the mwcv_msgs types defined by the .msg files."""
    return [f"{PACKAGE}/msg/{p.stem}" for p in sorted(MSG_DIR.glob("*.msg"))]


_INFINITE = QosTime(9223372036, 854775807)  # rosbag2 Jazzy's spelling of "infinite/unset"


def qos_profile(qos: QosClass | str | None) -> Qos:
    """Offered QoS written into the bag metadata for a contract QoS class.

    SENSOR -> the sensor-data profile (BEST_EFFORT, KEEP_LAST 5, VOLATILE), RELIABLE ->
    RELIABLE KEEP_LAST 10 VOLATILE, LATCHED -> RELIABLE KEEP_LAST 1 TRANSIENT_LOCAL,
    CLOCK -> BEST_EFFORT KEEP_LAST 1, TF -> RELIABLE KEEP_LAST 100 VOLATILE.
    """
    cls = QosClass(qos) if qos is not None else QosClass.RELIABLE
    rel, depth, dur = {
        QosClass.SENSOR: (QosReliability.BEST_EFFORT, 5, QosDurability.VOLATILE),
        QosClass.RELIABLE: (QosReliability.RELIABLE, 10, QosDurability.VOLATILE),
        QosClass.LATCHED: (QosReliability.RELIABLE, 1, QosDurability.TRANSIENT_LOCAL),
        QosClass.CLOCK: (QosReliability.BEST_EFFORT, 1, QosDurability.VOLATILE),
        QosClass.TF: (QosReliability.RELIABLE, 100, QosDurability.VOLATILE),
    }[cls]
    return Qos(QosHistory.KEEP_LAST, depth, rel, dur, _INFINITE, _INFINITE,
               QosLiveliness.AUTOMATIC, _INFINITE, False)


MCAP_MAGIC = b"\x89MCAP0\r\n"
FLUSH_PERIOD_S = 1.0  # a chunk reaches the disk at least this often (crash safety, issue 20)


def dump_qos(profiles: Sequence[Qos]) -> list[dict]:
    """rosbag2 v9 (Jazzy) YAML form of offered QoS profiles (rosbags' own dumper)."""
    from rosbags.rosbag2.metadata import dump_qos_v9
    return dump_qos_v9(list(profiles))


def _yaml_text(obj) -> str:
    """Block-style YAML (PyYAML's libyaml emitter when present: metadata is rewritten often)."""
    import yaml
    return yaml.dump(obj, Dumper=getattr(yaml, "CSafeDumper", yaml.SafeDumper), default_flow_style=False)


def _yaml_load(text: str):
    import yaml
    return yaml.load(text, Loader=getattr(yaml, "CSafeLoader", yaml.SafeLoader))


def _write_atomic(path: Path, text: str, fsync: bool) -> None:
    """Write ``path`` through a temporary file and a rename, so a crash leaves the old or the new
    file, never half of one."""
    import os

    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf8") as f:
        f.write(text)
        if fsync:
            f.flush()
            os.fsync(f.fileno())
    tmp.replace(path)


class _Topic:
    __slots__ = ("name", "type", "msgdef", "encoding", "rihs01", "qos", "count")

    def __init__(self, name, type_, msgdef, encoding, rihs01, qos) -> None:
        self.name, self.type, self.msgdef, self.encoding = name, type_, msgdef, encoding
        self.rihs01, self.qos, self.count = rihs01, list(qos), 0


class _StorageFile:
    """One ``.mcap`` file of a bag, written by the ``mcap`` library's Writer (chunked, zstd,
    CRCs, indexed), schemas and channels inside the chunks, as rosbag2's MCAP plugin lays out."""

    def __init__(self, path: Path) -> None:
        from mcap.writer import CompressionType, Writer

        from importlib.metadata import version
        self.path = path
        self.stream = open(path, "xb")
        self.mcap = Writer(self.stream, compression=CompressionType.ZSTD)
        self.mcap.start(profile="ros2", library=f"mwcv_msgs_py.bag (mcap {version('mcap')})")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.start_ns: int | None = None
        self.end_ns = 0
        self.count = 0

    def channel(self, t: _Topic) -> int:
        cid = self.channels.get(t.name)
        if cid is None:
            sid = self.schemas.get(t.type)
            if sid is None:
                sid = self.schemas[t.type] = self.mcap.register_schema(
                    t.type, t.encoding, t.msgdef.encode())
            cid = self.channels[t.name] = self.mcap.register_channel(
                t.name, "cdr", sid, {"offered_qos_profiles": _yaml_text(dump_qos(t.qos)).strip(),
                                     "topic_type_hash": t.rihs01})
        return cid

    def write(self, t: _Topic, stamp_ns: int, data) -> None:
        self.mcap.add_message(self.channel(t), log_time=stamp_ns, publish_time=stamp_ns,
                              data=bytes(data))
        self.start_ns = stamp_ns if self.start_ns is None else min(self.start_ns, stamp_ns)
        self.end_ns = max(self.end_ns, stamp_ns)
        self.count += 1

    def flush(self, fsync: bool) -> None:
        import os
        self.mcap.flush()  # finishes the chunk in progress and writes it with its message index
        if fsync:
            os.fsync(self.stream.fileno())

    def size(self) -> int:
        return self.stream.tell()

    def close(self, serialized_metadata: str, fsync: bool) -> None:
        import os
        self.mcap.add_metadata("rosbag2", {"serialized_metadata": serialized_metadata})
        self.mcap.finish()
        self.stream.flush()
        if fsync:
            os.fsync(self.stream.fileno())
        self.stream.close()


class BagWriter:
    """Context manager writing a new rosbag2 bag directory (metadata version 9, MCAP storage)
    that survives a crash of the writing process.

    Storage is written with the ``mcap`` library (rosbags' own MCAP writer keeps up to 1 MiB in
    memory and writes the index only at close, so a killed recorder left an empty file). Each
    chunk is finished, written and fsync'ed at least every ``flush_period_s`` (on the next
    :meth:`write`, or by the owner calling :meth:`flush` from a timer when no message comes);
    schemas and channels travel inside the chunks, so a SIGKILL leaves every completed chunk
    readable. ``metadata.yaml`` is written when the bag is opened, rewritten (atomically) when a
    topic or a file is added, and with the final counts at close. A bag whose writer died is
    made whole by :func:`recover_bag` (``mwcv bag recover``); readers refuse it until then.

    Parameters
    ----------
    path : str or Path
        Bag directory to create; an existing path is refused (``FileExistsError``). Files are
        named ``<bag>_<i>.mcap`` as rosbag2 names them.
    custom_data : dict[str, str], optional
        Written into ``metadata.yaml``'s ``custom_data`` (e.g. the importer's provenance).
    flush_period_s : float
        Longest time a received message stays in memory (0: flush after every message).
    max_bag_duration_s, max_bag_size_bytes : float, int
        Split into a new storage file when the current one spans this much receive time or
        holds this many bytes (0: never), like ``ros2 bag record --max-bag-duration/-size``.
    fsync : bool
        fsync each flushed chunk (survives a power cut, not only a killed process).
    """

    def __init__(self, path: str | Path, custom_data: dict[str, str] | None = None, *,
                 flush_period_s: float = FLUSH_PERIOD_S, max_bag_duration_s: float = 0.0,
                 max_bag_size_bytes: int = 0, fsync: bool = True) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag path {self.path} already exists; choose a new one "
                                  "(rosbag2 never overwrites)")
        self._topics: dict[str, _Topic] = {}
        self._custom = dict(custom_data or {})
        self._files: list[dict] = []  # closed files: path, start, duration, count
        self._file: _StorageFile | None = None
        self._open = False
        self.flush_period_ns = int(flush_period_s * 1e9)
        self.max_duration_ns = int(max_bag_duration_s * 1e9)
        self.max_size = int(max_bag_size_bytes)
        self.fsync = fsync
        self._last_flush = 0
        self.counts: dict[str, int] = {}

    # -- lifecycle ---------------------------------------------------------------------------
    def __enter__(self) -> "BagWriter":
        import time
        self.path.mkdir(parents=True, exist_ok=False)
        self._open = True
        self._new_file()
        self._last_flush = time.monotonic_ns()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close()

    def close(self) -> None:
        """Finish the storage file (index, summary) and write the final metadata.yaml."""
        if not self._open:
            return
        self._close_file()
        self._write_metadata()
        self._open = False

    def _new_file(self) -> None:
        self._file = _StorageFile(self.path / f"{self.path.name}_{len(self._files)}.mcap")
        for t in self._topics.values():  # every file is readable alone, as rosbag2 splits
            self._file.channel(t)
        self._write_metadata()

    def _close_file(self) -> None:
        f = self._file
        entry = self._file_entry(f)
        f.close(_yaml_text(self._metadata([*self._files, entry])).strip(), self.fsync)
        self._files.append(entry)
        self._file = None

    @staticmethod
    def _file_entry(f: _StorageFile) -> dict:
        start = f.start_ns or 0
        return {"path": f.path.name, "starting_time": {"nanoseconds_since_epoch": start},
                "duration": {"nanoseconds": max(0, f.end_ns - start)}, "message_count": f.count}

    def _metadata(self, files: list[dict]) -> dict:
        starts = [f["starting_time"]["nanoseconds_since_epoch"] for f in files if f["message_count"]]
        ends = [f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"]
                for f in files if f["message_count"]]
        start = min(starts) if starts else 0
        return {
            "version": 9, "storage_identifier": "mcap",
            "relative_file_paths": [f["path"] for f in files],
            "duration": {"nanoseconds": (max(ends) - start) if ends else 0},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in files),
            "topics_with_message_count": [
                {"topic_metadata": {"name": t.name, "type": t.type, "serialization_format": "cdr",
                                    "offered_qos_profiles": dump_qos(t.qos),
                                    "type_description_hash": t.rihs01},
                 "message_count": t.count} for t in self._topics.values()],
            "compression_format": "", "compression_mode": "",
            "files": files, "custom_data": dict(self._custom) or None, "ros_distro": "jazzy",
        }

    def _write_metadata(self) -> None:
        files = self._files + ([self._file_entry(self._file)] if self._file is not None else [])
        _write_atomic(self.path / "metadata.yaml",
                      _yaml_text({"rosbag2_bagfile_information": self._metadata(files)}), self.fsync)

    # -- topics and messages -----------------------------------------------------------------
    def set_custom_data(self, key: str, value: str | dict | list) -> None:
        """Store a string (dicts/lists as JSON) in the metadata's custom_data (before close)."""
        if not isinstance(value, str):
            value = json.dumps(value)
        self._custom[key] = value
        if self._open:
            self._write_metadata()

    def add_topic(self, name: str, type_name: str, qos: QosClass | str | None = None, *,
                  offered_qos: Sequence[Qos] | None = None, msgdef: str | None = None,
                  rihs01: str | None = None) -> None:
        """Register a topic.

        ``offered_qos`` (what the publishers offered, as recorded by ``ros2 bag record``) wins;
        else ``qos`` (a contract class; defaults to the contract's class for contract topics).
        ``msgdef``/``rihs01`` (the definition and type hash, e.g. copied from another bag)
        default to what the typestore computes.
        """
        if not self._open:
            raise BagError("BagWriter: add_topic() outside the 'with' block")
        if name in self._topics:
            if self._topics[name].type != type_name:
                raise BagError(f"topic {name} already registered with type {self._topics[name].type}")
            return
        if offered_qos is None:
            if qos is None and name in BY_NAME:
                qos = BY_NAME[name].qos
            offered_qos = [qos_profile(qos)]
        if msgdef is None or rihs01 is None:
            ts = typestore()
            msgdef, _ = ts.generate_msgdef(type_name, ros_version=2)
            rihs01 = ts.hash_rihs01(type_name)
        encoding = "ros2idl" if msgdef.startswith("=" * 80 + "\nIDL: ") else "ros2msg"
        t = self._topics[name] = _Topic(name, type_name, msgdef, encoding, rihs01, offered_qos)
        self.counts[name] = 0
        self._file.channel(t)
        self._write_metadata()

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (a rosbags typestore message object) and write it."""
        data = typestore().serialize_cdr(msg, self._topic(topic).type)
        self.write_raw(topic, stamp_ns, data)

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write already serialized CDR bytes (e.g. from an rclpy raw subscription)."""
        import time
        t = self._topic(topic)
        stamp_ns = int(stamp_ns)
        f = self._file
        if f.count and ((self.max_duration_ns and stamp_ns - f.start_ns >= self.max_duration_ns)
                        or (self.max_size and f.size() >= self.max_size)):
            self._close_file()
            self._new_file()
        self._file.write(t, stamp_ns, data)
        t.count += 1
        self.counts[topic] += 1
        if time.monotonic_ns() - self._last_flush >= self.flush_period_ns:
            self.flush()

    def flush(self) -> None:
        """Write the chunk in progress to the disk now (call it from a timer at least every
        ``flush_period_s`` when messages may stop)."""
        import time
        if self._file is not None:
            self._file.flush(self.fsync)
        self._last_flush = time.monotonic_ns()

    def _topic(self, topic: str) -> _Topic:
        if not self._open:
            raise BagError("BagWriter: write outside the 'with' block")
        t = self._topics.get(topic)
        if t is None:
            raise BagError(f"topic {topic} not registered: call add_topic() first")
        return t


def _metadata_info(path: Path) -> dict:
    try:
        return _yaml_load((path / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    except Exception as exc:
        raise BagError(f"bag {path}: metadata.yaml unreadable: {exc}") from exc


def storage_files(path: str | Path) -> list[Path]:
    """The bag's storage files: those metadata.yaml lists plus any ``*.mcap`` next to them
    (a recorder killed right after a split has not listed its newest file yet)."""
    p = Path(path)
    listed = []
    if (p / "metadata.yaml").exists():
        try:
            listed = [p / f for f in _metadata_info(p).get("relative_file_paths") or []]
        except BagError:
            listed = []
    extra = sorted(f for f in p.glob("*.mcap") if f not in listed)
    return [f for f in listed if f.exists()] + extra


def unfinished_files(path: str | Path) -> list[Path]:
    """MCAP files of the bag that do not end with the MCAP magic (their writer died)."""
    out = []
    for f in storage_files(path):
        if f.suffix != ".mcap":
            continue
        with open(f, "rb") as fh:
            size = fh.seek(0, 2)
            fh.seek(max(0, size - len(MCAP_MAGIC)))
            if size < 2 * len(MCAP_MAGIC) or fh.read() != MCAP_MAGIC:
                out.append(f)
    return out


def _open_reader(path: str | Path):
    from rosbags.highlevel import AnyReader

    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {p} does not exist")
    if p.is_dir() and (unfinished_files(p) or (not (p / "metadata.yaml").exists()
                                               and list(p.glob("*.mcap")))):
        raise BagError(f"bag {p} is truncated or corrupt: it was not finalised (its recorder was "
                       f"killed?); run `mwcv bag recover {p}` to keep every complete chunk")
    try:
        reader = AnyReader([p], default_typestore=typestore())
        reader.open()
    except Exception as exc:  # rosbags raises ReaderError/AnyReaderError, struct errors, ...
        raise BagError(f"bag {p} cannot be opened (truncated or corrupt?): "
                       f"{type(exc).__name__}: {exc}") from exc
    return reader


def _iter_mcap_records(f: Path, stop: list):
    """Schema, Channel and Message records of a (possibly truncated) MCAP file, in file order,
    as the ``mcap`` library's sequential StreamReader reads them (the way ``mcap recover``
    reads): it stops at the first truncated or corrupt record (a chunk counts only once it is
    whole and its CRC matches) and appends that error to ``stop``."""
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader

    with open(f, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True)
        good = 0
        try:
            for r in reader.records:
                # the reader's byte count (a private field) is the end of the last whole record
                good = getattr(reader._stream, "count", good)
                if isinstance(r, (Schema, Channel, Message)):
                    yield r
        except Exception as exc:  # EndOfFile, CRCValidationError, InvalidMagic, struct.error...
            stop.append((exc, good, f.stat().st_size))


def read_unfinished(path: str | Path, topics: Sequence[str] | None = None
                    ) -> Iterator[tuple[str, str, int, bytes]]:
    """Yield ``(topic, type, t_ns, cdr_bytes)`` of every complete chunk of a bag whose writer is
    still writing it, or was killed (no footer, no ``metadata.yaml`` yet): what
    :func:`recover_bag` would keep, read only (nothing is written or renamed). A finished bag
    reads whole. Files in :func:`storage_files` order, messages in file order (the recorder's
    write order, not sorted by time).

    Each file is read sequentially with the ``mcap`` library's StreamReader (CRCs checked) up to
    its first incomplete or corrupt record, which ends that file silently: a bag being written
    always has an incomplete tail. For a finished bag that must be whole, use
    :func:`read_messages` (it raises on damage). The recorder flushes a chunk every
    ``flush_period_s`` (0.5 s), so a live bag lags its recorder by at most that.
    """
    from mcap.records import Channel, Message, Schema

    p = Path(path)
    if not p.is_dir():
        raise BagError(f"bag {p} does not exist (a rosbag2 bag is a directory)")
    want = None if topics is None else set(topics)
    for f in storage_files(p):
        if f.suffix != ".mcap":
            continue
        schemas: dict[int, str] = {}
        chans: dict[int, tuple[str, str]] = {}
        for r in _iter_mcap_records(f, []):
            if isinstance(r, Schema):
                schemas[r.id] = r.name
            elif isinstance(r, Channel):
                chans[r.id] = (r.topic, schemas.get(r.schema_id, ""))
            elif isinstance(r, Message):
                c = chans.get(r.channel_id)
                if c is not None and (want is None or c[0] in want):
                    yield c[0], c[1], r.log_time, r.data


def recover_bag(path: str | Path, fsync: bool = True) -> dict:
    """Rewrite a bag whose writer died into a complete, indexed one, in place.

    Each MCAP file is read with the ``mcap`` library's sequential StreamReader (CRCs checked)
    up to its first incomplete or corrupt record; everything read (every complete chunk) is
    written into a new file with the same schemas, channels (QoS and type hash kept) and
    messages, which replaces the old one; then ``metadata.yaml`` is rebuilt from the files'
    contents (custom_data kept). A finished bag is left untouched.

    Returns ``{"path", "files": [{"path", "messages", "dropped_bytes", "stopped_by", "written_as"}],
    "message_count", "topics": {name: count}, "changed"}``.
    """
    from mcap.records import Channel, Message, Schema
    from rosbags.rosbag2.metadata import parse_qos

    p = Path(path)
    if not p.is_dir():
        raise BagError(f"bag {p} does not exist (a rosbag2 bag is a directory)")
    files = storage_files(p)
    if not files:
        raise BagError(f"bag {p} has no .mcap storage file (sqlite3 bags are not recovered)")
    broken = set(unfinished_files(p))
    custom = {}
    if (p / "metadata.yaml").exists():
        try:
            custom = dict(_metadata_info(p).get("custom_data") or {})
        except BagError:
            pass
    report = {"path": str(p), "files": [], "message_count": 0, "topics": {},
              "changed": bool(broken) or not (p / "metadata.yaml").exists()}
    if not report["changed"]:
        info = bag_info(p, verify=False)
        report.update(message_count=info["message_count"],
                      topics={k: v["count"] for k, v in info["topics"].items()})
        return report
    tmpdir = p / ".recover"
    if tmpdir.exists():
        import shutil
        shutil.rmtree(tmpdir)
    w = BagWriter(tmpdir / p.name, custom_data=custom, fsync=fsync)
    w.__enter__()
    try:
        for i, f in enumerate(files):
            if i:
                w._close_file()
                w._new_file()
            stop: list = []
            schemas: dict[int, Schema] = {}
            chans: dict[int, Channel] = {}
            n = 0
            for r in _iter_mcap_records(f, stop):
                if isinstance(r, Schema):
                    schemas[r.id] = r
                elif isinstance(r, Channel):
                    chans[r.id] = r
                    sch = schemas.get(r.schema_id)
                    if sch is None:
                        continue
                    qos = parse_qos(r.metadata.get("offered_qos_profiles", "") or [])
                    w.add_topic(r.topic, sch.name, offered_qos=qos,
                                msgdef=sch.data.decode(), rihs01=r.metadata.get("topic_type_hash")
                                or typestore().hash_rihs01(sch.name))
                elif isinstance(r, Message):
                    c = chans.get(r.channel_id)
                    if c is None or c.topic not in w._topics:
                        continue
                    w._file.write(w._topics[c.topic], r.log_time, r.data)
                    w._topics[c.topic].count += 1
                    w.counts[c.topic] += 1
                    n += 1
            err, good, size = stop[0] if stop else (None, f.stat().st_size, f.stat().st_size)
            report["files"].append({
                "path": f.name, "messages": n, "dropped_bytes": size - good, "stopped_by": None if err is None else
                (f"{type(err).__name__}: {err}" if str(err) else type(err).__name__)})
        w.close()
    except BaseException:
        import shutil
        shutil.rmtree(tmpdir, ignore_errors=True)
        raise
    # swap in: new files first, then the metadata that lists them, then drop the old files
    new_files = sorted((tmpdir / p.name).glob("*.mcap"))
    for f in files:
        if f.name not in {n.name for n in new_files}:
            f.unlink()
    for nf in new_files:
        nf.replace(p / nf.name)
    (tmpdir / p.name / "metadata.yaml").replace(p / "metadata.yaml")
    import shutil
    shutil.rmtree(tmpdir, ignore_errors=True)
    report["message_count"] = sum(w.counts.values())
    report["topics"] = dict(w.counts)
    for fr, nf in zip(report["files"], new_files):
        fr["written_as"] = nf.name
    return report


def read_messages(path: str | Path, topics: Sequence[str] | None = None, decode: bool = True
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """Yield ``(topic, type, t_ns, decoded_msg)`` in receive-time order (``decode=False``: the
    message's CDR bytes instead, for readers of their own such as ``mwcv fuse``'s,
    :func:`mwcv_msgs_py.codec.imu_from_cdr`).

    Raises
    ------
    BagError
        Missing, truncated or corrupt bag (also when the damage is found mid-way).
    """
    reader = _open_reader(path)
    try:
        conns = [c for c in reader.connections if topics is None or c.topic in topics]
        if not conns:  # rosbags reads *every* connection when given an empty list
            return
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t_ns, (reader.deserialize(raw, conn.msgtype)
                                                       if decode else raw)
        except BagError:
            raise
        except Exception as exc:
            raise BagError(f"bag {path}: read failed (truncated or corrupt?): "
                           f"{type(exc).__name__}: {exc}") from exc
    finally:
        reader.close()


def custom_data(path: str | Path) -> dict[str, str]:
    """The ``custom_data`` mapping of a rosbag2 bag's metadata.yaml ({} when absent)."""
    import yaml

    meta = Path(path) / "metadata.yaml"
    if not meta.exists():
        raise BagError(f"bag {path} has no metadata.yaml")
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    except Exception as exc:
        raise BagError(f"bag {path}: metadata.yaml unreadable: {exc}") from exc
    return dict(info.get("custom_data") or {})


def bag_info(path: str | Path, verify: bool = True) -> dict:
    """Summary of a bag.

    Returns
    -------
    dict
        ``{"path", "storage", "start_ns", "end_ns", "duration_s", "message_count",
        "topics": {name: {"type", "count", "rate_hz", "qos"}}}``; rate = (count - 1) /
        duration of that topic.

    Parameters
    ----------
    verify : bool
        Also read every message once (detects truncation that the index does not show).

    Raises
    ------
    BagError
        Missing, truncated or corrupt bag.
    """
    reader = _open_reader(path)
    try:
        per: dict[str, dict] = {}
        first: dict[str, int] = {}
        last: dict[str, int] = {}
        for c in reader.connections:
            per.setdefault(c.topic, {"type": c.msgtype, "count": 0, "rate_hz": 0.0,
                                     "qos": _qos_name(c), "type_hash": c.digest,
                                     "offered_qos_profiles": dump_qos(_offered(c))})
        if verify:
            try:
                for conn, t_ns, _ in reader.messages():
                    d = per[conn.topic]
                    d["count"] += 1
                    first.setdefault(conn.topic, t_ns)
                    last[conn.topic] = t_ns
            except Exception as exc:
                raise BagError(f"bag {path}: read failed (truncated or corrupt?): "
                               f"{type(exc).__name__}: {exc}") from exc
        else:
            for c in reader.connections:
                per[c.topic]["count"] += c.msgcount
        for topic, d in per.items():
            if topic in first and d["count"] > 1 and last[topic] > first[topic]:
                d["rate_hz"] = (d["count"] - 1) / ((last[topic] - first[topic]) / 1e9)
        total = sum(d["count"] for d in per.values())
        if first:
            start, end = min(first.values()), max(last.values())
        elif not verify and reader.message_count:  # rosbags' end_time is one past the last stamp
            start, end = reader.start_time, max(reader.start_time, reader.end_time - 1)
        else:  # no message: rosbags reports 2**63 - 1 as the start
            start = end = 0
        files = storage_files(path) or sorted(Path(path).glob("*.db3"))
        meta = _metadata_info(Path(path)) if (Path(path) / "metadata.yaml").exists() else {}
        if not files and meta:
            files = [Path(path) / f for f in meta.get("relative_file_paths") or []]
        return {"path": str(path), "storage": meta.get("storage_identifier") or "mcap",
                "files": [f.name for f in files],
                "size_bytes": sum(f.stat().st_size for f in files if f.exists()),
                "start_ns": int(start),
                "end_ns": int(end), "duration_s": (end - start) / 1e9 if total else 0.0,
                "message_count": total, "topics": per,
                "custom_data": dict(meta.get("custom_data") or {})}
    finally:
        reader.close()


def _offered(conn) -> list[Qos]:
    try:
        return list(conn.ext.offered_qos_profiles or [])
    except AttributeError:
        return []


def _qos_name(conn) -> str:
    try:
        q = conn.ext.offered_qos_profiles
        if q:
            return f"{q[0].reliability.name} depth {q[0].depth} {q[0].durability.name}"
    except AttributeError:
        pass
    return ""


def copy_bag(src: str | Path, dst: str | Path, start_s: float = 0.0, duration_s: float | None = None,
             topics: Sequence[str] | None = None) -> int:
    """Copy a time window (seconds from the bag start) of ``src`` into a new bag ``dst``,
    messages unchanged (raw CDR), each topic with its recorded QoS, definition and type hash;
    returns the number of messages copied."""
    return filter_bag(src, dst, topics=topics, start_s=start_s,
                      end_s=None if duration_s is None else start_s + duration_s)


def filter_bag(src: str | Path, dst: str | Path, topics: Sequence[str] | None = None,
               start_s: float = 0.0, end_s: float | None = None) -> int:
    """Copy the messages of ``topics`` (all when None) received in [start_s, end_s) seconds
    from the bag start into a new bag ``dst``; returns the number copied (``mwcv bag filter``).
    custom_data is kept, plus ``mwcv_filter`` saying what was cut."""
    reader = _open_reader(src)
    n = 0
    try:
        known = {c.topic for c in reader.connections}
        missing = sorted(set(topics or ()) - known)
        if missing:
            raise BagError(f"bag {src} has no topic {', '.join(missing)} (it has {', '.join(sorted(known))})")
        t0 = reader.start_time + int(start_s * 1e9)
        t1 = None if end_s is None else reader.start_time + int(end_s * 1e9)
        if t1 is not None and t1 <= t0:
            raise BagError(f"--end {end_s} must be after --start {start_s}")
        conns = [c for c in reader.connections if topics is None or c.topic in set(topics)]
        custom = dict(custom_data(src)) if (Path(src) / "metadata.yaml").exists() else {}
        custom["mwcv_filter"] = json.dumps({"source": str(src), "topics": list(topics) if topics else None,
                                            "start_s": start_s, "end_s": end_s})
        with BagWriter(dst, custom_data=custom) as w:
            for c in conns:
                w.add_topic(c.topic, c.msgtype, offered_qos=_offered(c), msgdef=c.msgdef.data or None,
                            rihs01=c.digest or None)
            for c, t_ns, raw in reader.messages(connections=conns, start=t0, stop=t1):
                w.write_raw(c.topic, t_ns, raw)
                n += 1
    finally:
        reader.close()
    return n
