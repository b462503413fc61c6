"""fgposer.config: one strict reader for every TOML config, errors naming the file and key."""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from fgposer.body import Skeleton
from fgposer.config import (
    MISSING,
    ConfigError,
    ConfigTable,
    available_configs,
    config_dir,
    config_path,
    dataclass_from_table,
    load_config,
    load_toml,
)
from fgposer.estimator.methods import METHODS, available_methods, load_method
from fgposer.factors.weights import load_factor_weights
from fgposer.imu import available_sensor_layouts, load_sensor_layout
from fgposer.io.camera_rig import load_camera_rig
from fgposer.sim.noise import available_noise_profiles, load_noise_profile
from fgposer.sim.retarget import load_mapping


def write(tmp_path: Path, text: str, name: str = "c.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def message(call, *args, **kwargs) -> str:
    with pytest.raises(ConfigError) as info:
        call(*args, **kwargs)
    return str(info.value)


# --------------------------------------------------------------------------- the reader


def test_kinds_are_exact():
    t = ConfigTable({"i": 3, "f": 2, "b": True, "s": "x", "l": [1], "d": {}}, "f.toml")
    assert t.get("i", int) == 3
    value = t.get("f", float)
    assert value == 2.0 and type(value) is float
    assert t.get("b", bool) is True
    assert t.get("s", str) == "x"
    assert t.get("l", list) == [1] and t.get("d", dict) == {}
    t.finish()
    bad = {"i": True, "j": 1.5, "f": False, "b": 1, "s": 3, "n": float("nan")}
    t = ConfigTable(bad, "f.toml")
    assert message(t.get, "i", int) == "f.toml: i: expected an integer, got true"
    assert message(t.get, "j", int) == "f.toml: j: expected an integer, got 1.5"
    assert message(t.get, "f", float) == "f.toml: f: expected a number, got false"
    assert message(t.get, "b", bool) == "f.toml: b: expected true or false, got 1"
    assert message(t.get, "s", str) == "f.toml: s: expected a string, got 3"
    assert message(t.get, "n", float) == "f.toml: n: expected a finite number, got nan"


def test_defaults_missing_choices_minimum():
    t = ConfigTable({"k": "c", "n": -1}, "f.toml", "sec")
    assert t.get("absent", int, 7) == 7
    assert t.get("absent2", str, None) is None
    assert message(t.get, "required", int) == (
        "f.toml: [sec]: missing key 'required'; expected an integer")
    assert message(t.get, "k", str, choices=("a", "b")) == (
        "f.toml: [sec] k: expected one of 'a', 'b', got 'c'")
    assert message(t.get, "n", int, minimum=0) == (
        "f.toml: [sec] n: expected an integer >= 0, got -1")
    assert t.get("n", float) == -1.0
    assert message(t.get, "n", float, minimum=0, expected="a rate") == (
        "f.toml: [sec] n: expected a rate, got -1")
    assert MISSING is not None and repr(MISSING) == "MISSING"


def test_numbers_have_a_shape():
    t = ConfigTable({"K": [[1, 0.5], [0, 1]], "v": [1, 2, 3], "b": [1, True], "r": [[1, 2], [3]]},
                    "f.toml")
    np.testing.assert_array_equal(t.numbers("K", (2, 2)), [[1.0, 0.5], [0.0, 1.0]])
    assert t.numbers("v", (None,)).shape == (3,)
    assert message(t.numbers, "v", (2,)) == "f.toml: v: expected a list of 2 numbers, got [1, 2, 3]"
    assert message(t.numbers, "b", (2,)) == "f.toml: b: expected a list of 2 numbers, got [1, true]"
    assert message(t.numbers, "r", (2, 2)) == (
        "f.toml: r: expected 2 rows of 2 numbers, got [[1, 2], [3]]")
    assert t.numbers("absent", (3,), None) is None


def test_tables_and_finish():
    doc = {"camera": {"a": {"x": 1}, "b": 3}, "sensor": [{"name": "s"}, 4], "top": 1}
    t = ConfigTable(doc, "f.toml")
    assert message(t.subtables, "camera") == (
        "f.toml: [camera] b: expected a table [camera.b], got 3")
    entries = ConfigTable({"sensor": [{"name": "s", "segmnet": "x"}]}, "f.toml").tables("sensor")
    assert entries[0].get("name", str) == "s"
    entries[0].get("segment", str, None)
    assert message(entries[0].finish) == (
        "f.toml: [[sensor]] number 1: unknown key 'segmnet' (did you mean 'segment'?); "
        "expected 'name', 'segment'")
    assert message(t.tables, "sensor") == "f.toml: [[sensor]] number 2: expected a table, got 4"
    assert message(ConfigTable({}, "f.toml").subtables, "camera", required=True) == (
        "f.toml: expected at least one [camera.<name>] table")
    empty = ConfigTable({}, "f.toml").table("imu", {})
    assert isinstance(empty, ConfigTable) and empty.where("rate_hz") == "f.toml: [imu] rate_hz"
    t = ConfigTable({"a": 1, "zz": 2, "yy": 3}, "f.toml")
    t.get("a", int)
    assert message(t.finish) == "f.toml: unknown keys 'zz', 'yy'; expected 'a'"
    assert message(ConfigTable, 3, "f.toml") == "f.toml: expected a table, got 3"


def test_errors_are_value_errors_and_the_class_can_be_chosen():
    class MyError(ValueError):
        pass

    assert issubclass(ConfigError, ValueError)
    t = ConfigTable({"sub": {"k": "x"}}, "f.toml", error=MyError)
    with pytest.raises(MyError, match=r"^f.toml: \[sub\] k: expected an integer, got 'x'$"):
        t.table("sub").get("k", int)


def test_load_toml_names_the_file(tmp_path):
    assert message(load_toml, tmp_path / "none.toml") == f"{tmp_path / 'none.toml'}: file not found"
    bad = write(tmp_path, "a = [\n")
    assert message(load_toml, bad).startswith(f"{bad}: invalid TOML: ")
    assert message(load_toml, tmp_path) == f"{tmp_path}: expected a TOML file, got a folder"
    assert load_config(write(tmp_path, "a = 1\n")).get("a", int) == 1


@dataclass(frozen=True)
class _Inner:
    flag: bool = True
    count: int = 2
    scale: float = 1.0


@dataclass(frozen=True)
class _Outer:
    label: str
    inner: _Inner = field(default_factory=_Inner)


def test_dataclass_from_table_follows_the_field_types():
    out = dataclass_from_table(_Outer, {"label": "x", "inner": {"count": 3, "scale": 2}}, "d.toml")
    assert out == _Outer("x", _Inner(count=3, scale=2.0))
    assert type(out.inner.scale) is float
    assert message(dataclass_from_table, _Outer, {"inner": {}}, "d.toml") == (
        "d.toml: missing key 'label'; expected a string")
    cases = {
        "count = 2.5": "[inner] count: expected an integer >= 0, got 2.5",
        "count = true": "[inner] count: expected an integer >= 0, got true",
        "scale = -1.0": "[inner] scale: expected a number >= 0, got -1.0",
        "scale = 'big'": "[inner] scale: expected a number >= 0, got 'big'",
        "flag = 1": "[inner] flag: expected true or false, got 1",
        "flags = true": "[inner]: unknown key 'flags' (did you mean 'flag'?); expected 'flag', "
                        "'count', 'scale'",
    }
    import tomllib

    for text, expected in cases.items():
        doc = {"label": "x", "inner": tomllib.loads(text)}
        assert message(dataclass_from_table, _Outer, doc, "d.toml") == f"d.toml: {expected}"
    base = _Outer("y", _Inner(flag=False, count=5))
    kept = dataclass_from_table(_Outer, ConfigTable({"inner": {"scale": 3}}, "d.toml"), base=base)
    assert kept == _Outer("y", _Inner(flag=False, count=5, scale=3.0))


# --------------------------------------------------------------------------- method presets


def test_the_measured_cases_are_one_line_errors_naming_the_file_and_key(tmp_path):
    for text, expected in {
        'lag = "ten"': "lag: expected an integer >= 1, got 'ten'",
        "lag = 10.7": "lag: expected an integer >= 1, got 10.7",
        "lag = 0": "lag: expected an integer >= 1, got 0",
        "max_iterations = true": "max_iterations: expected an integer >= 1, got true",
        "relative_tolerance = -1e-3": "relative_tolerance: expected a number >= 0, got -0.001",
        "updates_per_frame = 1.0": "updates_per_frame: expected an integer >= 1, got 1.0",
        'backend = "window"': "backend: expected one of 'per-frame', 'fixed-lag', got 'window'",
        'solver = "isam2"': "solver: expected one of 'lm', 'lbfgs' for the per-frame backend, "
                            "got 'isam2'",
        "name = 3": "name: expected a string, got 3",
        "lagg = 10": "unknown key 'lagg' (did you mean 'lag'?); expected 'name', 'backend', "
                     "'solver', 'lag', 'max_iterations', 'relative_tolerance', "
                     "'relinearize_threshold', 'updates_per_frame', 'imu_world_yaw_sigma_deg', "
                     "'imu_world_yaw_drift_deg_per_sqrt_s', 'terms'",
    }.items():
        path = write(tmp_path, text + "\n", "m.toml")
        got = message(load_method, path)
        assert got == f"{path}: {expected}", text
        assert "\n" not in got


def test_a_typo_in_a_config_file_is_blamed_on_that_file(tmp_path):
    config = write(tmp_path, "[keypoints]\nlamm = 0.1\n", "best.toml")
    got = message(load_method, "full", config=config)
    assert got.startswith(f"{config}: [keypoints]: unknown key 'lamm' (did you mean 'lam'?); "
                          f"expected 'enabled', 'lam', ")
    assert "full.toml" not in got
    config.write_text("[keypoint]\nlam = 0.1\n")
    assert message(load_method, "full", config=config).startswith(
        f"{config}: unknown key 'keypoint' (did you mean 'keypoints'?); expected 'orientation', ")
    config.write_text("[keypoints]\nlam = -0.1\n")
    assert message(load_method, "full", config=config) == (
        f"{config}: [keypoints] lam: expected a number >= 0, got -0.1")
    config.write_text("[keypoints]\nadaptive = 1\n")
    assert message(load_method, "fixed-lag", config=config) == (
        f"{config}: [keypoints] adaptive: expected true or false, got 1")
    assert message(load_factor_weights, config) == (
        f"{config}: [keypoints] adaptive: expected true or false, got 1")


def test_a_typo_in_a_preset_terms_table_is_blamed_on_the_preset(tmp_path):
    preset = write(tmp_path, "[terms.keypoints]\nadaptiv = false\n", "preset.toml")
    assert message(load_method, preset).startswith(
        f"{preset}: [terms.keypoints]: unknown key 'adaptiv' (did you mean 'adaptive'?); ")
    preset.write_text("[terms.contacts]\nenabled = false\n")
    assert message(load_method, preset).startswith(
        f"{preset}: [terms]: unknown key 'contacts' (did you mean 'contact'?); ")
    preset.write_text("terms = 3\n")
    assert message(load_method, preset) == f"{preset}: terms: expected a table [terms], got 3"


def test_config_layers_apply_in_order(tmp_path):
    preset = write(tmp_path, "lag = 4\n[terms.keypoints]\nlam = 0.25\nadaptive = false\n",
                   "preset.toml")
    config = write(tmp_path, "[keypoints]\nlam = 1\n", "best.toml")
    method = load_method(preset, config=config)
    shipped = load_factor_weights()
    assert method.lag == 4 and method.name == "preset"
    assert method.weights.keypoints.lam == 1.0 and type(method.weights.keypoints.lam) is float
    assert method.weights.keypoints.adaptive is False
    assert method.weights.keypoints.scale_px == shipped.keypoints.scale_px
    assert method.weights.rom == shipped.rom
    assert load_method(preset, lag=9).lag == 9


def test_methods_are_discovered():
    names = sorted(p.stem for p in config_dir("methods").glob("*.toml"))
    assert available_methods() == names == available_configs("methods")
    assert METHODS == tuple(names)
    assert {"imu-only", "no-contact", "full-w1", "full", "fixed-lag"} <= set(names)
    for name in names:
        assert load_method(name).name == name
    with pytest.raises(ValueError, match=r"unknown method 'fulll'; expected one of "
                                         + ", ".join(names) + " or a method TOML file"):
        load_method("fulll")
    assert available_configs("no-such-folder") == []


def test_shipped_presets_keep_their_values():
    fixed = load_method("fixed-lag")
    assert (fixed.backend, fixed.solver, fixed.lag, fixed.updates_per_frame) == (
        "fixed-lag", "isam2", 10, 1)
    assert fixed.relinearize_threshold == 0.05 and fixed.max_iterations == 20
    # the window's own terms: the pelvis accelerometer and the learned pose prior
    assert fixed.weights.imu_acceleration.enabled is True
    assert fixed.weights.imu_acceleration.sensors == "pelvis"
    assert fixed.weights.pose_prior.enabled is True and fixed.weights.pose_prior.lam == 0.01
    full = load_method("full")
    assert (full.backend, full.solver, full.relative_tolerance) == ("per-frame", "lm", 1e-3)
    assert full.weights.pose_prior.enabled is False  # the paper's cost, as the reference
    assert load_method("full-w1").weights.keypoints.adaptive is False
    imu_only = load_method("imu-only").weights
    assert not imu_only.keypoints.enabled and not imu_only.contact.enabled
    assert imu_only.anchor.enabled
    assert not load_method("no-contact").weights.contact.enabled


# --------------------------------------------------------------------------- the other readers


def test_sensor_layouts(tmp_path):
    assert available_sensor_layouts() == available_configs("sensors")
    assert {"totalcapture13", "sparse6"} <= set(available_sensor_layouts())
    for name in available_sensor_layouts():
        assert load_sensor_layout(name).name == name
    path = write(tmp_path, '[[sensor]]\nname = "a"\nsegment = "pelvis"\ncolour = "red"\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: [[sensor]] number 1: unknown key 'colour'; expected 'name', 'segment'")
    path.write_text('refrence = "a"\n[[sensor]]\nname = "a"\nsegment = "pelvis"\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: unknown key 'refrence' (did you mean 'reference'?); expected 'name', "
        f"'reference', 'sensor'")
    path.write_text('[[sensor]]\nname = "a"\nsegment = 3\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: [[sensor]] number 1 segment: expected a body segment name, got 3")
    path.write_text('[[sensor]]\nname = "a"\nsegment = "pelvis"\n'
                    '[[sensor]]\nname = "b"\nsegment = "pelvis"\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: [[sensor]] 'b' segment: sensor 'a' is on 'pelvis' already; expected one "
        f"sensor per segment")
    path.write_text('reference = "z"\n[[sensor]]\nname = "a"\nsegment = "pelvis"\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: reference: expected one of the sensors ['a'], got 'z'")
    path.write_text('name = "x"\n')
    assert message(load_sensor_layout, path) == (
        f"{path}: missing key 'sensor'; expected a list of [[sensor]] tables")
    with pytest.raises(ValueError, match="unknown sensor layout 'none'"):
        load_sensor_layout("none")


def test_noise_profiles(tmp_path):
    assert available_noise_profiles() == available_configs("noise")
    assert {"clean", "realistic", "harsh"} <= set(available_noise_profiles())
    for name in available_noise_profiles():
        assert load_noise_profile(name).name == name
    for text, expected in {
        "[imu]\ntilt_noise = 0.3\n": "[imu]: unknown key 'tilt_noise' (did you mean "
                                      "'tilt_noise_deg'?); expected 'rate_hz', ",
        "[keypoint]\nswap_rate = 0.1\n": "unknown key 'keypoint' (did you mean 'keypoints'?); "
                                         "expected 'name', 'imu', 'keypoints'",
        "[keypoints]\nswap_rate = true\n": "[keypoints] swap_rate: expected a number >= 0, "
                                           "got true",
        "[keypoints]\nswap_rate = 1.5\n": "[keypoints] swap_rate: expected a probability in "
                                          "[0, 1], got 1.5",
        "[imu]\nrate_hz = 0\n": "[imu] rate_hz: expected a positive rate, got 0.0",
        "imu = 3\n": "imu: expected a table [imu], got 3",
    }.items():
        path = write(tmp_path, text)
        assert message(load_noise_profile, path).startswith(f"{path}: {expected}"), text
    with pytest.raises(ValueError, match="unknown noise profile 'loud'; expected one of "):
        load_noise_profile("loud")


def test_camera_rig(tmp_path):
    good = ("[camera.c]\nwidth_px = 640\nheight_px = 480\n"
            "K = [[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]]\n"
            "dist = [0.0, 0.0, 0.0, 0.0, 0.0]\nrvec_cam_world = [0, 0, 0]\n"
            "t_cam_world = [0.0, 0.0, 3.0]\n")
    assert load_camera_rig(write(tmp_path, good))[0].name == "c"
    assert len(load_camera_rig(config_path("cameras/lab4.toml"))) == 4
    for text, expected in {
        good + "fx = 500.0\n": "[camera.c]: unknown key 'fx'; expected ",
        "descrption = 'x'\n" + good: "unknown key 'descrption' (did you mean 'description'?)",
        good.replace("height_px = 480", "height_px = true"):
            "[camera.c] height_px: expected an integer, got true",
        good.replace("[0.0, 0.0, 3.0]", "[0.0, 0.0, '3']"):
            "[camera.c] t_cam_world: expected a list of 3 numbers, got [0.0, 0.0, '3']",
    }.items():
        path = write(tmp_path, text)
        assert message(load_camera_rig, path).startswith(f"{path}: {expected}"), text


def test_mapping(tmp_path):
    path = write(tmp_path, '[joints]\nspine2 = "chest"\nl_hip = "Thigh"\n')
    assert load_mapping(path) == {"spine2": "chest", "l_hip": "Thigh"}
    assert list(load_mapping(path)) == ["spine2", "l_hip"]  # the file's order
    for text, expected in {
        '[joints]\nl_hipp = "Thigh"\n': "[joints]: unknown key 'l_hipp' (did you mean 'l_hip'?)",
        '[joints]\nl_hip = 3\n': "[joints] l_hip: expected a BVH joint name (\"TheirName\"), "
                                 "got 3",
        '[joint]\nl_hip = "Thigh"\n': "missing key 'joints'; expected a table [joints]",
        '[joints]\nl_hip = "T"\n[extra]\n': "unknown key 'extra'; expected 'joints'",
    }.items():
        path = write(tmp_path, text)
        assert message(load_mapping, path).startswith(f"{path}: {expected}"), text


def _rom_text() -> str:
    return config_path("rom.toml").read_text()


def test_rom_table(tmp_path):
    shipped = Skeleton.from_height(1.75)
    same = Skeleton.from_height(1.75, rom=write(tmp_path, _rom_text(), "rom.toml"))
    np.testing.assert_array_equal(same.rom_rad, shipped.rom_rad)
    for extra, expected in {
        "\n[kne]\nflexion = [0, 1]\n": "unknown key 'kne' (did you mean 'knee'?)",
        "\n[l_knee]\nflexon = [0, 1]\n": "[l_knee]: unknown key 'flexon' (did you mean "
                                         "'flexion'?); expected 'flexion'",
        "\n[l_knee]\nflexion = [0, true]\n": "[l_knee] flexion: expected [min_deg, max_deg], "
                                             "got [0, true]",
        "\n[l_knee]\nflexion = [10, 0]\n": "[l_knee] flexion: expected min < max, got [10, 0]",
    }.items():
        path = write(tmp_path, _rom_text() + extra, "rom.toml")
        assert message(Skeleton.from_height, 1.75, rom=path).startswith(f"{path}: {expected}")
    with pytest.raises(ConfigError, match=r"^ROM table: \[knee\]: unknown key 'bend'"):
        Skeleton.from_height(1.75, rom={**_full_rom(), "knee": {"flexion": [0, 1], "bend": 1}})


def _full_rom() -> dict:
    return load_toml(config_path("rom.toml"))
