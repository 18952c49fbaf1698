"""Physical plausibility of a shard's content: what a human body filmed by the corpus's rig
can do, for content that is otherwise consistent (hashes, schema and reprojection hold,
e.g. a corpus edited and re-hashed).

Checks per clip, against ``bounds.PlausibilityBounds`` (defaults and their sources there):

- bones: each bone's mean length over the clip inside its range (the four long limbs
  from stature, the others ``bone_m``);
- bone spread: each long limb bone's (longest - shortest) / mean within the clip at most
  ``bone_spread`` (thigh, shank, upper arm and forearm are rigid between their joint
  centres; the other "bones" of a joint set span several joints or end at a landmark
  off the rotation centre: thorax to nose changes length as the head nods, the spine as
  the back bends, so their lengths are held to ``bone_m`` only);
- symmetry: each left bone and its mirror image on the right (the joint set's flip
  lists) within ``bone_asymmetry_m`` of each other;
- root speed: the root joint's speed between consecutive frames at the clip's rate at most
  ``root_speed_m_s``;
- root depth (view corpora): the root's camera z inside the allowed range
  (``allowed_depths``: the rig's own range, or the configured one, widened by
  ``depth_slack_m``; ``root_depth_m`` when the corpus names no rig);
- root height and distance (world corpora, which have no camera): the root's world z
  inside ``world_root_height_m``, its floor distance from the origin at most
  ``world_radius_m``.

Joints swapped between names show as bones of the wrong length: a head swapped with an
ankle (the neck-to-"head" bone becomes a body long), one side's arm swapped with the other
side's leg (mirrored bones differ by the arm-leg difference). What cannot be seen: a whole
left-right mirror of the labels (every left joint named right and back): every bone keeps
its length and its mirror's; only the body's handedness changes, which no length, speed
or depth shows.

``plausibility_lines`` gives one line per clip and broken bound,
``plausible: clip 'ID' view 'CAMERA': <what> (<bound key>)`` (world clips have no view).
Everything is vectorised over the shard's frames (one pass per bone); nothing is kept
between shards.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..cameras import Rig
from ..cameras.depth import rig_depth_range
from ..errors import PipelineError
from ..regressors import JointSet
from .bounds import LIMB_FRACTIONS, PlausibilityBounds
from .files import one_line
from .schema import WORLD_LAYOUT, ShardData

#: the check name of the lines (``<file>: plausible: ...``)
CHECK = "plausible"


@dataclass(frozen=True)
class Bones:
    """The bones of a joint set (one per non-root joint) and their allowed lengths.

    labels: (B,) ``parent->child`` names; parent, child: (B,) int64 joint indices;
    range_m: (B, 2) float64 allowed mean length over a clip, metres; what: (B,) what the
    range is (``thigh``, ..., ``bone``); key: (B,) the bound keys it comes from; mirror:
    (P, 2) int64 indices of bones that mirror each other (left, right).
    """

    labels: tuple[str, ...]
    parent: np.ndarray
    child: np.ndarray
    range_m: np.ndarray
    what: tuple[str, ...]
    key: tuple[str, ...]
    mirror: np.ndarray


def _side_free(name: str) -> str:
    """A joint name without its ``left_`` / ``right_`` prefix."""
    for side in ("left_", "right_"):
        if name.startswith(side):
            return name[len(side):]
    return name


def joint_set_bones(joint_set: JointSet, bounds: PlausibilityBounds) -> Bones:
    """The bones of `joint_set` with their ranges under `bounds`.

    Parameters
    ----------
    joint_set : JointSet, names, parents and flip lists
    bounds : PlausibilityBounds, the ranges' source
    """
    names, parents = joint_set.names, joint_set.parents
    children = [j for j in range(joint_set.num_joints) if parents[j] >= 0]
    labels, ranges, what, keys = [], [], [], []
    for j in children:
        labels.append(f"{names[parents[j]]}->{names[j]}")
        limb = LIMB_FRACTIONS.get((_side_free(names[parents[j]]), _side_free(names[j])))
        if limb is None:
            ranges.append(bounds.bone_m)
            what.append("bone")
            keys.append("bone_m")
        else:
            ranges.append(bounds.limb_range_m(limb[1]))
            what.append(limb[0])
            keys.append("stature_m, limb_slack")
    flip = joint_set.flip_permutation()
    index = {j: k for k, j in enumerate(children)}
    mirror = [(k, index[flip[j]]) for k, j in enumerate(children)
              if flip[j] != j and j in joint_set.flip_left and flip[j] in index
              and parents[flip[j]] == flip[parents[j]]]
    return Bones(tuple(labels), np.array([parents[j] for j in children], dtype=np.int64),
                 np.array(children, dtype=np.int64), np.array(ranges, dtype=np.float64),
                 tuple(what), tuple(keys), np.array(mirror, dtype=np.int64).reshape(-1, 2))


@dataclass(frozen=True)
class Plausibility:
    """What the checks of one corpus need.

    bounds: the bounds; bones: the joint set's bones; root: the root joint's index;
    depth_m: (lo, hi) allowed root depths of view clips, metres (slack included), None
    for a world corpus; depth_from: where that range comes from, for the lines.
    """

    bounds: PlausibilityBounds
    bones: Bones
    root: int
    depth_m: tuple[float, float] | None = None
    depth_from: str = ""


def allowed_depths(config: dict, bounds: PlausibilityBounds,
                   rig_loader: Callable[[str], Rig]) -> tuple[tuple[float, float], str]:
    """(lo, hi) metres a view corpus's root depths may take, and where they come from: the
    rig's own range and, with ``placement.method: view``, the configured one, their union
    widened by ``depth_slack_m``; ``root_depth_m`` when the config names no rig.

    Parameters
    ----------
    config : dict, the manifest's config (``rig``, ``placement``)
    bounds : PlausibilityBounds
    rig_loader : callable, rig spec -> Rig (PipelineError, OSError or ValueError when the
        spec cannot be loaded: raised on)
    """
    spans, said = [], []
    if config.get("rig"):
        rig = rig_loader(str(config["rig"]))
        spans.append(rig_depth_range(rig))
        said.append(f"the rig {rig.name}'s own {spans[-1][0]:.2f}-{spans[-1][1]:.2f} m")
    placement = config.get("placement") or {}
    if placement.get("method") == "view":
        spans.append((float(placement["min_root_depth_m"]),
                      float(placement["max_root_depth_m"])))
        said.append(f"the configured {spans[-1][0]:g}-{spans[-1][1]:g} m")
    if not spans:
        return bounds.root_depth_m, "root_depth_m: the corpus names no rig"
    slack = bounds.depth_slack_m
    lo, hi = min(s[0] for s in spans) - slack, max(s[1] for s in spans) + slack
    return (lo, hi), f"{' and '.join(said)}, widened by depth_slack_m {slack:g} m"


def corpus_plausibility(manifest: dict, joint_set: JointSet, bounds: PlausibilityBounds,
                        rig_loader: Callable[[str], Rig], world: bool
                        ) -> tuple[Plausibility, list[str]]:
    """The checks' context of a corpus, and a problem line when its rig does not load
    (its root depths are then held to ``root_depth_m``).

    Parameters
    ----------
    manifest : dict, the parsed manifest.json (its config)
    joint_set : JointSet, the manifest's joint set
    bounds : PlausibilityBounds
    rig_loader : callable, rig spec -> Rig
    world : bool, a world corpus (no camera: no depth range)
    """
    bones = joint_set_bones(joint_set, bounds)
    if world:
        return Plausibility(bounds, bones, joint_set.root), []
    try:
        depth, said = allowed_depths(manifest["config"], bounds, rig_loader)
        lines = []
    except (PipelineError, OSError, ValueError, KeyError) as error:
        depth, said = bounds.root_depth_m, "root_depth_m: the corpus's rig did not load"
        lines = [f"{CHECK}: rig {manifest['config'].get('rig')!r} did not load "
                 f"({one_line(error)}): root depths are held to root_depth_m instead"]
    return Plausibility(bounds, bones, joint_set.root, depth, said), lines


# --------------------------------------------------------------------------- per shard


@dataclass
class _Frames:
    """One shard's frames cut into clips: joints (N, J, 3) float32 metres; starts,
    counts: (c,) int64 first frame and frame count of each non-empty clip; clips: (c,)
    their indices in the shard."""

    joints: np.ndarray
    starts: np.ndarray
    counts: np.ndarray
    clips: np.ndarray

    def reduce(self, ufunc: np.ufunc, values: np.ndarray, dtype: type | None = None
               ) -> np.ndarray:
        """ufunc.reduceat of per-frame `values` (N, ...) over each clip: (c, ...)."""
        return ufunc.reduceat(values, self.starts, axis=0, dtype=dtype)

    def argmax(self, values: np.ndarray, clip: int) -> int:
        """Frame (within clip number `clip` of ``clips``) of the largest of `values` (N,)."""
        start = self.starts[clip]
        return int(np.argmax(values[start:start + self.counts[clip]]))


def plausibility_lines(data: ShardData, plausibility: Plausibility) -> list[str]:
    """Plausibility problems of a shard whose own checks (``check_data``) hold, as
    ``plausible: clip 'ID' view 'CAMERA': ...`` lines, one per clip and broken bound.

    Parameters
    ----------
    data : ShardData, the shard's content (views: joints_3d_camera; world:
        joints_3d_world)
    plausibility : Plausibility, the corpus's bounds, bones and depth range
    """
    world = data.layout is WORLD_LAYOUT
    name = "joints_3d_world" if world else "joints_3d_camera"
    offsets = data.offsets[name]
    counts = np.diff(offsets)
    clips = np.flatnonzero(counts > 0)
    frames = _Frames(data.frames[name], offsets[clips], counts[clips], clips)
    if not len(clips):
        return []
    found: dict[int, list[str]] = {}
    checks = [_bone_lines, _speed_lines, _height_lines if world else _depth_lines]
    for check in checks:
        for clip, line in check(data, frames, plausibility):
            found.setdefault(int(frames.clips[clip]), []).append(line)
    out = []
    for i in sorted(found):
        label = f"clip {data.columns['clip_id'][i]!r}"
        if not world:
            label += f" view {data.columns['camera_name'][i]!r}"
        out += [f"{CHECK}: {label}: {line}" for line in found[i]]
    return out


def _bone_lengths(joints: np.ndarray, bones: Bones) -> np.ndarray:
    """(N, B) float32 length of every bone in every frame, metres (one bone at a time:
    no (N, B, 3) temporary)."""
    out = np.empty((len(joints), len(bones.child)), dtype=np.float32)
    for k, (p, c) in enumerate(zip(bones.parent, bones.child, strict=True)):
        out[:, k] = np.linalg.norm(joints[:, c] - joints[:, p], axis=-1)
    return out


def _bone_lines(data: ShardData, frames: _Frames, plaus: Plausibility
                ) -> list[tuple[int, str]]:
    """Bone length, spread and symmetry lines: (clip number, detail)."""
    bones, bounds = plaus.bones, plaus.bounds
    if not len(bones.child):
        return []
    lengths = _bone_lengths(frames.joints, bones)
    mean = frames.reduce(np.add, lengths, np.float64) / frames.counts[:, None]
    shortest = frames.reduce(np.minimum, lengths).astype(np.float64)
    longest = frames.reduce(np.maximum, lengths).astype(np.float64)
    lo, hi = bones.range_m[:, 0], bones.range_m[:, 1]
    # how far outside its range each clip's bone is, as a factor (0: inside)
    outside = np.maximum(np.log(np.maximum(lo / np.maximum(mean, 1e-12), 1.0)),
                         np.log(np.maximum(mean / hi, 1.0)))
    spread = (longest - shortest) / np.maximum(mean, 1e-12)
    spread[:, np.asarray(bones.what) == "bone"] = 0.0   # not rigid (the module docstring)
    lines = []
    for c in np.flatnonzero((outside > 0).any(axis=1)):
        k = int(np.argmax(outside[c]))
        more = int(np.count_nonzero(outside[c])) - 1
        lines.append((c, f"bone {bones.labels[k]} {mean[c, k]:.4g} m long on average, "
                      f"outside the {bones.what[k]} range {lo[k]:.3g}-{hi[k]:.3g} m"
                      + (f" (and {more} more of {len(lo)} bones)" if more else "")
                      + f" ({bones.key[k]})"))
    for c in np.flatnonzero((spread > bounds.bone_spread).any(axis=1)):
        k = int(np.argmax(spread[c]))
        lines.append((c, f"bone {bones.labels[k]} changes length by {spread[c, k]:.0%} "
                      f"within the clip ({shortest[c, k]:.3g} to {longest[c, k]:.3g} m) > "
                      f"{bounds.bone_spread:.0%} (bone_spread)"))
    if len(bones.mirror):
        left, right = mean[:, bones.mirror[:, 0]], mean[:, bones.mirror[:, 1]]
        differ = np.abs(left - right)
        for c in np.flatnonzero((differ > bounds.bone_asymmetry_m).any(axis=1)):
            p = int(np.argmax(differ[c]))
            a, b = bones.mirror[p]
            lines.append((c, f"bones {bones.labels[a]} {left[c, p]:.3g} m and "
                          f"{bones.labels[b]} {right[c, p]:.3g} m differ by "
                          f"{differ[c, p]:.3g} m > {bounds.bone_asymmetry_m:g} m "
                          "(bone_asymmetry_m)"))
    return lines


def _speed_lines(data: ShardData, frames: _Frames, plaus: Plausibility
                 ) -> list[tuple[int, str]]:
    """Root speed lines: the fastest step of each clip above ``root_speed_m_s``."""
    root = frames.joints[:, plaus.root].astype(np.float64)                  # (N, 3)
    step = np.zeros(len(root))
    step[1:] = np.linalg.norm(np.diff(root, axis=0), axis=-1)
    step[frames.starts] = 0.0                  # no step between one clip and the next
    fps = np.repeat(data.columns["fps"][frames.clips].astype(np.float64), frames.counts)
    speed = step * fps                                                       # (N,) m/s
    fastest = frames.reduce(np.maximum, speed)
    limit = plaus.bounds.root_speed_m_s
    return [(c, f"root speed {fastest[c]:.4g} m/s at frame {frames.argmax(speed, c)} > "
             f"{limit:g} m/s (root_speed_m_s)") for c in np.flatnonzero(fastest > limit)]


def _range_lines(values: np.ndarray, frames: _Frames, span: tuple[float, float], what: str,
                 source: str) -> list[tuple[int, str]]:
    """Lines for clips whose per-frame `values` (N,) leave `span` (lo, hi): the frame
    farthest outside, `what` names the value, `source` the span's origin."""
    lo, hi = span
    beyond = np.maximum(lo - values, values - hi)                            # > 0: outside
    worst = frames.reduce(np.maximum, beyond)
    lines = []
    for c in np.flatnonzero(worst > 0):
        f = frames.argmax(beyond, c)
        value = values[frames.starts[c] + f]
        lines.append((c, f"{what} {value:.4g} m at frame {f}, outside {lo:.3g}-{hi:.3g} m "
                      f"({source})"))
    return lines


def _depth_lines(data: ShardData, frames: _Frames, plaus: Plausibility
                 ) -> list[tuple[int, str]]:
    """Root depth lines of view clips against the corpus's allowed range."""
    if plaus.depth_m is None:
        return []
    depth = frames.joints[:, plaus.root, 2].astype(np.float64)
    return _range_lines(depth, frames, plaus.depth_m, "root depth", plaus.depth_from)


def _height_lines(data: ShardData, frames: _Frames, plaus: Plausibility
                  ) -> list[tuple[int, str]]:
    """Root height and floor distance lines of world clips."""
    root = frames.joints[:, plaus.root].astype(np.float64)
    bounds = plaus.bounds
    lines = _range_lines(root[:, 2], frames, bounds.world_root_height_m, "root height",
                         "world_root_height_m")
    radius = np.linalg.norm(root[:, :2], axis=-1)
    farthest = frames.reduce(np.maximum, radius)
    limit = bounds.world_radius_m
    lines += [(c, f"root {farthest[c]:.4g} m from the world origin on the floor at frame "
               f"{frames.argmax(radius, c)} > {limit:g} m (world_radius_m)")
              for c in np.flatnonzero(farthest > limit)]
    return lines
