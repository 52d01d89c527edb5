"""`offboard sitl --inner smc` reads a gains file (the tuning issue's output)."""

from __future__ import annotations

import pytest

from offboard.app.cli import main
from offboard.config.gains import load_gains
from offboard.core.types import VehicleParams
from offboard.sim.vehicle.inner import InnerLoop


def test_the_smc_inner_loop_uses_the_given_gains() -> None:
    tuned = load_gains("ch3-circle-gust-kinect")
    loop = InnerLoop(VehicleParams(layout="x"), 500.0, "smc", smc_gains=tuned)
    assert loop._smc is not None
    assert loop._smc.gains == tuned.controller  # type: ignore[attr-defined]
    default = InnerLoop(VehicleParams(layout="x"), 500.0, "smc")
    assert default._smc.gains != tuned.controller  # type: ignore[union-attr]


def test_a_bad_gains_file_is_a_clear_error_and_nothing_starts(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["sitl", "--inner", "smc", "--gains", "no-such-gains", "--no-persist"]) == 2
    assert "no-such-gains" in capsys.readouterr().err
