"""The plant's per-tick messages written as CDR (mwcv_sim/msgs.py ``imu_cdr``, ``odom_cdr``,
``codec.clock_cdr``, issue 18 aim 4): byte for byte rosbags' serialisation of the builders' messages."""
from __future__ import annotations

import math

import numpy as np
import pytest

from mwcv_msgs_py import codec
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import typestore
from mwcv_sim.core.imu import ImuSample
from mwcv_sim.msgs import imu_cdr, imu_msg, odom_cdr, odom_msg

STAMPS = [0, 10_000_000, 1_999_999_999, 123 * 1_000_000_000 + 456_789_012]


def _ser(msg, type_name: str) -> bytes:
    return bytes(typestore().serialize_cdr(msg, type_name))


@pytest.mark.parametrize("t_ns", STAMPS)
def test_imu_cdr_is_rosbags_serialisation(t_ns):
    rng = np.random.default_rng(t_ns % 1000)
    s = ImuSample(t_ns * 1e-9, rng.normal(size=3), rng.normal(size=3) + (0, 0, 9.81), np.zeros(3), np.zeros(3),
                  float(rng.uniform(1e-4, 1e-2)), float(rng.uniform(1e-3, 1e-1)))
    assert imu_cdr(t_ns, s) == _ser(imu_msg(codec.bag_types, t_ns, s), C.IMU.type)


@pytest.mark.parametrize("t_ns", STAMPS)
@pytest.mark.parametrize("child", [C.FRAME_BASE, "truth/base_link", "v2/truth/base_link_x"])
def test_odom_cdr_is_rosbags_serialisation(t_ns, child):
    args = (t_ns, 12.5, -3.25, 2.0 - math.pi, 1.5, -0.125, child)
    assert odom_cdr(*args) == _ser(odom_msg(codec.bag_types, *args), C.GROUND_TRUTH.type)


@pytest.mark.parametrize("t_ns", STAMPS)
def test_clock_cdr_is_rosbags_serialisation(t_ns):
    assert codec.clock_cdr(t_ns) == _ser(codec.clock_msg(codec.bag_types, t_ns), C.CLOCK.type)
