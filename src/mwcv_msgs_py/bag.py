"""The project's rosbag2 I/O (pure Python, no rclpy): rosbags + MCAP storage.

* :func:`typestore` - ROS 2 Jazzy types plus every ``mwcv_msgs/msg/*`` type, parsed from the
  ``.msg`` files of this package (so bags can be written before the interfaces are generated).
* :class:`BagWriter` - writes a new rosbag2 bag (metadata version 9, MCAP storage); refuses an
  existing path. Topics are registered with the offered QoS of their contract class (sensor
  topics get the sensor-data profile), messages are written decoded (:meth:`BagWriter.write`)
  or as CDR bytes (:meth:`BagWriter.write_raw`).
* :func:`read_messages` - ``(topic, type, t_ns, msg)`` in receive-time order via
  ``rosbags.highlevel.AnyReader`` (custom types are taken from the bag itself).
* :func:`bag_info` - duration, start/end and per-topic type, count and rate; raises
  :class:`BagError` with a clear message for a missing, truncated or corrupt bag.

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
from rosbags.rosbag2 import StoragePlugin, Writer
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


class BagWriter:
    """Context manager writing a new rosbag2 bag directory (version 9, MCAP storage).

    Parameters
    ----------
    path : str or Path
        Bag directory to create; an existing path is refused (``FileExistsError``).
    custom_data : dict[str, str], optional
        Written into ``metadata.yaml``'s ``custom_data`` (e.g. the importer's provenance).
    """

    def __init__(self, path: str | Path, custom_data: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"bag path {self.path} already exists; choose a new one "
                                  "(rosbag2 never overwrites)")
        self._writer: Writer | None = None
        self._conns: dict[str, Any] = {}
        self._types: dict[str, str] = {}
        self._custom = dict(custom_data or {})
        self.counts: dict[str, int] = {}

    def __enter__(self) -> "BagWriter":
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        for k, v in self._custom.items():
            self._writer.set_custom_data(k, v)
        self._writer.open()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def set_custom_data(self, key: str, value: str | dict | list) -> None:
        """Store a string (dicts/lists as JSON) in the metadata's custom_data (before close)."""
        if not isinstance(value, str):
            value = json.dumps(value)
        if self._writer is None:
            self._custom[key] = value
        else:
            self._writer.set_custom_data(key, value)

    def add_topic(self, name: str, type_name: str, qos: QosClass | str | None = None) -> None:
        """Register a topic; ``qos`` defaults to the contract's class for contract topics."""
        if self._writer is None:
            raise BagError("BagWriter: add_topic() outside the 'with' block")
        if name in self._conns:
            if self._types[name] != type_name:
                raise BagError(f"topic {name} already registered with type {self._types[name]}")
            return
        if qos is None and name in BY_NAME:
            qos = BY_NAME[name].qos
        self._conns[name] = self._writer.add_connection(
            name, type_name, typestore=typestore(), offered_qos_profiles=[qos_profile(qos)])
        self._types[name] = type_name
        self.counts[name] = 0

    def write(self, topic: str, stamp_ns: int, msg: Any) -> None:
        """Serialize ``msg`` (a rosbags typestore message object) and write it."""
        data = typestore().serialize_cdr(msg, self._types[self._conn_name(topic)])
        self.write_raw(topic, stamp_ns, data)

    def write_raw(self, topic: str, stamp_ns: int, data: bytes | memoryview) -> None:
        """Write already serialized CDR bytes (e.g. from an rclpy raw subscription)."""
        self._writer.write(self._conns[self._conn_name(topic)], int(stamp_ns), data)
        self.counts[topic] += 1

    def _conn_name(self, topic: str) -> str:
        if topic not in self._conns:
            raise BagError(f"topic {topic} not registered: call add_topic() first")
        return topic


def _open_reader(path: str | Path):
    from rosbags.highlevel import AnyReader

    p = Path(path)
    if not p.exists():
        raise BagError(f"bag {p} does not exist")
    try:
        reader = AnyReader([p], default_typestore=typestore())
        reader.open()
    except Exception as exc:  # rosbags raises ReaderError/AnyReaderError, struct errors, ...
        raise BagError(f"bag {p} cannot be opened (truncated or corrupt?): "
                       f"{type(exc).__name__}: {exc}") from exc
    return reader


def read_messages(path: str | Path, topics: Sequence[str] | None = None
                  ) -> Iterator[tuple[str, str, int, Any]]:
    """Yield ``(topic, type, t_ns, decoded_msg)`` in receive-time order.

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
                yield conn.topic, conn.msgtype, t_ns, reader.deserialize(raw, conn.msgtype)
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
                                     "qos": _qos_name(c)})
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
        else:  # rosbags' end_time is one past the last stamp
            start, end = reader.start_time, max(reader.start_time, reader.end_time - 1)
        return {"path": str(path), "storage": "mcap", "start_ns": int(start),
                "end_ns": int(end), "duration_s": (end - start) / 1e9 if total else 0.0,
                "message_count": total, "topics": per}
    finally:
        reader.close()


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
    messages unchanged (raw CDR); returns the number of messages copied."""
    reader = _open_reader(src)
    n = 0
    try:
        t0 = reader.start_time + int(start_s * 1e9)
        t1 = None if duration_s is None else t0 + int(duration_s * 1e9)
        conns = [c for c in reader.connections if topics is None or c.topic in set(topics)]
        with BagWriter(dst) as w:
            for c in conns:
                w.add_topic(c.topic, c.msgtype)
            for c, t_ns, raw in reader.messages(connections=conns, start=t0, stop=t1):
                w.write_raw(c.topic, t_ns, raw)
                n += 1
    finally:
        reader.close()
    return n
