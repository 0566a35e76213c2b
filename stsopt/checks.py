"""Checks of the values passed to stsopt's Python functions and command-line options.

Each check refuses a bad value with one line that names the argument, the value
given and what was expected (`name = value: expected ...`), as an `InputError`
(a `StsoptError` and a `ValueError`), or for a value of the wrong type an
`InputTypeError` (also a `TypeError`), so callers that caught Python's own
errors keep working. The CLI prints the line and exits with code 2.
"""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from stsopt.errors import InputError, InputTypeError

#: Largest number of values of s of a dense check (`verify(samples=...)`, `--samples`): 200 001
#: values of s take about a minute to evaluate with numeric Pinocchio.
MAX_SAMPLES = 200_001

__all__ = ["MAX_SAMPLES", "expect_finite_number", "expect_integer", "expect_mapping", "expect_path",
           "expect_type", "real_values", "shown"]


def shown(value: Any, limit: int = 80) -> str:
    """`repr(value)`, cut to `limit` characters (an array or a long list stays one short line)."""
    text = repr(value).replace("\n", " ")
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _type_name(value: Any) -> str:
    return type(value).__name__


def expect_type(value: Any, types: type | tuple[type, ...], name: str, expected: str, hint: str = "") -> Any:
    """`value` if it is an instance of `types`; else `InputTypeError` naming `name`.

    Args:
        expected: what was expected, in words (e.g. "a ManifoldNLP (stsopt.build(problem))").
        hint: a clause added after the type that was given (e.g. "; use stsopt.solve_problem").
    """
    if isinstance(value, types):
        return value
    raise InputTypeError(f"{name} = {shown(value)}: expected {expected}, got {_type_name(value)}{hint}")


def expect_mapping(value: Any, name: str, example: str) -> Mapping:
    """`value` if it is a mapping (dict) with string keys; else `InputTypeError` naming `name`."""
    if not isinstance(value, Mapping):
        raise InputTypeError(f"{name} = {shown(value)}: expected a dict, e.g. {example}, got {_type_name(value)}")
    for key in value:
        if not isinstance(key, str):
            raise InputTypeError(f"{name} key {shown(key)}: expected a string, e.g. {example}, "
                                 f"got {_type_name(key)}")
    return value


def expect_path(value: Any, name: str, expected: str, hint: str = "") -> str | os.PathLike:
    """`value` if it is a `str` or an `os.PathLike`; else `InputTypeError` naming `name`.

    Args:
        expected: what the path names (e.g. "the path of a manifold artifact").
        hint: a clause added at the end (e.g. "; a dict is read by ...").
    """
    if isinstance(value, (str, os.PathLike)):
        return value
    raise InputTypeError(f"{name} = {shown(value)}: expected {expected} as a str or pathlib.Path, "
                         f"got {_type_name(value)}{hint}")


def _is_real(value: Any) -> bool:
    """A real number that is not a boolean (Python or NumPy)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def _range_text(lower, upper, lower_open: bool, upper_open: bool) -> str:
    lo = "-inf" if lower is None else f"{lower:g}"
    hi = "inf" if upper is None else f"{upper:g}"
    return f"{'(' if lower_open or lower is None else '['}{lo}, {hi}{')' if upper_open or upper is None else ']'}"


def expect_finite_number(value: Any, name: str, lower: float | None = None, upper: float | None = None,
                         lower_open: bool = False, upper_open: bool = False, unit: str = "") -> float:
    """`value` as a float if it is a finite real number in the range; else an `InputError` naming `name`.

    Python and NumPy ints and floats are accepted; strings, booleans, complex
    numbers and None are refused (`InputTypeError`), NaN, infinity and values
    outside [lower, upper] (open ends with `lower_open` / `upper_open`) too
    (`InputError`). `unit` (e.g. "mm") is added to the expected range.
    """
    where = _range_text(lower, upper, lower_open, upper_open) + (f" {unit}" if unit else "")
    if not _is_real(value):
        raise InputTypeError(f"{name} = {shown(value)}: expected a finite number in {where}, "
                             f"got {_type_name(value)}")
    number = float(value)
    if not math.isfinite(number):
        raise InputError(f"{name} = {shown(value)}: expected a finite number in {where}")
    too_low = lower is not None and (number <= lower if lower_open else number < lower)
    too_high = upper is not None and (number >= upper if upper_open else number > upper)
    if too_low or too_high:
        raise InputError(f"{name} = {shown(value)}: expected a number in {where}")
    return number


def expect_integer(value: Any, name: str, lower: int | None = None, upper: int | None = None,
                   default: Any = None) -> int:
    """`value` as an int if it is an integer (Python or NumPy, not a boolean) in [lower, upper].

    A float with an integral value (`5.0`) is refused too: counts are integers.
    `default` is named in the message when given.
    """
    where = _range_text(lower, upper, False, False) + (f" (default {default})" if default is not None else "")
    if not isinstance(value, (numbers.Integral, np.integer)) or isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{name} = {shown(value)}: expected an integer in {where}, got {_type_name(value)}")
    number = int(value)
    if (lower is not None and number < lower) or (upper is not None and number > upper):
        raise InputError(f"{name} = {number}: expected an integer in {where}")
    return number


def real_values(value: Any, name: str) -> np.ndarray | float:
    """`value` as a float or a float array; refuse strings, booleans, complex numbers, NaN and infinity.

    Raises:
        InputError: (also a `ValueError`) naming `name` and what was given; `InputTypeError` (also
            a `TypeError`) for a string, boolean, complex number or an object that is not a number.
    """
    if type(value) is float or (type(value) is int):
        if not math.isfinite(value):
            raise InputError(f"{name} = {value!r}: expected a finite real number")
        return float(value)
    if isinstance(value, (str, bytes)):
        raise InputTypeError(f"{name} = {value!r}: expected a real number or an array of them, got a string")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise InputTypeError(f"{name}: expected a real number or an array of them ({exc})") from None
    if arr.dtype.kind not in "iuf":
        what = {"b": "booleans", "c": "complex numbers", "U": "strings", "S": "strings"}.get(
            arr.dtype.kind, f"{type(value).__name__} values")
        raise InputTypeError(f"{name} = {shown(value, 300)}: expected a real number or an array of them, got {what}")
    arr = arr.astype(float)
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: expected finite real numbers, got NaN or infinity")
    return float(arr) if arr.ndim == 0 else arr
