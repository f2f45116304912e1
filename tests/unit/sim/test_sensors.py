"""The sensor suite stepped with the plant: timing, truth kinematics, seeds, parameter errors."""
import math

import numpy as np
import pytest

from mwcv_msgs_py.plant_model import HeadingPlant
from mwcv_sim.core.sensors import SENSOR_DEFAULTS, SensorSuite, truth_from_plant


def _run(params, seconds=3.0, u=(0.4, -0.2, 0.3, 0.1)):
    plant = HeadingPlant(dt_s=0.005, speed_mps=1.5)
    suite = SensorSuite(params, 200.0)
    out, prev = [], plant.speed_mps
    for k in range(1, int(round(seconds * 200)) + 1):
        plant.step(u)
        truth = truth_from_plant(plant, k * 0.005, prev)
        prev = plant.speed_mps
        out += [(k, kind, d) for kind, d in suite.step(k, truth)]
    return out


def test_each_sensor_samples_at_its_rate_on_exact_sim_times():
    out = _run({"imu_rate_hz": 200.0, "compass_rate_hz": 20.0, "gnss_rate_hz": 1.0}, 3.0)
    kinds = [o[1] for o in out]
    assert kinds.count("imu") == 600 and kinds.count("compass") == 60 and kinds.count("gnss") == 3
    for k, kind, d in out:
        assert d.t_s == pytest.approx(k * 0.005, abs=1e-12)
    assert [d.t_s for _, kind, d in out if kind == "gnss"] == pytest.approx([1.0, 2.0, 3.0])


def test_truth_acceleration_is_the_second_derivative_of_the_plant_path():
    plant = HeadingPlant(dt_s=0.005, speed_mps=2.0)
    pos, acc = [], []
    for k in range(1, 801):
        plant.step((1.0, 0.5, -0.5, 0.8))
        pos.append(plant.pos.copy())
        acc.append(truth_from_plant(plant, k * 0.005, 2.0).acc_map_mps2[:2])
    pos, acc = np.array(pos), np.array(acc)
    fd = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / 0.005**2
    assert np.max(np.abs(fd[100:] - acc[1:-1][100:])) < 2e-3 * np.max(np.abs(acc))


def test_same_seed_same_outputs_other_seed_different():
    def flat(out):
        v = []
        for _, kind, d in out:
            if kind == "imu":
                v += list(d.specific_force_mps2) + list(d.angular_velocity_radps)
            elif kind == "compass":
                v.append(d.yaw_rad)
            else:
                v += [o.pseudorange_m for o in d.observations]
        return np.array(v)
    a, b = flat(_run({"seed": 7}, 2.0)), flat(_run({"seed": 7}, 2.0))
    c = flat(_run({"seed": 8}, 2.0))
    assert np.array_equal(a, b) and a.shape == c.shape and not np.allclose(a, c)


def test_rates_must_divide_the_plant_rate_and_unknown_names_fail():
    with pytest.raises(ValueError, match="imu_rate_hz = 150 Hz must divide the plant rate_hz"):
        SensorSuite({"imu_rate_hz": 150.0}, 200.0)
    with pytest.raises(ValueError, match="unknown sensor parameters"):
        SensorSuite({"imu_rat_hz": 100.0}, 200.0)
    with pytest.raises(ValueError, match="gnss schedule"):
        SensorSuite({"gnss_schedule_times_s": [0.0, 10.0], "gnss_schedule_counts": [-1]}, 200.0)


def test_disabled_sensors_produce_nothing():
    out = _run({"imu_enabled": False, "gnss_enabled": False}, 1.0)
    assert {o[1] for o in out} == {"compass"}
    assert set(SENSOR_DEFAULTS) >= {"seed", "datum_lat_deg", "gnss_schedule_counts"}


def test_compass_follows_the_plant_yaw_with_its_bias():
    out = _run({"compass_noise_sigma_deg": 0.0, "compass_bias_deg": 1.5, "imu_enabled": False,
                "gnss_enabled": False}, 2.0)
    plant = HeadingPlant(dt_s=0.005, speed_mps=1.5)
    yaws = []
    for _ in range(400):
        plant.step((0.4, -0.2, 0.3, 0.1))
        yaws.append(plant.yaw_rad)
    for k, _, d in out:
        err = math.degrees(d.yaw_rad - yaws[k - 1]) - 1.5
        assert abs(err) <= 0.05 + 1e-9
