"""The shared health checks behind every node's /diagnostics (mwcv_msgs_py.health)."""
from __future__ import annotations

import math
from types import SimpleNamespace

import pytest
from hypothesis import given, settings, strategies as st

from mwcv_msgs_py.health import (ERROR, OK, WARN, RateMonitor, ShareMonitor, Status, latest, level_of, nis_check,
                                 summary_line)

NS = 1_000_000_000


def _feed(mon: RateMonitor, hz: float, t0: float, t1: float) -> float:
    t = t0
    while t < t1:
        mon.tick(int(t * NS))
        t += 1.0 / hz
    return t


@settings(max_examples=40, deadline=None)
@given(expected=st.floats(0.5, 500.0), ratio=st.floats(0.2, 2.0))
def test_rate_against_expected_with_tolerance(expected, ratio):
    """A topic at ``ratio`` x its expected rate: OK inside +-30 %, WARN outside (the measured rate
    is reported), judged once a full window has passed; margins keep the window's +-1 sample
    of counting error out of the verdict."""
    if abs(ratio - 0.7) < 0.06 or abs(ratio - 1.3) < 0.06:
        return  # at the band's edge the verdict depends on counting one sample more or less
    hz = expected * ratio
    window = max(2.0, 40.0 / hz)  # >= 40 samples in the window: +-1 sample is +-2.5 %
    mon = RateMonitor("/x", expected, tolerance=0.3, stale_s=1.0 + 2.0 / hz, window_s=window)
    s0 = Status("n: x")
    mon.check(s0, 0)  # the first check starts the clock of the judgement
    t = _feed(mon, hz, 0.0, window + 1.0)
    s = Status("n: x")
    mon.check(s, int(t * NS))
    assert float(s.values["x rate [Hz]"]) == pytest.approx(hz, rel=0.05)
    assert s.level == (OK if 0.7 <= ratio <= 1.3 else WARN), (s.level, s.message)


def test_stale_required_is_error_optional_is_warn_and_never_seen_optional_is_ok():
    req = RateMonitor("/imu/data", 100.0, stale_s=1.0)
    opt = RateMonitor("/vehicle/speed", 0.0, required=False)
    unused = RateMonitor("/compass/heading", 0.0, required=False)
    for m in (req, opt, unused):
        m.check(Status("n"), 0)
    _feed(req, 100.0, 0.0, 2.0)
    _feed(opt, 20.0, 0.0, 2.0)
    now = int(3.5 * NS)  # 1.5 s after the last sample
    s_req, s_opt, s_unused = Status("a"), Status("b"), Status("c")
    req.check(s_req, now)
    opt.check(s_opt, now)
    unused.check(s_unused, now)
    assert s_req.level == ERROR and "stopped" in s_req.message and "1.5 s" in s_req.message
    assert s_opt.level == WARN
    assert s_unused.level == OK
    # a required input that never came: WARN while waiting, ERROR after stale_s
    never = RateMonitor("/gps/fix", 1.0, stale_s=3.0)
    s1, s2 = Status("d"), Status("e")
    never.check(s1, 0)
    never.check(s2, int(3.5 * NS))
    assert s1.level == WARN and s2.level == ERROR and "no gps/fix" in s2.message


def test_status_keeps_the_worst_level_and_its_message_first():
    s = Status("n: c")
    s.merge(WARN, "a")
    s.merge(ERROR, "b")
    s.merge(WARN, "c")
    assert s.level == ERROR and s.message.startswith("b")


def test_share_and_nis():
    sh = ShareMonitor(10)
    for k in range(20):
        sh.add(k % 4 == 0)
    assert sh.share == pytest.approx(0.2) and sh.n == 10  # the last 10: k = 12, 16 true
    s = Status("f")
    nis_check(s, 30.0, 3, 21.1)
    assert s.level == WARN and "above its gate" in s.message
    s = Status("f")
    nis_check(s, math.nan, 0, math.inf)
    assert s.level == OK


def test_readers_take_the_latest_entry_and_summarise():
    def st(name, level, msg):
        return SimpleNamespace(name=name, level=bytes([level]), message=msg)
    arrays = [SimpleNamespace(status=[st("fusion: imu/data", ERROR, "stopped"), st("plant: simulation", OK, "1x")]),
              SimpleNamespace(status=[st("fusion: imu/data", OK, "ok")]),
              SimpleNamespace(status=[st("heading_ctrl: control", WARN, "saturated in 40 %")])]
    last = latest(arrays)
    assert level_of(last["fusion: imu/data"]) == OK and len(last) == 3
    line = summary_line(last)
    assert line.startswith("diag 2 OK, 1 WARN") and "heading_ctrl: control: saturated" in line
    assert level_of(SimpleNamespace(level=2)) == 2  # rosbags decodes the byte as an int
