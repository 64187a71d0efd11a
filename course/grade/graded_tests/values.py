"""Reading the child's descriptions of values (``probe.describe``) back, with messages for students.

Every reader raises ``CheckFailed`` saying what was expected and what came instead, so a check
never trips over a value of an unexpected type.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from course.grade.graded_tests.base import CheckFailed


def show(value: dict[str, Any]) -> str:
    """A short human description of a described value, e.g. 'a numpy.ndarray float64 (3,)'."""
    kind = value.get("kind")
    if kind == "array":
        return f"a {value['type']} of dtype {value['dtype']} and shape {tuple(value['shape'])}"
    if kind in ("bool", "int", "float", "str"):
        return f"{value['type']} {value['value']!r}"
    if kind == "sequence":
        return f"a {value['type']} of {value['length']} items"
    if kind == "none":
        return "None"
    return f"a {value.get('type')} ({value.get('repr', '')})"


def vector(value: dict[str, Any], what: str, length: int | None = None) -> np.ndarray:
    """A 1-D numeric array (a NumPy array, a tensor, or a list of numbers) as float64."""
    if value.get("kind") == "array" and "values" in value:
        shape = value["shape"]
        if len(shape) != 1:
            raise CheckFailed(f"{what} should be a 1-D array, got {show(value)}")
        array = np.array(value["values"], dtype=np.float64)
    elif value.get("kind") == "sequence" and all(
            item.get("kind") in ("int", "float", "bool") for item in value["items"]):
        array = np.array([item["value"] for item in value["items"]], dtype=np.float64)
    else:
        raise CheckFailed(f"{what} should be a NumPy array of numbers, got {show(value)}")
    if length is not None and array.shape != (length,):
        raise CheckFailed(f"{what} should have shape ({length},), got {show(value)}")
    return array


def number(value: dict[str, Any], what: str) -> float:
    """A real number (Python or NumPy int or float, or a one-element array), as a float."""
    if value.get("kind") in ("int", "float"):
        return float(value["value"])
    if value.get("kind") == "array" and value.get("values") is not None and \
            len(value["values"]) == 1:
        return float(value["values"][0])
    raise CheckFailed(f"{what} should be a number, got {show(value)}")


def finite(x: float, what: str) -> float:
    if not math.isfinite(x):
        raise CheckFailed(f"{what} is {x}, not a finite number")
    return x


def integer(value: dict[str, Any], what: str) -> int:
    """An action: a Python or NumPy int, or something that holds one whole number."""
    if value.get("kind") == "int":
        return int(value["value"])
    x = number(value, what) if value.get("kind") != "bool" else math.nan
    if not float(x).is_integer():
        raise CheckFailed(f"{what} should be an integer, got {show(value)}")
    return int(x)


def sequence(value: dict[str, Any], what: str, length: int | None = None) -> list[dict[str, Any]]:
    if value.get("kind") != "sequence":
        raise CheckFailed(f"{what} should be a list or a tuple, got {show(value)}")
    if length is not None and value["length"] != length:
        raise CheckFailed(f"{what} should have {length} items, got {value['length']}")
    if value["length"] != len(value["items"]):
        raise CheckFailed(f"{what} is too long to check ({value['length']} items)")
    return value["items"]
