"""Every YAML file the product reads goes through the one strict reader (offboard.config.schema):
a key given twice is refused, and the error names the file, the key's dotted path and the line."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from offboard.app import cmd_calibrate
from offboard.app.cli import main
from offboard.config.errors import ConfigError
from offboard.config.gains import load_gains
from offboard.config.mission import load_mission
from offboard.config.schema import read_yaml
from offboard.config.service import load_service_config
from offboard.io.zenoh_link import LinkConfigError, ZenohAuth
from vision.camera import CAMERA_DIR, CameraFileError, load_extrinsic, load_rig

REPO = Path(__file__).resolve().parents[1]
MISSION = REPO / "mission_configs" / "missions" / "ch3-circle.yaml"


def write(tmp: Path, name: str, text: str) -> Path:
    p = tmp / name
    p.write_text(text, encoding="utf-8")
    return p


def test_the_reader_names_the_dotted_path_and_both_lines(tmp_path: Path) -> None:
    p = write(tmp_path, "x.yaml", "a: 1\nb:\n  c: [1, {d: 2}]\n  e:\n    - {f: 1,\n       f: 2}\n")
    with pytest.raises(ConfigError) as exc:
        read_yaml(p)
    err = exc.value
    assert (err.file, err.key, err.line) == (str(p), "b.e[0].f", 6)
    assert err.rule == "duplicate key 'f' at line 6 (first at line 5)"
    assert str(err) == f"{p}: b.e[0].f: duplicate key 'f' at line 6 (first at line 5)"


def test_a_mapping_may_repeat_a_key_of_another_mapping(tmp_path: Path) -> None:
    p = write(tmp_path, "x.yaml", "a: {k: 1}\nb: {k: 2}\nc: [{k: 3}, {k: 4}]\n")
    assert read_yaml(p)["c"] == [{"k": 3}, {"k": 4}]


@pytest.mark.parametrize(
    ("extra", "key"),
    [
        ("vehicle_id: a\nvehicle_id: b\n", "vehicle_id"),
        ('link: {url: "udpin://127.0.0.1:14540", url: "udpin://127.0.0.1:14541"}\n', "link.url"),
        ("camera:\n  source: zenoh\n  key: mocap/a\n  key: mocap/b\n", "camera.key"),
        ("safety: {max_tilt_deg: 30, max_tilt_deg: 40}\n", "safety.max_tilt_deg"),
    ],
)
def test_a_service_config_with_a_key_twice_is_refused(
    tmp_path: Path, extra: str, key: str
) -> None:
    p = write(tmp_path, "run.yaml", f"schema: offboard.service/1\nmission: {MISSION}\n" + extra)
    with pytest.raises(ConfigError) as exc:
        load_service_config(p)
    assert (exc.value.file, exc.value.key) == (str(p), key)
    assert f"duplicate key {key.split('.')[-1]!r}" in exc.value.rule


def test_mission_and_gains_files_with_a_key_twice_are_refused(tmp_path: Path) -> None:
    m = write(
        tmp_path,
        "m.yaml",
        "schema: offboard.mission/1\nname: x\nsegments:\n"
        "  - trajectory: {type: hover, p: [0, 0, 1], duration_s: 1, type: circle}\n",
    )
    with pytest.raises(ConfigError, match=r"segments\[0\]\.trajectory\.type: duplicate key"):
        load_mission(m)
    g = write(tmp_path, "g.yaml", "schema: offboard.gains/1\nobserver: {d0: 1}\nobserver: {}\n")
    with pytest.raises(ConfigError, match=f"{g}: observer: duplicate key 'observer'"):
        load_gains(g)


def test_camera_files_with_a_key_twice_are_refused(tmp_path: Path) -> None:
    rig = (CAMERA_DIR / "kinect_v2.yaml").read_text()
    bad = write(tmp_path, "rig.yaml", rig.replace("fx: 1081.372,", "fx: 1081.372, fx: 1000,"))
    with pytest.raises(CameraFileError, match=f"{bad}: colour.fx: duplicate key 'fx'"):
        load_rig(bad)
    ext = (CAMERA_DIR / "lab_extrinsic.yaml").read_text()
    bad = write(tmp_path, "ext.yaml", ext + "source: again\n")
    with pytest.raises(CameraFileError, match=f"{bad}: source: duplicate key 'source'"):
        load_extrinsic(bad)


def test_a_zenoh_auth_file_with_a_key_twice_is_refused(tmp_path: Path) -> None:
    bad = write(tmp_path, "auth.yaml", "user: a\npassword: b\nuser: c\n")
    with pytest.raises(LinkConfigError, match=f"{bad}: user: duplicate key 'user' at line 3"):
        ZenohAuth.from_file(bad)


def test_calibration_inputs_with_a_key_twice_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pairs = "pairs:\n  - {lab: [0, 0, 0], pixel: [1, 2], lab: [1, 1, 1]}\n"
    bad = write(tmp_path, "pairs.yaml", pairs)
    p = argparse.ArgumentParser()
    cmd_calibrate.add_arguments(p)
    out = tmp_path / "ext.yaml"
    assert cmd_calibrate.run(p.parse_args(["--points", str(bad), "--out", str(out)])) == 2
    err = capsys.readouterr().err
    assert f"{bad}: pairs[0].lab: duplicate key 'lab'" in err, err
    assert not out.exists()


def test_identify_inputs_with_a_key_twice_are_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bench = REPO / "mission_configs" / "bench"
    pend = (bench / "s500_pendulum.yaml").read_text()
    twice = pend.replace("x: {mass_kg: 1.354,", "x: {mass_kg: 1.354, mass_kg: 1,")
    bad = write(tmp_path, "pend.yaml", twice)
    assert main(["identify", "pendulum", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: axes.x.mass_kg: duplicate key 'mass_kg'" in err, err
    geo = (bench / "s500_geometry.yaml").read_text()
    bad = write(tmp_path, "geo.yaml", geo + "n_motors: 4\n")
    assert main(["identify", "geometry", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: n_motors: duplicate key 'n_motors'" in err, err


def test_calibrate_exits_2_on_a_bad_input_like_every_command(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = write(tmp_path, "pairs.yaml", "pairs: 3\n")
    assert main(["calibrate", "--points", str(bad), "--out", str(tmp_path / "e.yaml")]) == 2
    assert "offboard calibrate: " in capsys.readouterr().err
