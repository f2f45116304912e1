"""ROS node: play a rosbag2 bag into the live graph, like ``ros2 bag play``.

Parameters (``mwcv replay`` sets them from its rosbag2-style options): ``bag``; ``rate``;
``clock`` + ``clock_rate_hz`` (publish ``/clock`` from the bag time on a wall timer; a recorded
``/clock`` is then *not* played, as rosbag2 does since 0.28, so there is one clock);
``start_offset_s``; ``playback_duration_s``; ``start_delay_s`` (``--delay``); ``start_paused``;
``loop``; ``topics`` / ``topics_regex`` / ``exclude_regex`` (which topics: the list and the
regex are OR-ed, the exclusion wins); ``remap`` (["/a:=/b", ...]); ``qos_overrides_path``;
``exit_at_end``; ``progress_file`` / ``control_file`` (see below).

* Timing comes from the bag's receive timestamps; messages are published as the serialized CDR
  bytes stored in the bag (no decode/encode).
* Schedule: the player holds one anchor, (bag time ``b0``, monotonic time ``m0``, rate ``r``),
  and publishes the message of bag time ``t`` once ``time.monotonic_ns() >= m0 + (t - b0) / r``,
  never before (late is possible: a stalled player publishes what is due at once and is back on
  the schedule, it does not shift it). The anchor is set at the start of each pass (``b0`` = the
  first played bag time) and re-set on resume (at the bag time the pause began), on a step while
  paused (at the stepped message) and on a rate change (at the bag time reached). Each anchor is
  logged as ``schedule: bag <b0> ns at wall <w0> ns, rate <r> (<why>, pass <n>)`` with ``w0`` the
  CLOCK_REALTIME (``time.time_ns()``) read just before ``m0``: a message's publication on the
  wall clock is then no earlier than ``w0 + (t - b0) / r`` (up to the two clocks' drift:
  NTP slews CLOCK_REALTIME by at most 500 ppm). ``test_foxglove`` checks every message of a
  replay against it.
* QoS, as ``ros2 bag play``: each topic is published with the profile its recorded publishers
  offered (``offered_qos_profiles``: RELIABLE / TRANSIENT_LOCAL only when every recorded
  publisher offered it; KEEP_LAST with the offered depth, 10 when discovery recorded none), the
  contract's profile when the bag recorded none; ``qos_overrides_path`` is a YAML file in
  rosbag2's ``--qos-profile-overrides-path`` format (``/topic: {reliability: reliable,
  durability: transient_local, history: keep_last, depth: 10, ...}``) that wins.
* Progress: a ``[RUNNING]  Bag Time ...  Duration .../...`` line in bag time, on the terminal
  when stdout is one (quiet otherwise), and as JSON in ``progress_file`` for ``mwcv replay``
  (whose node processes have no terminal) to show.
* Control: space pauses/resumes, ``s`` plays the next message while paused, up/down arrows
  change the rate by 10 % - from the keyboard when this process has a terminal, else as the
  words ``toggle``, ``next``, ``faster``, ``slower`` appended to ``control_file`` (``mwcv replay``
  forwards its keyboard that way).
"""
from __future__ import annotations

import json
import os
import re
import sys
import threading
import time
from pathlib import Path

import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import BagError, _open_reader
from mwcv_msgs_py.codec import clock_msg, rclpy_types
from mwcv_msgs_py.node_util import Param, declare_all, run
from mwcv_msgs_py.qos import profile

from mwcv_bringup.nodes.probe import msg_class

