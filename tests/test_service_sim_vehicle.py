"""The simulated vehicle process's options (``python -m offboard.app.service.sim_vehicle``) are
checked as the ``offboard`` command's are (tests/test_cli_args.py): every number has a rule, a
refused value is one line and exit 2, an accepted one obeys its rule."""

from __future__ import annotations

import argparse
import contextlib
import io
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from offboard.app import args as checks
from offboard.app.service.sim_vehicle import _parse, parser

BASE = ["--instance", "3", "--trace", "/tmp/x.jsonl"]
NUMERIC = [a for a in parser()._actions if a.option_strings and a.dest not in ("help",)
           and (a.type in (int, float) or isinstance(a.type, checks.Check))]
VALUES = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "0", "-1", "1e300", "70000", "1.5", "", "abc"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
)


def run_parse(argv: list[str]) -> tuple[int | None, str, argparse.Namespace | None]:
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        try:
            a, _params, _start = _parse(parser(), argv)
        except SystemExit as exc:
            return int(exc.code or 0), err.getvalue(), None
    return None, err.getvalue(), a


def test_every_numeric_option_has_a_rule() -> None:
    assert len(NUMERIC) >= 9
    plain = [a.option_strings[-1] for a in NUMERIC if not isinstance(a.type, checks.Check)]
    assert plain == []


@settings(max_examples=300, deadline=None)
@given(action=st.sampled_from(NUMERIC), value=VALUES)
def test_a_number_is_refused_in_one_line_or_obeys_its_rule(
    action: argparse.Action, value: str
) -> None:
    opt = action.option_strings[-1]
    argv = ["--trace", "/tmp/x.jsonl"] if opt == "--instance" else list(BASE)
    code, err, ns = run_parse([*argv, f"{opt}={value}"])
    assert isinstance(action.type, checks.Check)
    if ns is None:
        assert code == 2 and err.count("\n") == 1 and "Traceback" not in err, err
        assert err.startswith(f"python -m offboard.app.service.sim_vehicle: {opt}: "), err
    else:
        assert action.type.accepts(getattr(ns, action.dest))


@pytest.mark.parametrize(
    ("arg", "rule"),
    [
        ("--param=COM_DISARM_LAND=nan", "expected NAME=VALUE"),
        ("--param=COM_DISARM_LAND", "expected NAME=VALUE"),
        ("--start=1,inf", "expected finite X,Y"),
        ("--start=1", "expected X,Y in metres"),
    ],
)
def test_params_and_the_start_pad_are_checked(arg: str, rule: str) -> None:
    code, err, _ns = run_parse([*BASE, arg])
    assert code == 2 and rule in err and err.count("\n") == 1


def test_the_defaults_parse() -> None:
    code, _err, ns = run_parse(BASE)
    assert code is None and ns is not None and math.isclose(ns.speed, 1.0)
