"""`key=value` command-line arguments for the small experiment commands (analyses)."""

from __future__ import annotations

from typing import Any

import yaml


def parse_overrides(argv: list[str], defaults: dict[str, Any]) -> dict[str, Any]:
    """`key=value` overrides of `defaults`, parsed as YAML scalars and cast to the default's type."""
    config = dict(defaults)
    for arg in argv:
        key, sep, value = arg.partition("=")
        if not sep or key not in config:
            raise SystemExit(f"unknown argument {arg!r}; expected key=value with key in {sorted(config)}")
        parsed = yaml.safe_load(value)
        default = config[key]
        try:
            if isinstance(default, bool):
                if not isinstance(parsed, bool):
                    raise ValueError
                config[key] = parsed
            elif default is None:
                config[key] = parsed
            else:
                config[key] = type(default)(parsed)
        except (TypeError, ValueError):
            raise SystemExit(f"argument {key!r} must be a {type(default).__name__}, got {value!r}") from None
    return config