PARAMS = [
    Param("bag", "", "", "rosbag2 bag directory to play", read_only=True),
    Param("rate", 1.0, "", "playback speed (bag seconds per wall second)", 0.01, 1000.0, read_only=True),
    Param("clock", False, "", "publish /clock from the bag time (a recorded /clock is then not played)", read_only=True),
    Param("clock_rate_hz", 40.0, "Hz", "/clock publish rate (wall)", 1.0, 1000.0, read_only=True),
    Param("start_offset_s", 0.0, "s", "skip this much of the bag's beginning", 0.0, 1e9, read_only=True),
    Param("start_delay_s", 0.5, "s", "wall delay before the first message (lets subscribers match)", 0.0, 600.0, read_only=True),
    Param("start_paused", False, "", "start paused (resume with space / 'toggle')", read_only=True),
    Param("playback_duration_s", 0.0, "s", "play only this much of the bag (0: all)", 0.0, 1e9, read_only=True),
    Param("loop", False, "", "play the bag again at its end", read_only=True),
    Param("wait_for_subscribers", [""], "",
          "before playing, wait until each of these played topics has a subscriber", read_only=True),
    Param("wait_timeout_s", 30.0, "s", "longest wait for those subscribers, then play anyway", 0.0, 600.0,
          read_only=True),
    Param("topics", [""], "", "topics to play; [''] = all (unless topics_regex is set)", read_only=True),
    Param("topics_regex", "", "", "also play topics matching this regex", read_only=True),
    Param("exclude_regex", "", "", "never play topics matching this regex", read_only=True),
    Param("remap", [""], "", "topic remaps as 'from:=to'", read_only=True),
    Param("qos_overrides_path", "", "", "rosbag2 --qos-profile-overrides-path YAML", read_only=True),
    Param("progress_file", "", "", "write the progress as JSON here (for mwcv replay)", read_only=True),
    Param("control_file", "", "", "read control words (toggle/next/faster/slower) appended here", read_only=True),
    Param("exit_at_end", True, "", "exit (code 0) when the bag is done", read_only=True),
]

_QOS_KEYS = {"history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
             "liveliness_lease_duration", "avoid_ros_namespace_conventions"}


def select_topics(names, topics=(), regex: str = "", exclude: str = "") -> list[str]:
    """ros2 bag play's selection: the listed topics and the regex matches (all when neither
    is given), minus the exclusion regex."""
    try:
        inc = re.compile(regex) if regex else None
        exc = re.compile(exclude) if exclude else None
    except re.error as e:
        raise ValueError(f"player: bad regex: {e}") from None
    wanted = set(topics)
    out = []
    for n in names:
        chosen = (not wanted and inc is None) or n in wanted or (inc is not None and inc.search(n) is not None)
        if chosen and not (exc is not None and exc.search(n)):
            out.append(n)
    return out


def qos_from_offered(offered) -> QoSProfile | None:
    """rosbag2 play's publisher profile for a topic's recorded offered profiles (rosbags Qos)."""
    if not offered:
        return None
    rel = (ReliabilityPolicy.RELIABLE if all(q.reliability.name == "RELIABLE" for q in offered)
           else ReliabilityPolicy.BEST_EFFORT)
    dur = (DurabilityPolicy.TRANSIENT_LOCAL if all(q.durability.name == "TRANSIENT_LOCAL" for q in offered)
           else DurabilityPolicy.VOLATILE)
    depth = max(int(q.depth) for q in offered) or 10  # discovery does not carry the depth: 0
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=rel, durability=dur)


def load_qos_overrides(path: str | Path) -> dict[str, QoSProfile]:
    """A rosbag2 ``--qos-profile-overrides-path`` YAML -> {topic: QoSProfile}; a clear
    ValueError for an unknown key or value."""
    import yaml
    from rclpy.duration import Duration
    from rclpy.qos import LivelinessPolicy

    try:
        data = yaml.safe_load(Path(path).read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"QoS overrides {path}: {exc}") from None
    if not isinstance(data, dict):
        raise ValueError(f"QoS overrides {path}: expected a mapping topic -> profile")
    enums = {"history": HistoryPolicy, "reliability": ReliabilityPolicy, "durability": DurabilityPolicy,
             "liveliness": LivelinessPolicy}
    out = {}
    for topic, prof in data.items():
        if not isinstance(prof, dict) or set(prof) - _QOS_KEYS:
            raise ValueError(f"QoS overrides {path}: {topic}: keys must be among {sorted(_QOS_KEYS)}")
        kw = {}
        for k, v in prof.items():
            if k in enums:
                try:
                    kw[k] = enums[k][str(v).upper()] if not isinstance(v, int) else enums[k](v)
                except (KeyError, ValueError):
                    raise ValueError(f"QoS overrides {path}: {topic}.{k}: unknown value {v!r}") from None
            elif k in ("deadline", "lifespan", "liveliness_lease_duration"):
                kw[k] = Duration(seconds=int(v.get("sec", 0)), nanoseconds=int(v.get("nsec", 0)))
            elif k == "depth":
                kw[k] = int(v)
            else:
                kw[k] = bool(v)
        kw.setdefault("history", HistoryPolicy.KEEP_LAST)
        kw.setdefault("depth", 10)
        out[str(topic)] = QoSProfile(**kw)
    return out


