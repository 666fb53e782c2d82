"""Scenario files: bundled ones validate; every kind of bad input gets a clear error."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from typer.testing import CliRunner

from mrptree.cli import app
from mrptree.errors import ScenarioError
from mrptree.scenario import bundled_scenarios, load_scenario

runner = CliRunner()
BUNDLED = bundled_scenarios()


@pytest.mark.parametrize("name", sorted(BUNDLED))
def test_bundled_scenarios_validate(name):
    sc = load_scenario(name)
    assert sc.name == name
    res = runner.invoke(app, ["check", name])
    assert res.exit_code == 0, res.output
    assert "ok" in res.output


def test_examples_match_bundled():
    root = Path(__file__).resolve().parents[1] / "examples"
    for name, path in BUNDLED.items():
        assert (root / f"{name}.toml").read_text() == path.read_text()


def _base_text() -> str:
    return BUNDLED["sar_1uav_4ugv"].read_text()


# (description, edit of the TOML text, expected field, expected words)
BAD = [
    ("wrong type", lambda s: s.replace("seed = 1", 'seed = "one"'), "seed", "integer"),
    ("missing field", lambda s: s.replace('name = "sar_1uav_4ugv"\n', ""), "name", "missing"),
    (
        "unknown key",
        lambda s: s.replace("[timing]\n", "[timing]\nspeed_of_light = 3\n"),
        "timing.speed_of_light",
        "unknown key",
    ),
    ("NaN", lambda s: s.replace("cycle_s = 0.1", "cycle_s = nan"), "timing.cycle_s", "finite"),
    (
        "negative radius",
        lambda s: s.replace("radius_m = 2.0", "radius_m = -2.0"),
        "groups[1].radius_m",
        "greater than 0",
    ),
    (
        "start inside an obstacle",
        lambda s: s.replace("start = [6.000, 6.000, 1.0]", "start = [15.0, 23.0, 1.0]"),
        "robots[0].start",
        "inside an obstacle",
    ),
    (
        "start outside the workspace",
        lambda s: s.replace("start = [6.000, 6.000, 1.0]", "start = [45.0, 6.0, 1.0]"),
        "robots[0].start",
        "outside the workspace",
    ),
    (
        "goal outside the workspace",
        lambda s: s.replace("center_m = [6.0, 6.0]", "center_m = [60.0, 6.0]"),
        "mission.stages[1].goal.center_m",
        "outside the workspace",
    ),
    (
        "overlapping starts",
        lambda s: s.replace("start = [21.000, 35.000]", "start = [23.0, 33.4]"),
        "robots[2].start",
        "overlaps robot",
    ),
    (
        "unknown group",
        lambda s: s.replace('group = "air"', 'group = "sky"'),
        "robots[0].group",
        "unknown group",
    ),
    (
        "unknown model parameter",
        lambda s: s.replace('group = "air"\n', 'group = "air"\nmodel = { masss_kg = 1.0 }\n'),
        "robots[0].model.masss_kg",
        "unknown parameter",
    ),
    ("not TOML", lambda s: s + "\n[[[broken\n", "", "not valid TOML"),
]


@pytest.mark.parametrize("desc,edit,field,words", BAD, ids=[b[0] for b in BAD])
def test_bad_scenario_rejected_clearly(tmp_path, desc, edit, field, words):
    text = edit(_base_text())
    assert text != _base_text(), f"edit for {desc!r} did not apply"
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as ei:
        load_scenario(path)
    msg = str(ei.value)
    assert str(path) in msg
    assert field in msg
    assert words in msg
    res = runner.invoke(app, ["check", str(path)])
    assert res.exit_code == 2
    assert "Traceback" not in res.output


def test_bad_scenario_exit_code_2_without_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(_base_text().replace("cycle_s = 0.1", "cycle_s = nan"))
    proc = subprocess.run(
        [sys.executable, "-m", "mrptree.cli", "check", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr + proc.stdout
    assert "timing.cycle_s" in proc.stderr and str(path) in proc.stderr


def test_unknown_scenario_name():
    res = runner.invoke(app, ["check", "no_such_scenario"])
    assert res.exit_code == 2
    assert "sar_1uav_4ugv" in res.output  # lists what is available


def test_yaml_scenario_numbers_are_numbers(tmp_path):
    yaml = pytest.importorskip("yaml")
    import tomllib

    data = tomllib.loads(_base_text())
    data["timing"]["control_dt_s"] = "1e-2"  # written as a bare 1e-2 below
    text = yaml.safe_dump(data).replace("'1e-2'", "1e-2")
    path = tmp_path / "s.yaml"
    path.write_text(text)
    sc = load_scenario(path)
    assert sc.timing.control_dt_s == 0.01
