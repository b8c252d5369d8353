"""shared_cpg.cli range types: what is inside is returned as is, everything else is one clear line."""

from __future__ import annotations

import argparse
import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from shared_cpg.cli import SEED_MAX, integer, max_workers, number, seed, workers


@given(st.floats(-5.0, 5.0))
def test_a_number_inside_is_returned_exactly(value):
    assert number(-5.0, 5.0).parse(repr(value)) == value


@given(st.floats(allow_nan=True, allow_infinity=True).filter(lambda v: not (-5.0 <= v <= 5.0)))
def test_a_number_outside_or_not_finite_is_refused(value):
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a finite number from -5 to 5, got"):
        number(-5.0, 5.0).parse(repr(value))


def test_open_bounds_and_integers():
    duration = number(0.0, 10.0, low_open=True)
    assert duration.parse("10") == 10.0
    with pytest.raises(argparse.ArgumentTypeError, match="> 0 and <= 10"):
        duration.parse("0")
    assert integer(1, 3).parse("3") == 3
    for text in ("4", "1.0", "1e0", "", str(10**400)):
        with pytest.raises(argparse.ArgumentTypeError) as error:
            integer(1, 3).parse(text)
        assert "expected an integer from 1 to 3" in str(error.value) and len(str(error.value)) < 120


def test_seeds_and_workers():
    assert seed().parse(str(SEED_MAX)) == SEED_MAX
    for text in ("-1", str(SEED_MAX + 1), "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            seed().parse(text)
    assert workers().parse(str(max_workers())) == max_workers()
    with pytest.raises(argparse.ArgumentTypeError, match=f"from 1 to {max_workers()}"):
        workers().parse(str(max_workers() + 1))
    assert math.isfinite(number().parse("1e308"))
