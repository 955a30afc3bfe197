"""``key=value`` settings from the command line (``--set`` for an agent, ``--env-set`` for a task),
and their check against a configuration dataclass: an unknown key or a value of the wrong type is
a ``ValueError`` that names it and lists what is valid."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

# An example of each flag's settings: --set takes an agent's (every agent has a learning rate),
# --env-set a task's.
EXAMPLES = {"--set": "learning_rate=0.001", "--env-set": "size=20"}


def parse_assignment(text: str, flag: str = "--set") -> tuple[str, Any]:
    """``"key=value"`` -> ``(key, value)``; the value is read as JSON where it parses (``20``,
    ``0.5``, ``true``, ``"x"``), else kept as the string."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep and key.isidentifier():  # the key alone: say so with that key, not another flag's example
        raise ValueError(f"{flag} {text!r} has no value: give {flag} {key}=VALUE")
    if not sep or not key.isidentifier():
        raise ValueError(f"{flag} {text!r}: give key=value, e.g. {flag} {EXAMPLES.get(flag, 'key=value')}")
    raw = raw.strip()
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    if isinstance(value, (list, dict)) or value is None:
        value = raw
    return key, value


def parse_assignments(texts: list[str] | None, flag: str = "--set") -> dict[str, Any]:
    settings: dict[str, Any] = {}
    for text in texts or []:
        key, value = parse_assignment(text, flag)
        if key in settings:
            raise ValueError(f"{flag} {key} is given twice ({settings[key]!r} and {value!r})")
        settings[key] = value
    return settings


def coerce(config: Any, changes: dict[str, Any], what: str = "setting") -> dict[str, Any]:
    """``changes`` checked against the fields of the dataclass instance ``config`` and converted to
    each field's type (an int where a float is expected becomes a float)."""
    fields = {f.name: f for f in dataclasses.fields(config)}
    unknown = sorted(set(changes) - set(fields))
    if unknown:
        raise ValueError(f"unknown {what}(s) {unknown}; valid {what}s are {sorted(fields)}")
    out = {}
    for name, value in changes.items():
        current = getattr(config, name)
        if isinstance(current, bool):
            if isinstance(value, str) and value.lower() in ("true", "false"):
                value = value.lower() == "true"
            if not isinstance(value, bool):
                raise ValueError(f"{what} {name}={value!r} must be true or false")
        elif isinstance(current, int) and current is not None:
            if isinstance(value, float) and value.is_integer() and math.isfinite(value):
                value = int(value)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"{what} {name}={value!r} must be an integer")
        elif isinstance(current, float):
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"{what} {name}={value!r} must be a number")
            value = float(value)
        elif isinstance(current, str) and not isinstance(value, str):
            raise ValueError(f"{what} {name}={value!r} must be a string")
        out[name] = value
    return out
