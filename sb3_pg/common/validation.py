"""Argument checks that raise a ``ValueError`` naming the argument and what it may be."""

import math
from typing import Any

import numpy as np


def check_positive_int(name: str, value: Any) -> None:
    """:raises ValueError: unless ``value`` is an integer >= 1"""
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


def check_unit_interval(name: str, value: Any, open_interval: bool = False, open_right: bool = False) -> None:
    """
    :raises ValueError: unless ``value`` is a number in [0, 1]: in (0, 1) with ``open_interval``,
        in [0, 1) with ``open_right``
    """
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if open_interval:
        ok = ok and 0.0 < value < 1.0
    elif open_right:
        ok = ok and 0.0 <= value < 1.0
    else:
        ok = ok and 0.0 <= value <= 1.0
    if not ok:
        interval = "(0, 1)" if open_interval else "[0, 1)" if open_right else "[0, 1]"
        raise ValueError(f"{name} must be a number in {interval}, got {value!r}")


def check_positive(name: str, value: Any, allow_zero: bool = False) -> None:
    """:raises ValueError: unless ``value`` is a finite number > 0 (>= 0 with ``allow_zero``)"""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or value < 0 or (value == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
