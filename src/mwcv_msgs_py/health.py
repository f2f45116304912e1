"""Health checks in the style of ROS ``diagnostic_updater`` (pure Python, no rclpy).

Every node publishes ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, 1 Hz) through
:class:`mwcv_msgs_py.diagnostics.Updater`; the checks themselves live here so they are
unit-tested without ROS and shared by every node (one convention, not one per node):

* :class:`Status` -- one entry: level OK / WARN / ERROR (STALE), a message a person
  understands, and key/values (``diagnostic_msgs/DiagnosticStatus``).
* :class:`RateMonitor` -- ``diagnostic_updater``'s FrequencyStatus + TimeStampStatus for one
  subscribed topic: the rate over the last ``window_s`` against ``expected_hz`` with a relative
  ``tolerance`` (WARN outside), and staleness (nothing for ``stale_s``: ERROR for a required
  input, WARN for an optional one that published before; an optional input that never
  published is OK, "not used").
* :class:`ShareMonitor` -- the share of recent samples with a property (controller saturation,
  HOLD_STALE), WARN above a threshold.

Times are node-clock nanoseconds (sim time under ``use_sim_time``), so rates are per simulated
second whatever the real-time factor.
"""
from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

OK, WARN, ERROR, STALE = 0, 1, 2, 3
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR", STALE: "STALE"}
from .units import NS_PER_S as _NS


@dataclass
class Status:
    """One ``DiagnosticStatus``: ``name`` is ``"<node>: <check>"`` as diagnostic_updater spells it."""

    name: str
    level: int = OK
    message: str = "ok"
    values: dict[str, str] = field(default_factory=dict)

    def merge(self, level: int, message: str) -> None:
        """Raise the level to ``level`` (never lower it), the message of the worst problem first."""
        if level > self.level:
            self.level, self.message = level, message
        elif level == self.level and level != OK and message not in self.message:
            self.message = f"{self.message}; {message}"

    def add(self, key: str, value) -> None:
        if isinstance(value, float):
            value = f"{value:.6g}"
        self.values[key] = str(value)


def worst(statuses) -> int:
    """Highest level of ``statuses`` (OK for none); STALE counts as ERROR-grade."""
    return max((s.level for s in statuses), default=OK)


class RateMonitor:
    """Rate and staleness of one input topic.

    Parameters
    ----------
    topic : the topic name, for the messages.
    expected_hz : nominal rate; ``0`` checks presence and staleness only (latched or on-demand
        topics such as a goal).
    tolerance : relative band, e.g. 0.3 = WARN below 70 % or above 130 % of ``expected_hz``.
    stale_s : nothing received for this long -> ERROR (required) / WARN (optional).
    required : False for optional inputs (compass, odometer): never published = OK.
    window_s : the rate is counted over this many seconds (diagnostic_updater: the last
        ~5 updates of 1 s); default 2 s, or 5 expected periods when longer (a 1 Hz topic counted
        over 2 s reads 1 +- 0.5 Hz).
    """

    def __init__(self, topic: str, expected_hz: float, tolerance: float = 0.3, stale_s: float = 1.0,
                 required: bool = True, window_s: float | None = None) -> None:
        if window_s is None:
            window_s = max(2.0, 5.0 / expected_hz) if expected_hz > 0 else 2.0
        if expected_hz < 0 or not 0 <= tolerance < 1 or not stale_s > 0 or not window_s > 0:
            raise ValueError(f"RateMonitor({topic!r}): expected_hz >= 0, 0 <= tolerance < 1, stale_s > 0 "
                             f"and window_s > 0 needed (got {expected_hz}, {tolerance}, {stale_s}, {window_s})")
        self.topic = topic
        self.expected_hz = float(expected_hz)
        self.tolerance = float(tolerance)
        self.stale_ns = int(stale_s * _NS)
        self.window_ns = int(window_s * _NS)
        self.required = required
        self._t: collections.deque[int] = collections.deque()
        self.count = 0
        self.last_ns: int | None = None
        self.started_ns: int | None = None  # first check: the rate is judged after one window

    def tick(self, now_ns: int) -> None:
        """One message received at node time ``now_ns``."""
        self.count += 1
        self.last_ns = now_ns
        self._t.append(now_ns)
        self._trim(now_ns)

    def _trim(self, now_ns: int) -> None:
        t = self._t
        while t and (now_ns - t[0] > self.window_ns or t[0] > now_ns):
            t.popleft()

    def rate_hz(self, now_ns: int) -> float:
        self._trim(now_ns)
        span = self.window_ns
        if self.started_ns is not None:
            span = min(span, max(now_ns - self.started_ns, 1))
        return len(self._t) * _NS / span

    def check(self, status: Status, now_ns: int) -> None:
        """Merge this topic's verdict into ``status`` (and add its values)."""
        if self.started_ns is None or now_ns < self.started_ns:
            self.started_ns = now_ns  # also after the clock jumped back
        name = self.topic.lstrip("/")
        rate = self.rate_hz(now_ns)
        status.add(f"{name} rate [Hz]", rate)
        if self.expected_hz:
            status.add(f"{name} expected [Hz]", self.expected_hz)
        if self.last_ns is None:
            if self.required:
                waited = (now_ns - self.started_ns) / _NS
                status.merge(ERROR if waited * _NS >= self.stale_ns else WARN,
                             f"no {name} received" + (f" for {waited:.1f} s" if waited >= 0.05 else " yet"))
            return
        age = (now_ns - self.last_ns) / _NS
        status.add(f"{name} age [s]", age)
        if age * _NS > self.stale_ns:
            status.merge(ERROR if self.required else WARN, f"{name} stopped: nothing for {age:.1f} s")
            return
        judged = now_ns - self.started_ns >= self.window_ns
        if self.expected_hz and judged:
            lo, hi = self.expected_hz * (1 - self.tolerance), self.expected_hz * (1 + self.tolerance)
            if not lo <= rate <= hi:
                status.merge(WARN, f"{name} at {rate:.1f} Hz, expected {self.expected_hz:g} Hz "
                                   f"+-{100 * self.tolerance:.0f} %")