class PlayerNode(Node):
    def __init__(self) -> None:
        super().__init__("player")
        p = declare_all(self, PARAMS)
        if not p["bag"]:
            raise ValueError("player: parameter 'bag' is required")
        self.p = p
        try:
            reader = _open_reader(p["bag"])
        except BagError as exc:
            raise ValueError(str(exc)) from None
        remap = {}
        for r in p["remap"]:
            if r:
                a, sep, b = r.partition(":=")
                if not sep:
                    raise ValueError(f"player: remap '{r}' must be 'from:=to'")
                remap[a] = b
        overrides = load_qos_overrides(p["qos_overrides_path"]) if p["qos_overrides_path"] else {}
        self.reader = reader
        names = sorted({c.topic for c in reader.connections})
        chosen = set(select_topics(names, [t for t in p["topics"] if t], p["topics_regex"], p["exclude_regex"]))
        if p["clock"] and C.CLOCK.name in chosen:
            chosen.discard(C.CLOCK.name)  # one clock: ours (rosbag2 >= 0.28 under --clock)
            self.get_logger().info("the bag's recorded /clock is not played: --clock publishes the clock")
        self.conns = [c for c in reader.connections if c.topic in chosen]
        if not self.conns:
            raise ValueError(f"player: no topic of the bag selected (it has {names})")
        self.pubs = {}
        for c in self.conns:
            out = remap.get(c.topic, c.topic)
            qos = overrides.get(out) or overrides.get(c.topic)
            if qos is None:
                qos = qos_from_offered(getattr(c.ext, "offered_qos_profiles", None))
            if qos is None:
                t = C.BY_NAME.get(out) or C.BY_NAME.get(c.topic)
                qos = profile(t) if t is not None else profile(C.QosClass.RELIABLE)
            self.pubs[c.id] = self.create_publisher(msg_class(c.msgtype), out, qos)
        self.t_bag0 = reader.start_time + int(p["start_offset_s"] * 1e9)
        self.t_end = reader.end_time - 1
        if p["playback_duration_s"] > 0:
            self.t_end = min(self.t_end, self.t_bag0 + int(p["playback_duration_s"] * 1e9))
        self.bag_now_ns = self.t_bag0
        self.published = 0
        self.passes = 0
        self.rate = float(p["rate"])
        self.paused = bool(p["start_paused"])
        self._next = 0  # messages to play while paused ('s' / 'next')
        self._stop = threading.Event()
        self._tty = sys.stdout.isatty()
        if p["clock"]:
            self.pub_clock = self.create_publisher(ClockMsg, C.CLOCK.name, profile(C.CLOCK))
            from rclpy.clock import Clock, ClockType
            self.create_timer(1.0 / p["clock_rate_hz"], self._tick_clock, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"playing {p['bag']} ({len(self.conns)} topics) at {self.rate:g}x"
                               + (" with /clock" if p["clock"] else "") + (", paused" if self.paused else ""))
        self._thread = threading.Thread(target=self._play, daemon=True)
        self._thread.start()
        self._threads = [threading.Thread(target=self._status_loop, daemon=True)]
        if sys.stdin.isatty():
            self._threads.append(threading.Thread(target=self._keyboard, daemon=True))
        for th in self._threads:
            th.start()

    # -- control ------------------------------------------------------------------------------
    def command(self, word: str) -> None:
        """toggle / pause / resume / next / faster / slower / rate=R (keyboard, control file)."""
        if word == "toggle":
            self.paused = not self.paused
        elif word in ("pause", "resume"):
            self.paused = word == "pause"
        elif word == "next":
            self._next += 1
        elif word in ("faster", "slower"):
            self.rate = min(1000.0, max(0.01, self.rate * (1.1 if word == "faster" else 1 / 1.1)))
        elif word.startswith("rate="):
            self.rate = min(1000.0, max(0.01, float(word[5:])))
        else:
            return
        self.get_logger().info(f"{'paused' if self.paused else 'playing'} at {self.rate:.3g}x")

    def _keyboard(self) -> None:
        import select
        import termios
        import tty
        fd = sys.stdin.fileno()
        try:
            self._tty_attrs = termios.tcgetattr(fd)  # restored by close()
            tty.setcbreak(fd)
            while not self._stop.is_set():
                if not select.select([fd], [], [], 0.1)[0]:
                    continue
                ch = os.read(fd, 3).decode(errors="ignore")
                self.command({" ": "toggle", "s": "next", "\x1b[A": "faster", "\x1b[B": "slower"}.get(ch, ""))
        except (OSError, termios.error):
            pass

    def _status_loop(self) -> None:
        ctl = Path(self.p["control_file"]) if self.p["control_file"] else None
        prog = Path(self.p["progress_file"]) if self.p["progress_file"] else None
        pos = 0
        while not self._stop.wait(0.1):
            if ctl is not None and ctl.exists():
                with open(ctl) as f:
                    f.seek(pos)
                    for line in f.read().split():
                        self.command(line.strip())
                    pos = f.tell()
            state = {"bag_time_ns": int(self.bag_now_ns), "start_ns": int(self.t_bag0), "end_ns": int(self.t_end),
                     "paused": self.paused, "rate": self.rate, "published": self.published, "pass": self.passes}
            if prog is not None:
                tmp = prog.with_name(prog.name + ".tmp")
                tmp.write_text(json.dumps(state))
                tmp.replace(prog)
            if self._tty:
                sys.stdout.write("\r" + progress_line(state))
                sys.stdout.flush()

    def _tick_clock(self) -> None:
        self.pub_clock.publish(clock_msg(rclpy_types, self.bag_now_ns))

    # -- playback ------------------------------------------------------------------------------
    def _set_anchor(self, bag_ns: int, why: str) -> None:
        """Anchor the schedule: bag time ``bag_ns`` is played now (see the module docstring).

        The schedule runs on ``time.monotonic_ns``; the logged wall time is ``time.time_ns()``
        (CLOCK_REALTIME, the clock of the Foxglove bridge's log times and of other processes)
        read *before* the monotonic anchor, so it is never later than the anchor's true wall time."""
        wall = time.time_ns()
        self._anchor_mono = time.monotonic_ns()
        self._anchor_bag = int(bag_ns)
        self._anchor_rate = self.rate
        self.get_logger().info(f"schedule: bag {self._anchor_bag} ns at wall {wall} ns, "
                               f"rate {self._anchor_rate!r} ({why}, pass {self.passes})")

    def _play(self) -> None:
        try:
            self._wait_for_subscribers([t for t in self.p["wait_for_subscribers"] if t], self.p["wait_timeout_s"])
            time.sleep(self.p["start_delay_s"])
            while not self._stop.is_set():
                self.passes += 1
                # bag time advances with the monotonic clock times the rate from the anchor, and
                # stands still while paused; a pause, a step or a rate change re-anchors
                self._set_anchor(self.t_bag0, "start" if self.passes == 1 else "loop")
                paused_at = None  # the bag time at which a pause began
                for conn, t_ns, raw in self.reader.messages(connections=self.conns, start=self.t_bag0,
                                                            stop=self.t_end + 1):
                    while not self._stop.is_set():
                        now = time.monotonic_ns()
                        if self.paused:
                            if paused_at is None:
                                paused_at = max(self.bag_now_ns, self._anchor_bag)
                            if self._next:
                                self._next -= 1
                                self._set_anchor(t_ns, "step")
                                paused_at = t_ns
                                break
                            self._stop.wait(0.02)
                            continue
                        if paused_at is not None:
                            self._set_anchor(paused_at, "resume")
                            paused_at = None
                            continue
                        cur = self._anchor_bag + int((now - self._anchor_mono) * self._anchor_rate)
                        if self.rate != self._anchor_rate:  # a rate change applies from now on
                            self._set_anchor(min(cur, t_ns), f"rate {self.rate:.3g}")
                            continue
                        self.bag_now_ns = min(max(self.bag_now_ns, cur), t_ns)
                        if cur >= t_ns:
                            break
                        self._stop.wait(min((t_ns - cur) * 1e-9 / self._anchor_rate, 0.02))
                    if self._stop.is_set():
                        return
                    self.bag_now_ns = max(self.bag_now_ns, t_ns)
                    self.pubs[conn.id].publish(raw)
                    self.published += 1
                if not self.p["loop"]:
                    break
                self.bag_now_ns = self.t_bag0
            if self._tty:
                sys.stdout.write("\n")
            self.get_logger().info(f"end of bag: {self.published} messages published")
            if self.p["exit_at_end"]:
                time.sleep(0.3)  # let reliable messages go out
                rclpy.try_shutdown(context=self.context)
        except Exception as exc:  # a read error ends playback with a clear message
            self.get_logger().error(f"playback failed: {exc}")
            rclpy.try_shutdown(context=self.context)

    def _wait_for_subscribers(self, topics: list[str], timeout_s: float) -> None:
        pubs = [p for p in self.pubs.values() if p.topic_name in topics]
        # topics of the list that this bag does not play are simply not waited for
        deadline = time.monotonic() + timeout_s
        while pubs and not self._stop.is_set():
            missing = [p.topic_name for p in pubs if p.get_subscription_count() == 0]
            if not missing:
                return
            if time.monotonic() > deadline:
                self.get_logger().warn(f"no subscriber after {timeout_s:g} s on {missing}: playing anyway")
                return
            time.sleep(0.05)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        if getattr(self, "_tty_attrs", None) is not None:  # the terminal back to line mode
            import termios
            termios.tcsetattr(sys.stdin.fileno(), termios.TCSADRAIN, self._tty_attrs)
        self.reader.close()


