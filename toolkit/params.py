"""Validation of plugin and stage parameters, with scikit-learn style messages."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any

from .errors import ConfigError

__all__ = ["check_int", "check_float", "check_choice", "check_bool", "check_str"]


def _interval(low: float | None, high: float | None, closed: str) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    left = "[" if closed in ("both", "left") and low is not None else "("
    right = "]" if closed in ("both", "right") and high is not None else ")"
    return f"{left}{lo}, {hi}{right}"


def _in_range(x: float, low: float | None, high: float | None, closed: str) -> bool:
    if low is not None and (x < low or (x == low and closed not in ("both", "left"))):
        return False
    if high is not None and (x > high or (x == high and closed not in ("both", "right"))):
        return False
    return True


def check_int(owner: str, name: str, value: Any, low: int | None = None,
              high: int | None = None, closed: str = "both") -> int:
    """Return ``value`` if it is an int within the interval, else raise :class:`ConfigError`.

    The message reads like "The 'n_points' parameter of harris3d must be an int in [1, inf).
    Got -3 instead."
    """
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or not _in_range(value, low, high, closed):
        raise ConfigError(
            f"The {name!r} parameter of {owner} must be an int in "
            f"{_interval(low, high, closed)}. Got {value!r} instead."
        )
    return int(value)


def check_int_tuple(owner: str, name: str, value: Any, low: int | None = None,
                    high: int | None = None, allow_empty: bool = False) -> tuple[int, ...]:
    """Return ``value`` (a list or tuple of ints within the interval, non-empty unless
    ``allow_empty``) as a tuple, else raise :class:`ConfigError`."""
    if not isinstance(value, (list, tuple)) or (not value and not allow_empty) or not all(
            isinstance(v, int) and not isinstance(v, bool) and _in_range(v, low, high, "both") for v in value):
        what = "list" if allow_empty else "non-empty list"
        raise ConfigError(
            f"The {name!r} parameter of {owner} must be a {what} of ints in "
            f"{_interval(low, high, 'both')}. Got {value!r} instead."
        )
    return tuple(int(v) for v in value)


def check_float(owner: str, name: str, value: Any, low: float | None = None,
                high: float | None = None, closed: str = "both") -> float:
    """Return ``value`` as float if it is a finite real within the interval, else raise."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if not ok or not _in_range(float(value), low, high, closed):
        raise ConfigError(
            f"The {name!r} parameter of {owner} must be a float in "
            f"{_interval(low, high, closed)}. Got {value!r} instead."
        )
    return float(value)


def check_choice(owner: str, name: str, value: Any, choices: Iterable[Any]) -> Any:
    """Return ``value`` if it is one of ``choices``, else raise :class:`ConfigError`."""
    options = list(choices)
    if value not in options:
        raise ConfigError(
            f"The {name!r} parameter of {owner} must be one of {options}. Got {value!r} instead."
        )
    return value


def check_bool(owner: str, name: str, value: Any) -> bool:
    """Return ``value`` if it is a bool, else raise :class:`ConfigError`."""
    if not isinstance(value, bool):
        raise ConfigError(f"The {name!r} parameter of {owner} must be a bool. Got {value!r} instead.")
    return value


def check_bool_or_auto(owner: str, name: str, value: Any) -> bool | str:
    """Return ``value`` if it is a bool or the string ``"auto"``, else raise :class:`ConfigError`."""
    if not (isinstance(value, bool) or value == "auto"):
        raise ConfigError(f"The {name!r} parameter of {owner} must be true, false or \"auto\". Got {value!r} instead.")
    return value


def check_str(owner: str, name: str, value: Any) -> str:
    """Return ``value`` if it is a str, else raise :class:`ConfigError`."""
    if not isinstance(value, str):
        raise ConfigError(f"The {name!r} parameter of {owner} must be a str. Got {value!r} instead.")
    return value
