"""`mwcv sysid-excite` and `mwcv sysid`: same seed -> same bag; the loop recovers the plant."""
import json

import numpy as np
import pytest
import yaml

from mwcv_bringup.cli import main
from mwcv_msgs_py import contract as C
from mwcv_msgs_py.bag import bag_info, read_messages, typestore
from mwcv_msgs_py.plant_model import WHEELS, PlantModel


def _raw(bag):
    """Every message of a bag, serialised again (byte-exact comparison of the content)."""
    ts = typestore()
    return [(topic, t, bytes(ts.serialize_cdr(m, typ))) for topic, typ, t, m in read_messages(bag)]


def test_same_seed_gives_the_same_bag_with_all_sensors(tmp_path):
    args = ["sysid-excite", "--duration", "6", "--all-sensors", "--truth-rate", "10"]
    assert main([*args, "--out", str(tmp_path / "a"), "--seed", "3"]) == 0
    assert main([*args, "--out", str(tmp_path / "b"), "--seed", "3"]) == 0
    assert main([*args, "--out", str(tmp_path / "c"), "--seed", "4"]) == 0
    a, b, c = _raw(tmp_path / "a"), _raw(tmp_path / "b"), _raw(tmp_path / "c")
    assert a == b
    assert len(a) == len(c) and a != c
    info = bag_info(tmp_path / "a")["topics"]
    assert info[C.IMU.name]["count"] == 600 and info[C.COMPASS.name]["count"] == 120
    assert info[C.GNSS_RAW.name]["count"] == 6 and info[C.GPS_FIX.name]["count"] == 6
    assert info[C.WHEEL_CMD.name]["count"] == 120


def test_excite_then_sysid_recovers_the_plant_and_writes_its_yaml(tmp_path, capsys):
    params = tmp_path / "fast.yaml"  # a 20 Hz plant: exact ZOH steps, 10x fewer of them
    params.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"rate_hz": 20.0}}}))
    bag, out = tmp_path / "bag", tmp_path / "model.yaml"
    assert main(["sysid-excite", "--out", str(bag), "--duration", "300", "--seed", "1",
                 "--params", str(params)]) == 0
    capsys.readouterr()
    assert main(["sysid", str(bag), "--out", str(out), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["fits_percent"]["oe"]["miso"] > 95.0
    p = yaml.safe_load(out.read_text())["/**"]["ros__parameters"]
    model = PlantModel({w: (p[f"tf_{w}_num"], p[f"tf_{w}_den"]) for w in WHEELS})
    assert np.allclose(model.dc_gains(), PlantModel().dc_gains(), rtol=0.05)
    # the compass bias (1 deg default) is the identified output offset
    assert rep["offset_deg"] == pytest.approx(1.0, abs=0.3)
    assert main(["sysid", str(bag), "--out", str(tmp_path / "m2.yaml")]) == 0
    text = capsys.readouterr().out
    assert "TF (OE)" in text and "MISO" in text and "ARMAX" in text


def test_cli_errors_are_clear(tmp_path, capsys):
    assert main(["sysid", str(tmp_path / "nope"), "--out", str(tmp_path / "m.yaml")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(["sysid", str(tmp_path / "nope"), "--out", "m.yaml", "--orders", "nk=2"]) == 2
    assert "nk = 1" in capsys.readouterr().err
    assert main(["sysid-excite", "--out", str(tmp_path / "x"), "--amplitude", "5"]) == 2
    assert "actuator limit" in capsys.readouterr().err