class ShareMonitor:
    """Share of the last ``window`` samples for which a condition held."""

    def __init__(self, window: int = 100) -> None:
        if window < 1:
            raise ValueError(f"ShareMonitor window must be >= 1, got {window}")
        self._v: collections.deque[bool] = collections.deque(maxlen=int(window))

    def add(self, flag: bool) -> None:
        self._v.append(bool(flag))

    @property
    def share(self) -> float:
        return sum(self._v) / len(self._v) if self._v else 0.0

    @property
    def n(self) -> int:
        return len(self._v)


def nis_check(status: Status, nis: float, dof: int, gate: float) -> None:
    """NIS of the last update against its chi-square gate: WARN above it (the filter is
    rejecting or inconsistent), nothing to judge before the first update."""
    if dof <= 0 or not math.isfinite(nis):
        status.add("nis", "n/a")
        return
    status.add("nis", nis)
    status.add("nis_dof", dof)
    status.add("nis_gate", gate)
    if nis > gate:
        status.merge(WARN, f"last NIS {nis:.1f} above its gate {gate:.1f} ({dof} dof)")


# --------------------------------------------------------------------------- readers
# What `mwcv up` (console and summary) and the pytest plugin (g.diagnostics()) read: one
# definition of "the state of the graph's health" for all of them.
def level_of(status) -> int:
    """``DiagnosticStatus.level`` as an int (rclpy gives one byte as ``bytes``, rosbags an int)."""
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def latest(arrays) -> dict:
    """The latest status of every entry name over a sequence of ``DiagnosticArray`` messages
    (in receive order); the value is the status message object itself."""
    out: dict = {}
    for arr in arrays:
        for st in arr.status:
            out[st.name] = st
    return out


def summary_line(entries: dict, limit: int = 3) -> str:
    """One line: how many entries at each level and the worst ones with their messages, e.g.
    ``diag 9 OK, 1 WARN: fusion: gps/fix: gps/fix at 0.5 Hz, expected 1 Hz +-30 %``."""
    if not entries:
        return "diag: none yet"
    counts = {lv: 0 for lv in (OK, WARN, ERROR, STALE)}
    for st in entries.values():
        counts[min(level_of(st), STALE)] += 1
    head = ", ".join(f"{n} {LEVEL_NAMES[lv]}" for lv, n in counts.items() if n)
    bad = sorted((st for st in entries.values() if level_of(st) > OK), key=lambda s: (-level_of(s), s.name))
    tail = "; ".join(f"{s.name}: {s.message}" for s in bad[:limit])
    return f"diag {head}" + (f": {tail}" if tail else "")
