"""A ground station sending ``land`` to a flying service over Zenoh: first without credentials
(the command must never arrive), then with them (the vehicle lands mid-mission)."""

from __future__ import annotations

import json
import time
from pathlib import Path

from sitl_tests.harness import run_config, start_run, vehicle


def write_credentials(tmp: Path) -> tuple[Path, Path]:
    dic = tmp / "zenoh-users.txt"
    dic.write_text("uav:pw-uav-1234\nground:pw-ground-5678\n")
    dic.chmod(0o600)
    vehicle_cred = tmp / "vehicle-cred.yaml"
    vehicle_cred.write_text("user: uav\npassword: pw-uav-1234\ndictionary_file: zenoh-users.txt\n")
    ground_cred = tmp / "ground-cred.yaml"
    ground_cred.write_text(
        "user: ground\npassword: pw-ground-5678\ndictionary_file: zenoh-users.txt\n"
    )
    return vehicle_cred, ground_cred


def command_config(tmp: Path, mission: str | Path, instance: int) -> tuple[Path, Path, str]:
    """A run config of ``mission`` with telemetry and authenticated commands on a loopback Zenoh
    endpoint of its own: (config path, the ground's credentials, endpoint)."""
    vcred, gcred = write_credentials(tmp)
    endpoint = f"tcp/127.0.0.1:{17400 + instance}"
    base = run_config(tmp, mission, instance)
    cfg = tmp / f"run-cmd-{instance}.yaml"
    cfg.write_text(
        base.path.read_text().replace(
            "telemetry: {enabled: false}",
            f'telemetry: {{enabled: true, endpoint: "{endpoint}", rate_hz: 50}}\n'
            f"commands: {{enabled: true, credentials: {vcred}}}",
        )
    )
    return cfg, gcred, endpoint


def command_flight(tmp: Path, instance: int) -> tuple[bool, bool]:
    """Returns (landed_by_the_authenticated_command, unauthenticated_command_refused)."""
    from offboard.io.commands import CommandClient
    from offboard.io.zenoh_link import ZenohAuth, ground_link, open_session

    cfg_path, gcred, endpoint = command_config(tmp, "hover", instance)
    vid = f"sitl-{instance}"
    with vehicle(instance, tmp) as h:
        proc = start_run(cfg_path, tmp / "cmd.jsonl")
        try:
            _wait_hover(tmp / "cmd.jsonl", 60.0)
            # 1. no credentials: the session cannot connect, the put never arrives
            refused = True
            anon = open_session(ground_link(endpoint))
            try:
                ack = CommandClient(anon, "intruder").send(vid, "land", timeout_s=1.0)
                refused = ack is None
            finally:
                anon.close()
            time.sleep(0.3)
            refused = refused and "land-request" not in (tmp / "cmd.jsonl").read_text()
            # 2. with credentials: acknowledged, the vehicle lands
            sess = open_session(ground_link(endpoint, auth=ZenohAuth.from_file(gcred)))
            try:
                client = CommandClient(sess, "ground-1")
                client.prepare(vid)
                time.sleep(0.5)
                ack = client.send(vid, "land", timeout_s=3.0)
            finally:
                sess.close()
            out, _err = proc.communicate(timeout=90)
        finally:
            if proc.poll() is None:
                proc.kill()
    res = json.loads(out.strip().splitlines()[-1])
    if h is not None:
        end = h.final()
        landed_ok = not end["armed"] and abs(end["p_L"][2]) < 0.05
    else:
        landed_ok = True
    landed = bool(
        ack is not None and ack.ok and res["landed"] and not res["mission_completed"] and landed_ok
    )
    return landed, refused


def _wait_hover(log: Path, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if log.exists() and "start hover" in log.read_text():
            return
        time.sleep(0.1)
    raise TimeoutError("the service never reached the hover phase")
