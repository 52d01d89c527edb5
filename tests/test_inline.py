"""offboard.core.inline: a function with some calls replaced by the callees' bodies gives the
same floats as the readable function, and refuses callees it cannot inline."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from offboard.core.inline import inlined


def _scaled_norm(a: float, b: float, k: float) -> tuple[float, float]:
    r = math.hypot(a, b)
    s = k / (1.0 + r)
    return a * s, b * s


def _twice(x: float, y: float) -> float:
    u, v = _scaled_norm(x, y, 2.0)
    p, q = _scaled_norm(u + 1.0, v, x * y)
    return p - q


def _early_return(a: float) -> float:
    if a > 0.0:
        return a
    return -a


def _calls_early(x: float) -> float:
    y = _early_return(x)
    return y


def _assigns_parameter(a: float) -> float:
    a = a + 1.0
    return a


def _calls_assigning(x: float) -> float:
    y = _assigns_parameter(x)
    return y


@given(st.floats(-1e3, 1e3), st.floats(-1e3, 1e3))
def test_an_inlined_function_gives_the_readable_floats(x: float, y: float) -> None:
    fast = inlined(_twice, (_scaled_norm,))
    assert fast is not _twice and fast.__wrapped__ is _twice  # type: ignore[attr-defined]
    assert fast(x, y) == _twice(x, y)


def test_callees_with_early_returns_or_assigned_parameters_are_refused() -> None:
    with pytest.raises(TypeError, match="return"):
        inlined(_calls_early, (_early_return,))
    with pytest.raises(TypeError, match="parameter assigned"):
        inlined(_calls_assigning, (_assigns_parameter,))
    with pytest.raises(TypeError, match="no call"):
        inlined(_twice, (_early_return,))
