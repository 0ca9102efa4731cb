"""Config schema: loading, every class of error message, overrides and round trip."""

import json

import pytest
import yaml

from dempore_warp.config import (
    Config,
    ConfigError,
    apply_override,
    config_from_dict,
    config_to_dict,
    describe,
    load_config,
)


def write_yaml(tmp_path, text, name="run.yaml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def error_of(d, overrides=()):
    with pytest.raises(ConfigError) as info:
        config_from_dict(d, overrides)
    return str(info.value)


def test_yaml_with_defaults(tmp_path):
    path = write_yaml(tmp_path, "name: demo\ndem:\n  dt: 5e-8\n  damping: 0.1\n")
    cfg = load_config(path)
    assert cfg.name == "demo"
    assert cfg.dem.dt == 5e-8 and isinstance(cfg.dem.dt, float)  # PyYAML gives the string "5e-8"
    assert cfg.dem.damping == 0.1
    assert cfg.dem.young_modulus == 16.8e9
    assert cfg.specimen == Config().specimen
    assert cfg.uniaxial.moving_plate == "top"
    assert cfg.run_dir().as_posix() == "runs/demo"


def test_empty_yaml_is_an_error_and_an_empty_dict_all_defaults(tmp_path):
    for text in ("", "# a comment\n"):
        with pytest.raises(ConfigError, match="is empty"):
            load_config(write_yaml(tmp_path, text))
    assert config_from_dict({}) == Config()


def test_duplicate_yaml_key_is_refused_with_its_lines(tmp_path):
    with pytest.raises(ConfigError, match=r"key 'seed' is given twice \(lines 3 and 5\)"):
        load_config(write_yaml(tmp_path, "specimen:\n  kind: mortar\n  seed: 1\n  porosity: 0.05\n  seed: 2\n"))
    with pytest.raises(ConfigError, match="key 'a' is given twice"):
        load_config(write_yaml(tmp_path, "name: x\nuniaxial: {a: 1, a: 2}\n"))


def test_int_for_float_field_is_converted():
    cfg = config_from_dict({"dem": {"density": 2600, "young_modulus": "1.5e10"}})
    assert cfg.dem.density == 2600.0 and isinstance(cfg.dem.density, float)
    assert cfg.dem.young_modulus == 1.5e10
    assert config_from_dict({"specimen": {"seed": 3.0}}).specimen.seed == 3


def test_unknown_top_level_key():
    msg = error_of({"nmae": "x"})
    assert "'nmae'" in msg and "did you mean 'name'" in msg
    assert (
        "name, test, device, precision, specimen, dem, uniaxial, network, fluid, flow, permeability, sorptivity, capillary, mechanics, load, output, allow_long"
        in msg
    )


def test_unknown_nested_key_with_suggestion():
    msg = error_of({"dem": {"dampng": 0.1}})
    assert "'dem.dampng'" in msg and "did you mean 'damping'" in msg
    assert "section 'dem'" in msg and "young_modulus" in msg


@pytest.mark.parametrize(
    "d, key, given, allowed",
    [
        ({"dem": {"damping": -0.1}}, "dem.damping", "got -0.1", "a number in [0, 1)"),
        ({"specimen": {"seed": "abc"}}, "specimen.seed", "got 'abc'", "an integer >= 0"),
        ({"specimen": {"seed": 1.5}}, "specimen.seed", "got 1.5", "an integer >= 0"),
        ({"dem": {"density": "abc"}}, "dem.density", "got 'abc'", "a number > 0"),
        ({"dem": {"density": True}}, "dem.density", "got True", "a number > 0"),
        ({"dem": {"dt": [1, 2]}}, "dem.dt", "got [1, 2]", "a number > 0 or null"),
        ({"output": {"vtk": "yes please"}}, "output.vtk", "got 'yes please'", "true or false"),
        ({"name": 12}, "name", "got 12", "letters, digits"),
        ({"specimen": {"d_min": -1}}, "specimen.d_min", "got -1", "a number > 0"),
        ({"specimen": {"porosity": 0}}, "specimen.porosity", "got 0", "a number in (0, 1)"),
        ({"specimen": {"porosity": 1}}, "specimen.porosity", "got 1", "a number in (0, 1)"),
        ({"specimen": {"porosity": 1.5}}, "specimen.porosity", "got 1.5", "a number in (0, 1)"),
        ({"dem": {"dt_safety": 0}}, "dem.dt_safety", "got 0", "a number in (0, 1]"),
        ({"dem": {"aggregate_strength_ratio": 0}}, "dem.aggregate_strength_ratio", "got 0", "a number > 0"),
        ({"dem": {"itz_strength_ratio": "weak"}}, "dem.itz_strength_ratio", "got 'weak'", "a number > 0"),
        ({"test": "shear"}, "test", "got 'shear'", "one of 'uniaxial'"),
        ({"precision": "float16"}, "precision", "got 'float16'", "one of 'float32', 'float64'"),
        ({"uniaxial": {"moving_plate": "left"}}, "uniaxial.moving_plate", "got 'left'", "one of 'top', 'both'"),
        ({"device": "gpu"}, "device", "got 'gpu'", "'cpu', 'cuda' or 'cuda:N'"),
        ({"device": "cuda:x"}, "device", "got 'cuda:x'", "'cpu', 'cuda' or 'cuda:N'"),
        ({"specimen": {"d_min": 1e-3}}, "specimen.d_min", "got 0.001", "a number < specimen.d_max = 0.00075"),
        ({"specimen": {"d_min": 5e-4, "d_max": 5e-4}}, "specimen.d_min", "got 0.0005", "< specimen.d_max"),
        ({"dem": "fast"}, "dem", "got 'fast'", "a mapping with keys young_modulus"),
    ],
)
def test_bad_value_names_key_value_and_allowed(d, key, given, allowed):
    msg = error_of(d)
    assert f"config key '{key}'" in msg
    assert given in msg
    assert allowed in msg


def test_number_with_unit_gets_si_hint():
    msg = error_of({"dem": {"cohesion": "4 MPa"}})
    assert "'dem.cohesion'" in msg and "got '4 MPa'" in msg and "a number >= 0" in msg
    assert "SI units only: write 4.0e6" in msg
    assert "write 2.5e-4" in error_of({"specimen": {"d_min": "0.25 mm"}})


def test_good_devices():
    for device in ("cpu", "cuda", "cuda:0", "cuda:3"):
        assert config_from_dict({"device": device}).device == device


def test_missing_file_names_key_and_paths_tried(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cfg").mkdir()
    path = write_yaml(tmp_path / "cfg", "specimen:\n  file: packings/none.csv\n")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    msg = str(info.value)
    assert "'specimen.file'" in msg and "got 'packings/none.csv'" in msg
    assert "existing file" in msg
    assert str(tmp_path / "cfg" / "packings" / "none.csv") in msg
    assert str(tmp_path / "packings" / "none.csv") in msg


def test_relative_file_resolved_from_yaml_dir_then_cwd(tmp_path, monkeypatch):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "a.csv").write_text("x,y,r,phase,clump\n")
    (tmp_path / "b.csv").write_text("x,y,r,phase,clump\n")
    monkeypatch.chdir(tmp_path)
    cfg = load_config(write_yaml(tmp_path / "cfg", "specimen:\n  file: a.csv\n"))
    assert cfg.specimen.file == str((tmp_path / "cfg" / "a.csv").resolve())
    cfg = load_config(write_yaml(tmp_path / "cfg", "specimen:\n  file: b.csv\n"))
    assert cfg.specimen.file == str((tmp_path / "b.csv").resolve())


def test_overrides_parse_types(tmp_path):
    path = write_yaml(tmp_path, "specimen:\n  seed: 2\n")
    cfg = load_config(
        path, ["specimen.seed=7", "dem.dt=null", "device=cuda:0", "uniaxial.strain_rate=0.5", "output.vtk=true"]
    )
    assert cfg.specimen.seed == 7 and isinstance(cfg.specimen.seed, int)
    assert cfg.dem.dt is None
    assert cfg.device == "cuda:0"
    assert cfg.uniaxial.strain_rate == 0.5
    assert cfg.output.vtk is True
    cfg = config_from_dict({"dem": {"dt": None}}, ["dem.dt=5e-8"])
    assert cfg.dem.dt == 5e-8 and isinstance(cfg.dem.dt, float)


def test_override_does_not_touch_input_dict():
    d = {"specimen": {"seed": 2}}
    assert config_from_dict(d, ["specimen.seed=9"]).specimen.seed == 9
    assert d == {"specimen": {"seed": 2}}


def test_apply_override_builds_missing_sections():
    d = {}
    apply_override(d, "uniaxial.max_strain=1e-2")
    apply_override(d, "specimen.width = 0.02")
    assert d == {"uniaxial": {"max_strain": "1e-2"}, "specimen": {"width": 0.02}}


def test_unknown_override_path_errors():
    with pytest.raises(ConfigError, match=r"'specimen\.sed'.*did you mean 'seed'.*n_spheres"):
        apply_override({}, "specimen.sed=7")
    with pytest.raises(ConfigError, match=r"'dem\.damping' is a value, not a section"):
        apply_override({}, "dem.damping.x=1")
    with pytest.raises(ConfigError, match="expected KEY=VALUE"):
        apply_override({}, "dem.damping")
    msg = error_of({}, ["uniaxial.strain_rate=fast"])
    assert "'uniaxial.strain_rate'" in msg and "got 'fast'" in msg


def test_round_trip_through_yaml_and_json(tmp_path):
    (tmp_path / "p.csv").write_text("x,y,r,phase,clump\n")
    cfg = config_from_dict(
        {"name": "rt", "specimen": {"file": str(tmp_path / "p.csv")}, "dem": {"dt": None, "contact_moments": True}}
    )
    d = config_to_dict(cfg)
    assert config_from_dict(d) == cfg
    assert config_from_dict(yaml.safe_load(yaml.safe_dump(d))) == cfg
    assert config_from_dict(json.loads(json.dumps(d))) == cfg
    assert set(d) == {
        "name",
        "test",
        "device",
        "precision",
        "specimen",
        "dem",
        "uniaxial",
        "network",
        "fluid",
        "flow",
        "permeability",
        "sorptivity",
        "capillary",
        "mechanics",
        "load",
        "output",
        "allow_long",
        "scheduler",
    }


def test_listable_number_or_sweep():
    assert config_from_dict({"network": {"ch": [1, 2, "20"]}}).network.ch == [1.0, 2.0, 20.0]
    assert config_from_dict({"network": {"ch": 3}}).network.ch == 3.0
    assert config_from_dict({"sorptivity": {"map_times": 5}}).sorptivity.map_times == [5.0]
    assert "config key 'network.ch[1]': got -2, allowed: a number > 0, or a list of them" in error_of(
        {"network": {"ch": [1, -2]}}
    )
    assert "config key 'network.ch': got []" in error_of({"network": {"ch": []}})
    assert "permeability.outlet_pressure" in error_of({"permeability": {"outlet_pressure": 5e6}})


def test_describe_lists_every_key_with_doc():
    rows = {row["key"]: row for row in describe()}
    assert rows["dem.young_modulus"]["unit"] == "Pa"
    assert rows["dem.dt"]["type"] == "float | None" and rows["dem.dt"]["default"] == 5e-8
    assert rows["dem.damping"]["allowed"] == "a number in [0, 1)"
    assert all(row["doc"] for row in rows.values())
    assert len(rows) == len([k for k in _flat_keys(config_to_dict(Config()))])


def _flat_keys(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat_keys(v, f"{prefix}{k}.")
        else:
            yield prefix + k
