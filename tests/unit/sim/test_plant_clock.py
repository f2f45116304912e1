"""The clock source's /clock decimation (mwcv_sim.plant_node.clock_every): at most
clock_max_rate_hz messages per wall second, and every tick's below it."""
from __future__ import annotations

import pytest
from hypothesis import given, strategies as st

from mwcv_sim.plant_node import clock_every


@pytest.mark.parametrize("rtf, k", [(0.5, 1), (1.0, 1), (2.0, 1), (2.01, 2), (3.0, 2), (5.0, 3), (10.0, 5),
                                    (20.0, 10)])
def test_clock_every_at_the_mission_rates(rtf, k):
    assert clock_every(100.0, rtf, 200.0) == k


@given(rate=st.floats(1.0, 2000.0), rtf=st.floats(0.01, 100.0), cap=st.floats(1.0, 10000.0))
def test_clock_every_is_the_smallest_decimation_under_the_cap(rate, rtf, cap):
    k = clock_every(rate, rtf, cap)
    ticks = rate * rtf  # ticks per wall second
    assert k >= 1
    assert ticks / k <= cap * (1 + 1e-9)  # never above the cap
    if k > 1:  # and no smaller k would do
        assert ticks / (k - 1) > cap * (1 - 1e-9)
