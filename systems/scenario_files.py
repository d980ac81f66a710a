"""Scenario files, shared by every case study: a TOML file of overrides of a scenario dataclass.

A case study's ``load_scenario(path)`` reads the file with :func:`read_overrides` and applies it
to its default scenario with :func:`overridden`: the file's tables and keys are the dataclass's
fields, nested as its dataclasses are. A number replaces a number (finite; a whole number where
the field is one), a list a tuple of the same length; anything else is a :class:`ScenarioError`
naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from im_drake.inputs import did_you_mean, read_text_input


class ScenarioError(ValueError):
    """A scenario file is invalid. The message names the file, the field and the fix."""


def read_overrides(path: str | Path) -> dict[str, Any]:
    """The TOML document of a scenario file (any case study's); raises :class:`ScenarioError`
    naming the file when it cannot be read or is not TOML."""
    path = Path(path)
    try:
        return tomllib.loads(read_text_input(path, "scenario file", ScenarioError))
    except OSError as error:
        raise ScenarioError(f"{path}: cannot read the scenario file ({error.strerror})") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"{path}: not a UTF-8 text file: a scenario file is TOML") from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path}: not valid TOML: {error}") from None


def overridden(instance: Any, overrides: Mapping[str, Any], source: str, prefix: str = "") -> Any:
    """``instance`` (a dataclass) with ``overrides`` (nested mappings of its field names);
    ``source`` names the file in the :class:`ScenarioError` it raises."""
    fields = [f.name for f in dataclasses.fields(instance)]
    changes = {}
    for key, value in overrides.items():
        place = f"{prefix}{key}"
        if key not in fields:
            raise ScenarioError(
                f"{source}: unknown field {place!r} of {type(instance).__name__}: "
                f"{did_you_mean(key, fields)}"
                f"(known: {', '.join(fields)})"
            )
        current = getattr(instance, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, Mapping):
                raise ScenarioError(
                    f"{source}: {place!r} is a table of {type(current).__name__} fields: write "
                    f"[{place}] and its fields below"
                )
            changes[key] = overridden(current, value, source, place + ".")
        else:
            changes[key] = _value(current, value, source, place)
    try:
        return dataclasses.replace(instance, **changes)
    except (TypeError, ValueError) as error:
        raise ScenarioError(f"{source}: {prefix.rstrip('.') or 'scenario'}: {error}") from None


def _value(current: Any, value: Any, source: str, place: str) -> Any:
    if isinstance(current, tuple):
        if not isinstance(value, list) or len(value) != len(current):
            raise ScenarioError(f"{source}: {place!r} must be a list of {len(current)} values")
        return tuple(
            _value(old, new, source, f"{place}[{i}]")
            for i, (old, new) in enumerate(zip(current, value, strict=True))
        )
    if isinstance(current, bool) or not isinstance(current, int | float | None):
        raise ScenarioError(
            f"{source}: {place!r} ({type(current).__name__}) cannot be set from a scenario file"
        )
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{source}: {place!r} must be a finite number, got {value!r}")
    if isinstance(current, int) and not isinstance(value, int):
        raise ScenarioError(f"{source}: {place!r} must be a whole number, got {value!r}")
    return type(current)(value) if current is not None else float(value)
