"""`key=value` command-line arguments: the one parser of every command (`experiments.run`, `suite`, the analyses).

A value is read as a YAML scalar or list (`3`, `1e-4`, `true`, `null`, `[256,256]`; anything else
is a string) and then checked against the type of the setting's default.
"""

from __future__ import annotations

import re
from typing import Any

import yaml

from arc_jax.runs import RunError as UsageError  # bad input: printed as one line, exit code 2

__all__ = ["UsageError", "coerce", "parse_overrides", "parse_value"]
# YAML 1.1 (PyYAML) reads `1e-3` as a string (its floats need a dot): numbers in e-notation are floats here
_E_NOTATION = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)[eE][-+]?\d+$")


def parse_value(text: str) -> Any:
    """A command-line value as YAML (`[256,256]` -> [256, 256], `.nan` -> nan, and `3e-4` -> 0.0003);
    unparsable text stays a string."""
    if _E_NOTATION.match(text.strip()):
        return float(text)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError:
        return text


def coerce(name: str, value: Any, default: Any) -> Any:
    """Check a value's type against the setting's default and convert it to that type.

    Integers are accepted for floats, whole floats (`1e4`) for integers, lists for tuples. None
    stays None, and a default of None takes any value. Raises UsageError with one line.
    """
    if value is None or default is None:
        return value
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise UsageError(f"setting '{name}' must be true or false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int) or isinstance(value, bool):
            raise UsageError(f"setting '{name}' must be an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise UsageError(f"setting '{name}' must be a number, got {value!r}")
        return float(value)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)) or not all(type(v) is int for v in value):
            raise UsageError(f"setting '{name}' must be a list of integers like [256,256], got {value!r}")
        return tuple(value)
    if isinstance(default, str) and not isinstance(value, str):
        raise UsageError(f"setting '{name}' must be a string, got {value!r}")
    return value


def parse_overrides(argv: list[str], defaults: dict[str, Any]) -> dict[str, Any]:
    """`key=value` overrides of `defaults` (the analyses' arguments); SystemExit with one line on bad input.

    A setting whose default is a string keeps the text as typed (`out=2024` is a file name).
    """
    config = dict(defaults)
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep or key not in config:
            raise SystemExit(f"unknown argument {arg!r}; expected key=value with key in {sorted(config)}")
        try:
            config[key] = value if isinstance(config[key], str) else coerce(key, parse_value(value), config[key])
        except UsageError as e:
            raise SystemExit(str(e)) from None
    return config
