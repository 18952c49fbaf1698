"""The bounds of physical plausibility ``validate`` holds a corpus's content to, their
defaults and where they come from, and the strict YAML file that changes them
(``mocap-pipeline validate --bounds FILE``; every key optional, unknown keys refused).

Keys and defaults (``PlausibilityBounds``):

- ``stature_m: [1.40, 2.10]`` and ``limb_slack: 0.30``: the four long limb bones (thigh
  hip-knee, shank knee-ankle, upper arm shoulder-elbow, forearm elbow-wrist) must average,
  over a clip, ``fraction * stature * (1 -/+ limb_slack)`` for some stature in the range.
  The fractions of stature are Drillis & Contini's (1966) segment lengths, as tabulated in
  D. A. Winter, *Biomechanics and Motor Control of Human Movement* (4th ed., 2009, fig.
  4.1): thigh 0.245, shank 0.246, upper arm 0.186, forearm 0.146. 1.40-2.10 m spans adult
  statures from below the 1st percentile of women to beyond the 99th of men in national
  surveys (e.g. the US Army's ANSUR II, 2012); the 30 % slack covers individual
  proportions and joint centres regressed from a body mesh, which are not the bony
  landmarks the tables measure between (the synthetic demo bodies' upper arms are 0.65 of
  their thighs, the tables' 0.76). Defaults give thigh 0.240-0.669 m, shank
  0.241-0.672 m, upper arm 0.182-0.508 m, forearm 0.143-0.399 m.
- ``bone_m: [0.01, 0.75]``: every other bone of the joint set (spine, neck, head, hips
  off the pelvis, shoulders off the thorax, hands, feet, user joints): no segment of a
  human body between neighbouring joint centres is shorter than a finger's last phalanx
  (about 1-2 cm) or longer than the longest thigh (0.245 * 2.10 * 1.3 = 0.67 m).
- ``bone_spread: 0.25``: (longest - shortest) / mean length of each long limb bone (the
  four above) within one clip. A real body's limb bones do not change length; joints
  regressed from a deforming mesh move a few percent (the synthetic demo corpora: at most
  11 %). The other bones are not rigid segments (thorax to nose changes by about a
  quarter as the head nods through 90 degrees; the spine bends), so only ``bone_m``
  holds them.
- ``bone_asymmetry_m: 0.08``: a left bone and its mirrored right bone (by the joint set's
  flip lists) must average lengths within this of each other over a clip. Limb length
  differences between sides are a few centimetres (a leg-length difference over 2 cm is a
  clinical finding); joint-centre regressors add a little (the synthetic demo: 2.7 cm).
  Metres, not a ratio: the short pelvis-hip bones differ by a quarter of their length in
  the demo bodies while an arm swapped with a leg differs by 12 cm or more.
- ``root_speed_m_s: 15``: the root's speed between consecutive frames at the clip's rate.
  The fastest measured human sprint peaks at about 12.4 m/s (U. Bolt, Berlin 2009,
  split times); the root's own swing within a stride and capture noise add to that.
- ``depth_slack_m: 2``: a view clip's root depth (camera z) must lie within the rig's own
  depth range (``cameras.depth.rig_depth_range``: its floor region at pelvis height, over
  its cameras) widened by this on both sides, or within the configured range of
  ``placement.method: view`` widened alike. Placement lets the root leave the region by
  ``placement.root_slack_m`` (1 m in the shipped configs) and the clip's motion carries
  it further (the demo corpora: 0.8 m beyond the rig's range at most).
- ``root_depth_m: [0.5, 30]``: the root depth range of a view corpus whose config names
  no rig (converted target datasets: Human3.6M, MPI-INF-3DHP): studio and outdoor
  captures film people from a few metres.
- ``world_root_height_m: [-1, 4]``: a world corpus's root height (world z, floor near
  0): a standing pelvis is 0.7-1.1 m up, a lying one near the floor, a jump or a platform
  adds a metre or two, and some captures put the floor below z = 0.
- ``world_radius_m: 100``: a world corpus's root distance from the world origin on the
  floor: optical capture volumes are at most tens of metres across.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..strict_yaml import check_keys, read_mapping

#: fraction of stature of each long limb bone: (parent, child) joint names without their
#: ``left_`` / ``right_`` prefix -> (what it is, fraction); Drillis & Contini (1966) as
#: tabulated by Winter (2009), fig. 4.1
LIMB_FRACTIONS: dict[tuple[str, str], tuple[str, float]] = {
    ("hip", "knee"): ("thigh", 0.245),
    ("knee", "ankle"): ("shank", 0.246),
    ("shoulder", "elbow"): ("upper arm", 0.186),
    ("elbow", "wrist"): ("forearm", 0.146),
}


@dataclass(frozen=True)
class PlausibilityBounds:
    """The bounds of the plausibility checks (defaults and sources: the module docstring).

    stature_m: (lo, hi) m; limb_slack: relative, in [0, 1); bone_m: (lo, hi) m of the
    bones other than the long limbs; bone_spread: relative (max - min) / mean within a
    clip; bone_asymmetry_m: m between mirrored bones; root_speed_m_s: m/s; depth_slack_m:
    m; root_depth_m: (lo, hi) m without a rig; world_root_height_m: (lo, hi) m;
    world_radius_m: m.
    """

    stature_m: tuple[float, float] = (1.40, 2.10)
    limb_slack: float = 0.30
    bone_m: tuple[float, float] = (0.01, 0.75)
    bone_spread: float = 0.25
    bone_asymmetry_m: float = 0.08
    root_speed_m_s: float = 15.0
    depth_slack_m: float = 2.0
    root_depth_m: tuple[float, float] = (0.5, 30.0)
    world_root_height_m: tuple[float, float] = (-1.0, 4.0)
    world_radius_m: float = 100.0

    def limb_range_m(self, fraction: float) -> tuple[float, float]:
        """(lo, hi) m allowed for a limb bone of ``fraction`` of stature.

        Parameters
        ----------
        fraction : float, the bone's length / stature (``LIMB_FRACTIONS``)
        """
        lo, hi = self.stature_m
        return fraction * lo * (1 - self.limb_slack), fraction * hi * (1 + self.limb_slack)


#: the defaults
DEFAULT_BOUNDS = PlausibilityBounds()

#: key -> (kind, lowest allowed value, whether the lowest is allowed itself); kind "pair":
#: [lo, hi] with lo < hi, each at least the lowest; "number": one value
_RULES: dict[str, tuple[str, float, bool]] = {
    "stature_m": ("pair", 0.0, False),
    "limb_slack": ("number", 0.0, True),
    "bone_m": ("pair", 0.0, False),
    "bone_spread": ("number", 0.0, False),
    "bone_asymmetry_m": ("number", 0.0, False),
    "root_speed_m_s": ("number", 0.0, False),
    "depth_slack_m": ("number", 0.0, True),
    "root_depth_m": ("pair", 0.0, True),
    "world_root_height_m": ("pair", -math.inf, False),
    "world_radius_m": ("number", 0.0, False),
}
assert set(_RULES) == {f.name for f in fields(PlausibilityBounds)}


def load_bounds(path: str | Path) -> PlausibilityBounds:
    """The bounds of a YAML file: the defaults with the file's keys replaced.

    Parameters
    ----------
    path : str or Path, a YAML mapping of ``PlausibilityBounds`` keys (all optional)

    Raises ConfigError (one line naming the file, the key and what it must be) for
    unknown keys and values of the wrong type or range.
    """
    where = str(path)
    data = read_mapping(path, empty_ok=True)
    check_keys(data, _RULES, where)
    return replace(DEFAULT_BOUNDS, **{key: _value(key, value, where)
                                      for key, value in data.items()})


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _value(key: str, value: Any, where: str) -> float | tuple[float, float]:
    """One key's value, checked (ConfigError naming `where` and the key)."""
    kind, low, inclusive = _RULES[key]
    default = getattr(DEFAULT_BOUNDS, key)
    above = "at least" if inclusive else "above"
    if kind == "pair":
        ok = (isinstance(value, list) and len(value) == 2 and all(map(_is_number, value))
              and all(math.isfinite(v) for v in value) and value[0] < value[1]
              and (value[0] >= low if inclusive else value[0] > low))
        if not ok:
            floor = "" if low == -math.inf else f", both {above} {low:g}"
            raise ConfigError(f"{where}: key '{key}' = {value!r} must be [lo, hi], two finite "
                              f"numbers with lo < hi{floor} (default {list(default)})")
        return float(value[0]), float(value[1])
    ok = _is_number(value) and math.isfinite(value) and (
        value >= low if inclusive else value > low)
    if key == "limb_slack":
        ok = ok and value < 1
    if not ok:
        top = " and below 1" if key == "limb_slack" else ""
        raise ConfigError(f"{where}: key '{key}' = {value!r} must be a finite number "
                          f"{above} {low:g}{top} (default {default})")
    return float(value)
