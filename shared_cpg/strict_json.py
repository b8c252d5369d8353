"""Strict reading of the toolkit's JSON files (robot, hardware, calibration): data only.

Every file the robot reads as root goes through :func:`parse` (``json`` alone, duplicate keys
refused) and a :class:`FieldReader`, whose checks raise a :class:`DataFileError` subclass with
a one-line message ``<file>: <field>: <what was expected>``. Standard library only.
"""

from __future__ import annotations

import json
import math
from typing import Any


class DataFileError(ValueError):
    """A data file that cannot be used; the message is one line naming the file and the field."""

    #: A message quoting a 10 kB string from the file is cut to this many characters.
    MAX_MESSAGE = 240

    def __init__(self, source: str, field: str, message: str, *, hint: str | None = None):
        """``hint``: what to do about it (a command to run), appended whole: only the message,
        which may quote the file, is cut short."""
        field = field if len(field) <= 80 else field[:77] + "..."
        message = message if len(message) <= self.MAX_MESSAGE else message[: self.MAX_MESSAGE - 3] + "..."
        if hint:
            message = f"{message}; {hint}"
        super().__init__(f"{source}: {field}: {message}")
        self.source = source
        self.field = field
        self.message = message


def describe(value: Any) -> str:
    """A JSON value as an error message names it ("number 3", "an array", ...)."""
    if value is None:
        return "null"
    if isinstance(value, bool):
        return f"boolean {str(value).lower()}"
    if isinstance(value, (int, float)):
        return f"number {value!r}"
    if isinstance(value, str):
        return f"string {value!r}"
    if isinstance(value, list):
        return "an array"
    return "an object"


def _short(value: Any) -> str:
    """``repr`` of a number, kept short: a 4000-digit integer is named by its size."""
    if isinstance(value, int) and value.bit_length() > 200:
        return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    return repr(value)


def is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for key, value in pairs:
        if key in result:
            raise ValueError(f"key {key!r} appears twice in one object")
        result[key] = value
    return result


def parse(text: str, *, source: str, error: type[DataFileError], what: str) -> Any:
    """Parse JSON text; NaN and Infinity parse to floats so the field checks can name where
    they are. ``what`` names the expected content for the too-deep case ("a robot description")."""
    try:
        return json.loads(text, object_pairs_hook=_unique_keys, parse_constant=float)
    except json.JSONDecodeError as e:
        raise error(source, f"line {e.lineno} column {e.colno}", f"expected valid JSON ({e.msg})") from None
    except ValueError as e:
        raise error(source, "json", f"expected valid JSON ({e})") from None
    except RecursionError:
        raise error(source, "json", f"expected {what}, got nesting too deep to read") from None


def first_non_finite(value: Any, field: str) -> str | None:
    """The path of the first NaN or infinity inside free-form data, if any."""
    if isinstance(value, float) and not math.isfinite(value):
        return field
    if isinstance(value, dict):
        items = value.items()
    elif isinstance(value, list):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = first_non_finite(item, f"{field}[{key}]" if isinstance(key, int) else f"{field}.{key}")
        if found:
            return found
    return None


class FieldReader:
    """Typed accessors that raise ``error(source, field, expected)`` on a mismatch."""

    def __init__(self, source: str, error: type[DataFileError]):
        self.source = source
        self.error = error

    def fail(self, field: str, message: str) -> DataFileError:
        return self.error(self.source, field, message)

    def obj(self, value: Any, field: str, *, allowed: set[str] | None = None, required: tuple[str, ...] = ()) -> dict:
        if not isinstance(value, dict):
            raise self.fail(field or "document", f"expected an object, got {describe(value)}")
        if allowed is not None:
            unknown = sorted(set(value) - allowed)
            if unknown:
                # A key is shown as is when it is a plain name, else quoted (a newline in it must not break the line).
                key = unknown[0] if unknown[0].isidentifier() else json.dumps(unknown[0])
                raise self.fail(
                    f"{field}.{key}" if field else key, f"unknown field; expected one of {', '.join(sorted(allowed))}"
                )
        for key in required:
            if key not in value:
                raise self.fail(f"{field}.{key}" if field else key, "missing required field")
        return value

    def integer(self, value: Any, field: str, *, low: int | None = None, high: int | None = None) -> int:
        if not is_int(value):
            raise self.fail(field, f"expected an integer, got {describe(value)}")
        if (low is not None and value < low) or (high is not None and value > high):
            raise self.fail(field, f"expected an integer in [{low}, {high}], got {_short(value)}")
        return value

    def number(
        self, value: Any, field: str, *, low: float | None = None, high: float | None = None, open_low: bool = False
    ) -> float:
        if not is_number(value):
            raise self.fail(field, f"expected a number, got {describe(value)}")
        try:
            finite = math.isfinite(value)
        except OverflowError:  # an integer beyond any double
            finite = False
        if not finite:
            raise self.fail(field, f"expected a finite number, got {_short(value)}")
        too_low = low is not None and (value <= low if open_low else value < low)
        if too_low or (high is not None and value > high):
            bracket = "(" if open_low else "["
            raise self.fail(field, f"expected a number in {bracket}{low}, {high}], got {value!r}")
        return float(value)

    def string(self, value: Any, field: str) -> str:
        if not isinstance(value, str):
            raise self.fail(field, f"expected a string, got {describe(value)}")
        return value

    def array(self, value: Any, field: str) -> list:
        if not isinstance(value, list):
            raise self.fail(field, f"expected an array, got {describe(value)}")
        return value
