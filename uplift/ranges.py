"""The allowed values of every numeric setting (recipe keys, ``model.*`` keys), checked
one way for all: each value (each item of a list) a finite number inside its key's
range, lists not shorter than they may be. A value outside is one ConfigError naming
the file, the key and the range, before anything is built or read."""

from __future__ import annotations

import math
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from mocap_pipeline.errors import ConfigError


@dataclass(frozen=True)
class Range:
    """``lo <= value <= hi`` (``lo < value`` with `lo_open`, ``value < hi`` with
    `hi_open`), finite; for a list key every item, and at least `min_items` of them.
    `means`: what the key is, for the message."""

    lo: float
    hi: float
    means: str
    lo_open: bool = False
    hi_open: bool = False
    min_items: int = 0

    def holds(self, value: float) -> bool:
        if not math.isfinite(value):
            return False
        above = value > self.lo if self.lo_open else value >= self.lo
        below = value < self.hi if self.hi_open else value <= self.hi
        return above and below

    def describe(self) -> str:
        """The range as an interval, e.g. ``(0, 1]`` or ``[1, 1,000]``."""
        def num(v: float) -> str:
            return f"{v:,}" if isinstance(v, int) else f"{v:g}"
        return (f"{'(' if self.lo_open else '['}{num(self.lo)}, {num(self.hi)}"
                f"{')' if self.hi_open else ']'}")


def numeric_fields(cls: type) -> list[str]:
    """The fields of dataclass `cls` whose type holds int or float (bools excluded):
    the ones ``check_numbers`` needs a Range for."""
    hints = typing.get_type_hints(cls)
    return [f.name for f in fields(cls) if _is_numeric(hints[f.name])]


def _is_numeric(tp: Any) -> bool:
    if tp in (int, float):
        return True
    if typing.get_origin(tp) in (tuple, typing.Union, types.UnionType):
        return any(_is_numeric(a) for a in typing.get_args(tp) if a is not Ellipsis)
    return False


def _items(value: Any) -> list[tuple[str, Any]]:
    """(index suffix, number) of a value, a list of them or a list of pairs."""
    if isinstance(value, tuple | list):
        return [(f"[{i}]{sub}", v) for i, item in enumerate(value) for sub, v in _items(item)]
    return [("", value)]


def check_numbers(obj: Any, ranges: Mapping[str, Range], where: str,
                  prefix: str = "") -> None:
    """ConfigError ``"<where>: <prefix><key>[i]: <value> is outside the allowed range
    <range> (<means>)"`` for the first numeric field of dataclass `obj`
    (``numeric_fields``) whose value is not a finite number inside its Range, or a list
    shorter than its ``min_items``.
    A numeric field without a Range is a TypeError: every one must have one.

    Parameters
    ----------
    obj : a dataclass instance (TrainConfig, ModelConfig)
    ranges : {field name: Range}
    where : the file (or other source) for the message
    prefix : put before the key in the message (``"model."``)
    """
    for name in numeric_fields(type(obj)):
        if name not in ranges:
            raise TypeError(f"{type(obj).__name__}.{name} is numeric but has no Range")
        rule, value = ranges[name], getattr(obj, name)
        key = prefix + name
        if isinstance(value, tuple | list) and len(value) < rule.min_items:
            raise ConfigError(f"{where}: {key}: {list(value)} has {len(value)} values, at "
                              f"least {rule.min_items} needed, each in {rule.describe()} "
                              f"({rule.means})")
        for suffix, v in _items(value):
            if not isinstance(v, int | float) or isinstance(v, bool):
                raise ConfigError(f"{where}: {key}{suffix}: {v!r} is not a number; allowed: "
                                  f"{rule.describe()} ({rule.means})")
            if not math.isfinite(v):
                raise ConfigError(f"{where}: {key}{suffix}: {v!r} is not a finite number "
                                  f"(allowed: {rule.describe()}, {rule.means})")
            if not rule.holds(v):
                raise ConfigError(f"{where}: {key}{suffix}: {v!r} is outside the allowed "
                                  f"range {rule.describe()} ({rule.means})")
