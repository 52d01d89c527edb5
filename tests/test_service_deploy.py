"""deploy/: the install script into a temporary root, the systemd unit's contract, log rotation."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from offboard.config.service import load_service_config

ROOT = Path(__file__).resolve().parents[1]
UNIT = ROOT / "deploy" / "systemd" / "offboard.service"


def unit_settings() -> dict[str, list[str]]:
    out: dict[str, list[str]] = {}
    for line in UNIT.read_text().splitlines():
        line = line.strip()
        if line and not line.startswith(("#", "[")) and "=" in line:
            k, v = line.split("=", 1)
            out.setdefault(k, []).append(v)
    return out


def install(root: Path) -> subprocess.CompletedProcess[str]:
    """deploy/install.sh into opt/, etc/ and var/ under ``root`` (no apt, venv or system)."""
    dirs = {"--prefix": "opt", "--confdir": "etc", "--statedir": "var"}
    cmd = ["bash", str(ROOT / "deploy" / "install.sh")]
    for opt, sub in dirs.items():
        cmd += [opt, str(root / sub)]
    cmd += ["--no-apt", "--no-venv", "--no-system"]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120)


def test_install_script_lays_out_code_config_and_state_and_the_config_loads(
    tmp_path: Path,
) -> None:
    r = install(tmp_path)
    assert r.returncode == 0, r.stderr
    for p in (
        "opt/offboard/app/service/service.py",
        "opt/pyproject.toml",
        "etc/offboard.yaml",
        "etc/missions/hover.yaml",
        "etc/vehicles/s500.yaml",
        "var/flights",
    ):
        assert (tmp_path / p).exists(), p
    cfg = load_service_config(tmp_path / "etc" / "offboard.yaml")
    assert cfg.link.url == "serial:///dev/ttyACM0:921600"
    assert cfg.mission_path == tmp_path / "etc" / "missions" / "hover.yaml"
    assert cfg.log_dir == tmp_path / "var" / "flights"
    assert cfg.camera.source == "kinect" and cfg.commands.enabled is False
    # a second run keeps the operator's config
    (tmp_path / "etc" / "offboard.yaml").write_text(
        "# edited\n" + (tmp_path / "etc" / "offboard.yaml").read_text()
    )
    r = install(tmp_path)
    assert r.returncode == 0 and "keeping the existing" in r.stdout
    assert (tmp_path / "etc" / "offboard.yaml").read_text().startswith("# edited")


def test_install_dry_run_names_the_armhf_path() -> None:
    r = subprocess.run(
        ["bash", str(ROOT / "deploy" / "install.sh"), "--dry-run", "--help"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert r.returncode == 0 and "armhf" in r.stdout and "aarch64" in r.stdout


def test_the_unit_is_notify_with_a_watchdog_restarts_on_failure_and_is_hardened() -> None:
    s = unit_settings()
    assert s["Type"] == ["notify"] and s["NotifyAccess"] == ["main"]
    assert float(s["WatchdogSec"][0]) <= 5.0
    assert s["Restart"] == ["on-failure"]
    assert s["User"] == ["offboard"] and s["ProtectSystem"] == ["strict"]
    assert s["NoNewPrivileges"] == ["yes"] and s["DevicePolicy"] == ["closed"]
    allowed = [d.split()[0] for d in s["DeviceAllow"]]
    assert "/dev/ttyACM0" in allowed and "char-usb_device" in allowed
    assert "/etc/offboard/offboard.yaml" in s["ExecStart"][0]
    assert float(s["TimeoutStopSec"][0]) >= 30.0  # SIGTERM in flight: land first


@pytest.mark.skipif(shutil.which("systemd-analyze") is None, reason="no systemd-analyze")
def test_systemd_accepts_the_unit(tmp_path: Path) -> None:
    exe = Path(sys.executable).parent / "offboard"
    if not exe.exists():
        pytest.skip("offboard entry point not installed")
    unit = tmp_path / "offboard.service"
    unit.write_text(UNIT.read_text().replace("/opt/offboard/venv/bin/offboard", str(exe)))
    r = subprocess.run(
        ["systemd-analyze", "verify", str(unit)], capture_output=True, text=True, timeout=60
    )
    problems = [
        ln
        for ln in (r.stdout + r.stderr).splitlines()
        if "offboard.service" in ln and "User" not in ln
    ]
    assert problems == []


def test_log_rotation_covers_flight_logs() -> None:
    text = (ROOT / "deploy" / "logrotate" / "offboard").read_text()
    assert "/var/lib/offboard/flights/*.jsonl" in text and "compress" in text
