"""Every option of every ``offboard`` subcommand is checked like a config key: a bad value is one
line ``offboard SUB: --opt: rule`` and exit 2, never a traceback, never a silent fallback.

The parsers are walked (subcommands' own subparsers included), so an option added later is
driven too, and must take its type from :mod:`offboard.app.args` (``test_every_numeric_option_
has_a_rule``). Values: NaN, infinities, zero, negatives, huge numbers, random floats and ints.

Parse stage (in this process, hundreds of examples): refused values give the one line; accepted
values satisfy the option's rule. Run stage (forked, for the values the parser accepted): the
command runs from the same parsed line; it must end without a traceback, or still be running
after ``STARTED_S`` ("started normally": a flight, a server), when it is killed (its children
die with it).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import math
import os
import select
import signal
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from offboard.app import args as checks
from offboard.app import cli

ROOT = Path(__file__).resolve().parents[1]
STARTED_S = 1.5
SCRATCH = Path(tempfile.gettempdir()) / "offboard-args-test"
SCENARIO = "takeoff-hover-land"
# real inputs for positionals and required options, so the run stage gets past them
BASE: dict[str, list[str]] = {
    "sim": [SCENARIO],
    "run": ["--config", str(ROOT / "mission_configs/flight/sitl.yaml"), "--no-telemetry"],
    "tune": [SCENARIO],
    "calibrate": ["--synthetic"],
    "sweep": [SCENARIO],
    "identify pendulum": [str(ROOT / "mission_configs/bench/s500_pendulum.yaml")],
    "identify geometry": [str(ROOT / "mission_configs/bench/s500_geometry.yaml")],
    "identify synth-bench": [str(SCRATCH / "bench.csv")],
}


def _sub_actions(p: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    out: dict[str, argparse.ArgumentParser] = {}
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            out.update(a.choices)
    return out


def _walk() -> list[tuple[str, argparse.ArgumentParser]]:
    """(command line prefix, parser) of every subcommand and sub-subcommand."""
    out = []
    for name in cli.COMMANDS:
        p = cli.subcommand_parser(name)
        subs = _sub_actions(p)
        if subs:
            out += [(f"{name} {k}", sp) for k, sp in subs.items()]
        else:
            out.append((name, p))
    return out


def _base(cmd: str, p: argparse.ArgumentParser) -> list[str]:
    if cmd in BASE:
        return list(BASE[cmd])
    argv = []
    for g in p._mutually_exclusive_groups:
        if g.required:
            a = g._group_actions[0]
            argv += [a.option_strings[-1]] + ([] if a.nargs == 0 else ["x"])
    for a in p._actions:
        if not a.option_strings and a.nargs not in ("?", "*") and a.dest != "help":
            argv.append("x")
        elif a.option_strings and a.required:
            argv += [a.option_strings[-1], "x"]
    return argv


PARSERS = _walk()
NUMERIC = [
    (cmd, p, a)
    for cmd, p in PARSERS
    for a in p._actions
    if a.option_strings and (a.type in (int, float) or isinstance(a.type, checks.Check))
]
IDS = [f"{c}:{a.option_strings[-1]}" for c, _p, a in NUMERIC]

SPECIAL = ["nan", "NaN", "inf", "-inf", "+inf", "Infinity", "0", "-0", "0.0", "-1", "-1e-300",
           "1e-300", "1e9", "1e12", "1e300", "-1e300", "1e400", "9" * 40, "-" + "9" * 40, "60000",
           "70000", "-14541", "65535", "65536", "7", "0x10", "1_000", " 5 ", "", "abc"]
VALUES = st.one_of(
    st.sampled_from(SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**30), max_value=10**30).map(str),
)


def _parse(cmd: str, argv: list[str]) -> tuple[int | None, str, argparse.Namespace | None]:
    name, *rest = cmd.split()
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            ns = cli.subcommand_parser(name).parse_args([*rest, *argv])
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue(), None
    return None, err.getvalue(), ns


def test_every_numeric_option_has_a_rule() -> None:
    """A plain ``type=float`` would take NaN and inf: every number goes through a Check."""
    plain = [i for i, (_c, _p, a) in zip(IDS, NUMERIC, strict=True)
             if not isinstance(a.type, checks.Check)]
    assert not plain, f"options typed without a rule: {plain}"
    assert len(NUMERIC) > 60


@pytest.mark.parametrize(("cmd", "parser", "action"), NUMERIC, ids=IDS)
def test_defaults_obey_their_rule(cmd: str, parser: Any, action: argparse.Action) -> None:
    d = action.default
    if not isinstance(action.type, checks.Check):  # test_every_numeric_option_has_a_rule
        return
    if isinstance(d, int | float) and math.isfinite(d):  # +-inf defaults mean "no bound"
        assert action.type.accepts(d), f"{cmd} {action.option_strings[-1]} default {d}"


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=st.sampled_from(NUMERIC), value=VALUES)
def test_parse_refuses_in_one_line_or_accepts_within_the_rule(
    case: tuple[str, argparse.ArgumentParser, argparse.Action], value: str
) -> None:
    cmd, p, action = case
    opt = action.option_strings[-1]
    rc, err, ns = _parse(cmd, [*_base(cmd, p), f"{opt}={value}"])
    if rc is None:
        assert ns is not None
        v = getattr(ns, action.dest)
        assert isinstance(v, int | float) and action.type.accepts(v), (cmd, opt, value, v)
        if isinstance(v, float):
            assert math.isfinite(v)
    else:
        lines = err.strip().splitlines()
        assert rc == 2 and len(lines) == 1, (cmd, opt, value, err)
        assert lines[0].startswith(f"offboard {cmd}: {opt}: must be "), lines[0]


def _run_forked(cmd: str, argv: list[str], cwd: Path) -> tuple[str, int | None, str]:
    """Run ``offboard CMD ARGV`` in a fork of this process: ("exit", rc, stderr) or
    ("running", None, stderr) when it was still running after STARTED_S (then killed)."""
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        rc = 99
        try:
            os.setpgid(0, 0)
            os.dup2(w, 2)
            null = os.open(os.devnull, os.O_RDWR)
            os.dup2(null, 0)
            os.dup2(null, 1)
            # pytest's capture replaced sys.stdout/stderr: point them at the fds again
            sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
            sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
            os.chdir(cwd)
            rc = cli.main(cmd.split() + argv)
        except SystemExit as exc:
            rc = exc.code if isinstance(exc.code, int) else 1
        except BaseException:
            import traceback

            traceback.print_exc()
            rc = 98
        finally:
            with contextlib.suppress(Exception):
                sys.stderr.flush()
            os._exit(rc)
    with contextlib.suppress(OSError):  # both sides set the group: no race with killpg
        os.setpgid(pid, pid)
    os.close(w)
    chunks: list[bytes] = []
    deadline = time.monotonic() + STARTED_S
    state = "running"
    rc: int | None = None
    while True:
        left = deadline - time.monotonic()
        done_pid, status = os.waitpid(pid, os.WNOHANG)
        if done_pid:
            state, rc = "exit", os.waitstatus_to_exitcode(status)
            break
        if left <= 0:
            try:
                os.killpg(pid, signal.SIGKILL)
            except ProcessLookupError:  # not yet its own group
                os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            break
        ready, _, _ = select.select([r], [], [], min(left, 0.05))
        if ready:
            chunk = os.read(r, 65536)
            if chunk:
                chunks.append(chunk)
    with contextlib.suppress(OSError):
        os.set_blocking(r, False)
        while chunk := os.read(r, 65536):
            chunks.append(chunk)
    os.close(r)
    return state, rc, b"".join(chunks).decode(errors="replace")


def _accepted_values(action: argparse.Action) -> list[str]:
    """The edges of the rule (the dangerous accepted values) and a point inside it."""
    c = action.type
    if not isinstance(c, checks.Check):  # test_every_numeric_option_has_a_rule says so
        return []
    lo = c.gt if c.gt is not None else c.ge
    out = []
    if c.le is not None:
        out.append(repr(c.le) if c.kind is float else str(int(c.le)))
    if lo is not None:
        edge = math.nextafter(lo, math.inf) if c.gt is not None and c.kind is float else lo
        out.append(repr(edge) if c.kind is float else str(int(edge) + (c.gt is not None)))
    return out


@settings(max_examples=int(os.environ.get("OFFBOARD_ARGS_RUNS", "12")), deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=st.sampled_from(NUMERIC), which=st.integers(0, 1))
def test_accepted_values_run_without_a_traceback(
    case: tuple[str, argparse.ArgumentParser, argparse.Action], which: int
) -> None:
    cmd, p, action = case
    opt = action.option_strings[-1]
    vals = _accepted_values(action)
    if not vals:
        return
    value = vals[which % len(vals)]
    argv = [*_base(cmd, p), f"{opt}={value}"]
    rc, _err, _ns = _parse(cmd, argv)
    assert rc is None, (cmd, opt, value)
    SCRATCH.mkdir(exist_ok=True)
    state, code, err = _run_forked(cmd, argv, SCRATCH)
    assert "Traceback" not in err, f"offboard {cmd} {opt}={value}:\n{err}"
    if state == "exit" and code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"offboard {cmd}"), err


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


RUN_CFG = str(ROOT / "mission_configs/flight/sitl.yaml")
DEMO_CFG = str(ROOT / "mission_configs/flight/demo.yaml")

# each case as the probe found it: the command line and the option the one line must name
FOUND = [
    (["sim", SCENARIO, "--rate", "inf"], "--rate"),
    (["sim", SCENARIO, "--duration", "1e9"], "--duration"),
    (["sim", SCENARIO, "--rate", "1e12"], "--rate"),
    (["sim", SCENARIO, "--plot", "/dev/null/x"], "--plot"),
    (["sim", SCENARIO, "--log", "/dev/null/x.jsonl"], "--log"),
    (["run", "--config", RUN_CFG, "--log", "/dev/null/x.jsonl"], "--log"),
    (["sitl", "--inner-rate", "0"], "--inner-rate"),
    (["sitl", "--camera-rate", "0"], "--camera-rate"),
    (["sitl", "--instance", "60000"], "--instance"),
    (["ground", "--web", "70000"], "--web"),
    (["sitl", "--takeoff", "nan"], "--takeoff"),
    (["sim", SCENARIO, "--rate", "0"], "--rate"),
    (["sim", SCENARIO, "--duration", "0"], "--duration"),
    (["sim", SCENARIO, "--inner-rate", "0"], "--inner-rate"),
    (["sim", SCENARIO, "--mass-scale", "0"], "--mass-scale"),
    (["sim", SCENARIO, "--inner-rate", "7"], "--inner-rate"),
    (["run", "--config", RUN_CFG, "--preflight-timeout", "nan"], "--preflight-timeout"),
    (["sitl", "--speed", "nan"], "--speed"),
    (["sitl", "--instance=-14541"], "--instance"),
    (["sitl", "--instance", "50000"], "--instance"),
    (["sim", SCENARIO, "--rate", "1000", "--inner-rate", "100000", "--duration", "3000"],
     "--duration"),
    (["tables", "--rate", "100000"], "--rate"),
    (["sitl", "--inner-rate", "5e-324"], "--inner-rate"),
    (["sitl", "--plant-rate", "100", "--inner-rate", "250"], "--plant-rate"),
]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("argv", "opt"), FOUND, ids=[" ".join(a[:1] + a[-2:]) for a, _ in FOUND])
def test_found_bad_arguments_exit_2_in_one_line(
    argv: list[str], opt: str, capsys: pytest.CaptureFixture[str]
) -> None:
    try:
        rc = cli.main(argv)
    except SystemExit as exc:
        rc = exc.code  # type: ignore[assignment]
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2, err
    assert len(err) == 1, err
    assert err[0].startswith(f"offboard {argv[0]}: {opt}: "), err[0]


def test_non_utf8_config_file_is_one_line(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_bytes(b"schema: offboard.service/1\nvehicle_id: \xff\xfeuav\n")
    rc = cli.main(["run", "--config", str(bad)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith(f"offboard run: {bad}") and "UTF-8" in err[0], err[0]


@pytest.mark.timeout(120)
def test_run_with_no_frame_server_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    """``camera: synthetic`` with nobody serving frames: refused before any link opens."""
    port = _free_udp_port()
    rc = cli.main(["run", "--config", DEMO_CFG, "--no-telemetry", "--frame-port", str(port)])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1, err
    assert err[0].startswith("offboard run: camera.frame_port: no frame server"), err[0]


def test_writable_paths(tmp_path: Path) -> None:
    ok_file = checks.out_file()
    assert ok_file(str(tmp_path / "new" / "deeper" / "f.jsonl"))
    for bad in ("/dev/null/x.jsonl", str(tmp_path)):
        with pytest.raises(argparse.ArgumentTypeError):
            ok_file(bad)
    (tmp_path / "f").write_text("x")
    with pytest.raises(argparse.ArgumentTypeError):
        checks.out_dir()(str(tmp_path / "f"))
    with pytest.raises(argparse.ArgumentTypeError):
        checks.out_dir()("/dev/null/x")
    assert checks.out_dir()(str(tmp_path / "a" / "b"))


EDGES = [(c, p, a, v) for c, p, a in NUMERIC for v in _accepted_values(a)]


@pytest.mark.slow
@pytest.mark.parametrize(("cmd", "parser", "action", "value"), EDGES,
                         ids=[f"{c}:{a.option_strings[-1]}={v}" for c, _p, a, v in EDGES])
def test_every_edge_value_runs_without_a_traceback(
    cmd: str, parser: argparse.ArgumentParser, action: argparse.Action, value: str
) -> None:
    """All of the run stage: every option at each end of its rule."""
    argv = [*_base(cmd, parser), f"{action.option_strings[-1]}={value}"]
    SCRATCH.mkdir(exist_ok=True)
    state, code, err = _run_forked(cmd, argv, SCRATCH)
    assert "Traceback" not in err, f"offboard {cmd} {argv}:\n{err}"
    if state == "exit" and code == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"offboard {cmd}"), err


def test_tune_takes_as_many_variants_as_there_are_and_refuses_more() -> None:
    # found by the test above: --variants=1000 passed the parser and raised in the tuner
    from offboard.tune.evaluate import VARIANTS

    base = _base("tune", cli.subcommand_parser("tune"))
    rc, _err, ns = _parse("tune", [*base, f"--variants={len(VARIANTS)}"])
    assert rc is None and ns is not None and ns.variants == len(VARIANTS)
    rc, err, _ = _parse("tune", [*base, f"--variants={len(VARIANTS) + 1}"])
    assert rc == 2 and "offboard tune: --variants: must be" in err, err
