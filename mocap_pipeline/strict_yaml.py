"""Strict YAML files: one top-level mapping, unknown keys and wrong types are errors.

Every message names the file (and the key) so a user can fix it; only ``yaml.safe_load``
is used, so a file can never run code.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError


def parse_mapping(text: str, where: str, empty_ok: bool = False) -> dict:
    """The top-level mapping of YAML `text`; errors name `where` (a file path)."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: invalid YAML ({exc})") from None
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of keys at the top level")
    return data


def read_mapping(path: str | Path, empty_ok: bool = False) -> dict:
    """The top-level mapping of a YAML file; errors name the file."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return parse_mapping(text, str(path), empty_ok)


def check_keys(data: dict, allowed: Iterable[str], where: str, prefix: str = "") -> None:
    """ConfigError naming the unknown keys of `data` (as ``prefix + key``) and the allowed
    ones."""
    allowed = tuple(allowed)
    unknown = sorted(f"{prefix}{k}" for k in data if k not in allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {', '.join(unknown)}; "
                          f"allowed: {', '.join(allowed)}")


def int_list(value: Any, where: str) -> list[int]:
    if not isinstance(value, list) or not all(
            isinstance(v, int) and not isinstance(v, bool) for v in value):
        raise ConfigError(f"{where}: expected a list of integers, got {value!r}")
    return list(value)


def number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)


def text(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where}: expected text, got {value!r}")
    return value


def flag(value: Any, where: str) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(f"{where}: expected true or false, got {value!r}")
    return value
