"""Configs: every kind of mistake gets one clear line naming the key; the reference page is
generated from the schema and checked in."""
import subprocess
import sys
from pathlib import Path

import pytest

from granular.config import ConfigError, load_config, reference_page

ROOT = Path(__file__).resolve().parents[1]


def base():
    return {
        "dim": 2,
        "bodies": [{"kind": "lattice", "count": 10, "radius": 0.05}],
        "container": {"kind": "box", "lower": [0, 0], "upper": [1, 1]},
        "run": {"step_size": 0.01, "duration": 0.1},
    }


def test_defaults_are_filled_in_and_typed():
    config = load_config(base())
    assert config["run"]["cone_facets"] == 8
    assert config["run"]["solver"]["name"] == "auto"
    assert config["run"]["solver"]["tolerance"] is None      # the chosen solver's own
    assert config["output"]["frame_interval"] == pytest.approx(0.01)  # at least one step
    assert config["materials"][0]["name"] == "default"
    assert config["bodies"][0]["size"] == {**config["bodies"][0]["size"], "distribution": "mono",
                                           "value": 0.05}
    assert config["bodies"][0]["region"]["upper"] == [1.0, 1.0]


@pytest.mark.parametrize("override, message", [
    ("run.step_size=-0.1", "run.step_size: got -0.1; expected a number > 0"),
    ("run.step_size=fast", "run.step_size: got 'fast'; expected a number > 0"),
    ("run.cone_facets=2", "run.cone_facets: got 2; expected a whole number >= 3"),
    ("run.colour=red", "run.colour: unknown key; valid keys here: "),
    ("dim=4", "dim: got 4; expected 2 or 3"),
    ("container.upper=[1, 1, 1]", "container.upper: got [1, 1, 1]; expected 2 numbers"),
    ("bodies.0.material=steel", "bodies.0.material: unknown material 'steel'; defined: "),
    ("bodies.0.kind=cloud", "bodies.0.kind: got 'cloud'; expected one of 'lattice'"),
    ("bodies.3.count=5", "--set bodies.3: no list entry 3"),
    ("drive.kind=sinusoidal", "drive.amplitude: give exactly one of drive.amplitude and "
                              "drive.gamma"),
    ("run.duration=0.001", "run.duration: got 0.001; must be at least one step"),
    ("materials=[{friction: 0.3}]", "materials.0.name: missing"),
    ("output.vtk=maybe", "output.vtk: got 'maybe'; expected true or false"),
    ("drive={kind: sinusoidal, gamma: 2, frequency: 1e200}",
     "drive.frequency: got 1e+200 Hz; a period must span at least 2 steps"),
    ("run", "--set 'run': expected KEY=VALUE"),
])
def test_each_mistake_names_the_key_and_what_is_valid(override, message):
    with pytest.raises(ConfigError) as error:
        load_config(base(), [override])
    assert str(error.value).startswith(message), str(error.value)
    assert "\n" not in str(error.value)


def test_missing_required_key():
    data = base()
    del data["run"]["step_size"]
    with pytest.raises(ConfigError, match=r"^run\.step_size: missing; expected a number > 0"):
        load_config(data)


def test_bad_yaml_names_the_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("dim: 2\nbodies: [\n  - kind: lattice\n")
    with pytest.raises(ConfigError, match=r"broken.yaml: not valid YAML at line \d+"):
        load_config(path)


def test_cli_gives_one_line_and_starts_no_run(tmp_path):
    out = tmp_path / "run"
    result = subprocess.run([sys.executable, "-m", "granular.cli", "run",
                             str(ROOT / "configs" / "brazil_nut_2d.yaml"), "--out", str(out),
                             "--set", "run.step_size=0"], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 2
    assert result.stderr.strip() == "granular: run.step_size: got 0; expected a number > 0"
    assert not out.exists()


def test_reference_page_is_generated_from_the_schema():
    page = (ROOT / "docs" / "config.md").read_text()
    assert page == reference_page(), "docs/config.md is stale: granular config-reference > docs/config.md"
    for key in ("`run.step_size`", "`drive.gamma`", "`bodies[].size.distribution`",
                "`output.frame_interval`"):
        assert key in page


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "configs").glob("*.yaml")))
def test_shipped_configs_are_valid(name):
    load_config(ROOT / "configs" / name)


def test_exponent_without_dot_is_a_number():
    """PyYAML (YAML 1.1) would read 1e-4 as a string; configs and --set read it as a number."""
    config = load_config(base(), ["run.solver.tolerance=1e-4"])
    assert config["run"]["solver"]["tolerance"] == 1e-4
