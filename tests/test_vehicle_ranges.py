"""Vehicle files against the ADS-DV DBC's signal ranges (issue 25, point 5): a value the bus
cannot carry fails at load, naming the file and the field, and through ``fsactors validate``
and ``fsactors start`` before anything starts."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from pydantic import ValidationError

from fsactors.configs import config_path
from fsactors.graph.spec import GraphSpec
from fsactors.hw.adsdv_codec import signal_range
from fsactors.vehicle import VehicleFileError, load_vehicle

ROOT = Path(__file__).resolve().parents[1]


def vehicle_file(tmp_path: Path, **over) -> Path:
    data = yaml.safe_load(config_path("vehicles/ads-dv.yaml").read_text())
    data.update(over)
    path = tmp_path / "car.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_the_ranges_come_from_the_dbc() -> None:
    assert signal_range("AI2VCU_Drive_R", "REAR_AXLE_TRQ_REQUEST") == (0, 195)
    assert signal_range("AI2VCU_Drive_F", "FRONT_MOTOR_SPEED_MAX") == (0, 4000)
    assert signal_range("AI2VCU_Steer", "STEER_REQUEST") == (-30, 30)
    with pytest.raises(KeyError):
        signal_range("AI2VCU_Steer", "NO_SUCH_SIGNAL")


def test_the_shipped_vehicle_loads() -> None:
    assert load_vehicle("ads-dv").axle_torque_max == 195.0


@pytest.mark.parametrize("field, value", [
    ("axle_torque_max", 300.0),
    ("motor_rpm_max", 4500.0),
    ("steer_max", math.radians(35.0)),
])
def test_a_value_past_the_dbc_range_fails_at_load_naming_file_and_field(tmp_path, field, value):
    path = vehicle_file(tmp_path, **{field: value})
    with pytest.raises(VehicleFileError, match=f"{path}: field '{field}' = .* outside"):
        load_vehicle(path)


def test_at_the_dbc_limits_it_loads(tmp_path) -> None:
    path = vehicle_file(tmp_path, axle_torque_max=195.0, motor_rpm_max=4000.0,
                        steer_max=math.radians(30.0) - 1e-9)
    assert load_vehicle(path).motor_rpm_max == 4000.0


@pytest.mark.parametrize("text, says", [
    ("mass: [1, 2]\n", "field 'mass'"),
    ("wheelbase: 1.5\nbogus: 1\n", "field 'bogus'"),
    ("- 1\n- 2\n", "top level must be a mapping"),
    ("a: [1,\n", "not a YAML file"),
])
def test_an_unusable_file_says_where(tmp_path, text, says) -> None:
    path = tmp_path / "car.yaml"
    path.write_text(text)
    with pytest.raises(VehicleFileError, match=f"{path}: .*{says}"):
        load_vehicle(path)


def test_the_graphs_vehicle_is_checked(tmp_path) -> None:
    path = vehicle_file(tmp_path, axle_torque_max=300.0)
    with pytest.raises(ValidationError, match="axle_torque_max"):
        GraphSpec(vehicle=str(path), nodes={})
    with pytest.raises(ValidationError, match="vehicle file not found"):
        GraphSpec(vehicle=str(tmp_path / "missing.yaml"), nodes={})
    assert GraphSpec(nodes={}).vehicle == "ads-dv"


@pytest.mark.parametrize("command", ["validate", "start"])
def test_the_cli_refuses_it_before_anything_starts(tmp_path, command) -> None:
    car = vehicle_file(tmp_path, axle_torque_max=300.0)
    graph = tmp_path / "graph.yaml"
    graph.write_text(yaml.safe_dump({
        "extends": str(ROOT / "fsactors" / "configs" / "missions" / "skidpad.yaml"),
        "vehicle": str(car),
    }))
    args = [str(graph)] if command == "validate" else \
        ["--graph", str(graph), "--out", str(tmp_path / "run")]
    r = subprocess.run([sys.executable, "-m", "fsactors.cli", command, *args], cwd=ROOT,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    said = r.stdout + r.stderr
    assert f"{car}: field 'axle_torque_max' = 300.0 is outside [0, 195]" in said
    assert "Traceback" not in said and not (tmp_path / "run").exists()
