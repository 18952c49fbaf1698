"""Strict YAML files: one top-level mapping, unknown keys and wrong types are errors.

Every message names the file (and the key) so a user can fix it. Files are parsed by a
``yaml.SafeLoader`` (no file can run code) that also refuses aliases and duplicate keys.
"""

from __future__ import annotations

import copy
import functools
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import yaml

from .errors import ConfigError


class _StrictLoader(yaml.SafeLoader):
    """SafeLoader without aliases (a few hundred bytes of nested aliases expand to
    gigabytes before any key is checked) and without duplicate keys (the last would win
    silently)."""

    def compose_node(self, parent, index):  # noqa: ANN001 - yaml's own signature
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.constructor.ConstructorError(
                None, None, f"YAML aliases (*{event.anchor}) are not accepted; write the "
                "value out", event.start_mark)
        return super().compose_node(parent, index)

    def construct_mapping(self, node, deep=False):  # noqa: ANN001 - yaml's own signature
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark)
            seen.add(key)
        return super().construct_mapping(node, deep)


def parse_mapping(text: str, where: str, empty_ok: bool = False) -> dict:
    """The top-level mapping of YAML `text`; errors name `where` (a file path)."""
    try:
        data = copy.deepcopy(_parsed(text))  # a copy: callers may change what they get
    except yaml.YAMLError as exc:
        raise ConfigError(f"{where}: invalid YAML ({exc})") from None
    if data is None and empty_ok:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a mapping of keys at the top level")
    return data


@functools.lru_cache(maxsize=64)
def _parsed(text: str) -> Any:
    """YAML text parsed once per distinct text in this process: a run reads the same rig,
    topology table and split table in several places, and the pure-Python parser takes
    tens of milliseconds for a rig (a failure is not kept: it raises again)."""
    return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass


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
