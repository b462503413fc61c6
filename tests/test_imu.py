"""Sensor layouts shipped in configs/sensors/."""

import pytest

from fgposer.imu import load_sensor_layout


def test_totalcapture_layout():
    layout = load_sensor_layout("totalcapture13")
    assert len(layout) == 13
    assert layout.segments["l_foot"] == "l_ankle" and layout.segments["sternum"] == "spine3"
    assert len(layout.without("head")) == 12


def test_sparse_layout():
    layout = load_sensor_layout("sparse6")
    assert set(layout.segments.values()) == {
        "l_elbow", "r_elbow", "l_knee", "r_knee", "head", "pelvis"}


def test_bad_layout_files(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('[[sensor]]\nname = "a"\nsegment = "l_fot"\n')
    with pytest.raises(ValueError,
                       match=r"mine.toml: \[\[sensor\]\] 'a' segment: unknown body segment"):
        load_sensor_layout(path)
    path.write_text('[[sensor]]\nname = "a"\n')
    with pytest.raises(ValueError, match=r"mine.toml: \[\[sensor\]\] number 1: missing key "
                                         r"'segment'"):
        load_sensor_layout(path)
    path.write_text("[[sensor]\n")
    with pytest.raises(ValueError, match="mine.toml: invalid TOML"):
        load_sensor_layout(path)
    with pytest.raises(ValueError, match="unknown sensor layout 'none'; expected one of "
                                         "sparse6, totalcapture13 or a sensor layout TOML file"):
        load_sensor_layout("none")
