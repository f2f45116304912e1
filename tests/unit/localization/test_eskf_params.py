"""The fusion parameter table, its YAML mirror and the recording-specific overrides."""
from __future__ import annotations

import math

import pytest

from mwcv_localization.core.params import (PARAMS, PARAMS_DIR, FusionParams, load_params,
                                           parse_datum, read_yaml_overrides)


def test_params_fusion_yaml_mirrors_the_table():
    values = read_yaml_overrides(PARAMS_DIR / "fusion.yaml")
    assert set(values) == {p.name for p in PARAMS}
    for p in PARAMS:
        assert values[p.name] == p.default, p.name
    text = (PARAMS_DIR / "fusion.yaml").read_text()
    assert text.splitlines()[4] == "fusion:" and "ros__parameters:" in text
    for p in PARAMS:  # every entry documents its unit and default
        line = next(x for x in text.splitlines() if x.strip().startswith(p.name + ":"))
        assert "default" in line and (not p.unit or f"[{p.unit}]" in line), line


@pytest.mark.parametrize("name", ["walk.yaml", "comma.yaml", "imu_icm456xx_car.yaml"])
def test_params_recording_files_are_valid_overrides(name):
    over = read_yaml_overrides(PARAMS_DIR / name)
    assert over and set(over) <= {p.name for p in PARAMS}
    p = load_params(PARAMS_DIR / name)
    for k, v in over.items():
        assert getattr(p, k) == v


def test_params_walk_mounting_maps_sensor_to_flu():
    """The walk's sensor z is up (+1 g at rest) and base x = -sensor y (source rpy composed
    with FRD -> FLU); checked against the source's [180, 0, -90] deg independently."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from mwcv_localization.core.rotation import rpy_to_dcm

    p = load_params(PARAMS_DIR / "walk.yaml")
    R = rpy_to_dcm(*(math.radians(a) for a in p.imu_mounting_rpy_deg))
    R_frd = Rotation.from_euler("ZYX", [-90.0, 0.0, 180.0], degrees=True).as_matrix()
    R_flu = np.diag([1.0, -1.0, -1.0]) @ R_frd
    assert np.allclose(R, R_flu, atol=1e-12)
    assert np.allclose(R @ [0, 0, 1.0], [0, 0, 1.0])


def test_params_bad_values_raise_clear_errors():
    with pytest.raises(ValueError, match=r"outside its range \[0.1, 1000.0\]"):
        FusionParams(output_rate_hz=0.0)
    with pytest.raises(ValueError, match="unknown fusion parameter 'no_such'"):
        FusionParams(no_such=1.0)
    with pytest.raises(ValueError, match="list of 3 finite numbers"):
        FusionParams(lever_arm_m=[0.0, float("nan"), 0.0])
    with pytest.raises(ValueError, match="true/false"):
        FusionParams(nhc_enabled=1)
    with pytest.raises(ValueError, match="must be finite"):
        FusionParams(accel_noise_density=float("inf"))
    with pytest.raises(ValueError, match="'datum'"):
        FusionParams(datum="40.1, abc, 3")
    with pytest.raises(ValueError, match="out of range"):
        parse_datum("95, 0, 0")


def test_params_datum():
    assert FusionParams().datum_lla is None
    assert FusionParams(datum="40.0966916, -105.1471665, 1580.05").datum_lla == pytest.approx(
        (40.0966916, -105.1471665, 1580.05))