SCHEDULE_LINE = re.compile(r"schedule: bag (\d+) ns at wall (\d+) ns, rate (\S+) \((.*?), pass (\d+)\)")


def parse_schedule(log_text: str) -> list[tuple[int, int, float, str]]:
    """The anchors a player's log states (see "Schedule" above), in order:
    ``(bag_ns, wall_ns, rate, why)`` with ``why`` one of start, loop, resume, step, rate R."""
    return [(int(b), int(w), float(r), why) for b, w, r, why, _n in SCHEDULE_LINE.findall(log_text)]


def scheduled_wall_ns(anchors, bag_ns: int) -> float:
    """The CLOCK_REALTIME ns before which the message of bag time ``bag_ns`` is not published:
    from the last anchor at or before it (a pass's anchors advance in bag time)."""
    b0, w0, rate, _ = [a for a in anchors if a[0] <= bag_ns][-1]
    return w0 + (bag_ns - b0) / rate


def progress_line(state: dict) -> str:
    """rosbag2's progress line, in bag time."""
    now, start, end = state["bag_time_ns"], state["start_ns"], state["end_ns"]
    return (f" [{'PAUSED ' if state['paused'] else 'RUNNING'}]  Bag Time: {now * 1e-9:.6f}  "
            f"Duration: {(now - start) * 1e-9:.6f}/{(end - start) * 1e-9:.6f}  rate {state['rate']:.3g}x ")


def main(args=None) -> int:
    return run(PlayerNode, args)
