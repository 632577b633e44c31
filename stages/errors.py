"""The one exception type for bad user input: printed as one line, exit code 2, no traceback;
and the checks of a config value that raise it, each naming the key and what was expected."""

import math


class UserError(Exception):
    """Bad input from the user: the message names the input and what was expected."""


def check_choice(key: str, value, choices) -> str:
    """str(value) when it is one of ``choices``, else a UserError naming ``key`` and the choices."""
    if str(value) not in choices:
        raise UserError(f"{key}={value}: expected one of {', '.join(choices)}")
    return str(value)


def check_integer(key: str, value, least: int) -> int:
    """value when it is an integer >= least (not a bool, not a float), else a UserError."""
    if isinstance(value, bool) or not isinstance(value, int) or value < least:
        raise UserError(f"{key}={value}: expected an integer >= {least}")
    return value


def check_bool(key: str, value) -> bool:
    """value when it is true or false (not a string such as "false"), else a UserError."""
    if not isinstance(value, bool):
        raise UserError(f"{key}={value}: expected true or false")
    return value


def check_number(key: str, value) -> float:
    """value as a finite float of either sign (not a bool), else a UserError naming ``key``."""
    number = _finite_or_nan(value)
    if math.isnan(number):
        raise UserError(f"{key}={value}: expected a finite number")
    return number


def check_positive(key: str, value, unit: str = "") -> float:
    """value as a finite float > 0, else a UserError naming ``key`` (and the unit meant)."""
    number = _finite_or_nan(value)
    if not number > 0:
        raise UserError(f"{key}={value}: expected a positive number" + (f" ({unit})" if unit else ""))
    return number


def check_non_negative(key: str, value) -> float:
    """value as a finite float >= 0, else a UserError naming ``key``."""
    number = _finite_or_nan(value)
    if not number >= 0:
        raise UserError(f"{key}={value}: expected a number >= 0")
    return number


def check_fraction(key: str, value) -> float:
    """value as a float in [0, 1], else a UserError naming ``key``."""
    number = _finite_or_nan(value)
    if not 0.0 <= number <= 1.0:
        raise UserError(f"{key}={value}: expected a number in [0, 1]")
    return number


def check_numbers(key: str, value, length: int | None = None, positive: bool = False) -> list[float]:
    """value as a list of finite floats (``length`` of them, else at least one; each > 0 when
    ``positive``), else a UserError naming ``key``."""
    items = [] if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") else list(value)
    numbers = [_finite_or_nan(v) for v in items]
    size_ok = len(numbers) == length if length is not None else len(numbers) > 0
    if not size_ok or not all(n > 0 if positive else n == n for n in numbers):
        count = f"{length}" if length is not None else "a non-empty list of"
        raise UserError(f"{key}={value}: expected {count} {'positive ' if positive else ''}numbers")
    return numbers


def check_ranges(cfg, prefix: str, positive=(), non_negative=(), fractions=(), finite=()) -> None:
    """UserError naming the first ``<prefix>.<key>`` (dotted keys under cfg) out of its range:
    a finite number > 0 (``positive``), >= 0 (``non_negative``), in [0, 1] (``fractions``) or of
    either sign (``finite``)."""
    for keys, check in ((positive, check_positive), (non_negative, check_non_negative),
                        (fractions, check_fraction), (finite, check_number)):
        for key in keys:
            check(f"{prefix}.{key}", setting(cfg, key))


def setting(cfg, dotted_key: str):
    """cfg["a"]["b"] for "a.b" (a DictConfig or nested dicts)."""
    value = cfg
    for part in dotted_key.split("."):
        value = value[part]
    return value


def _finite_or_nan(value) -> float:
    """float(value) when it is a finite number (not a bool), else NaN (which fails every bound)."""
    if isinstance(value, bool):
        return math.nan
    try:
        number = float(value)
    except (TypeError, ValueError):
        return math.nan
    return number if math.isfinite(number) else math.nan
