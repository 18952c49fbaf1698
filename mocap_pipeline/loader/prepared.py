"""A shard's frames made ready for whole-batch gathers: root-relative 3D, the root, 2D
already normalised with each clip's camera and, when flips are on, mirrored 3D.

Each value is what the per-sample path (``PoseWindows.__getitem__``) computes for a
window's frame, computed once per frame with the same float32 operations, so a batch is
then gathers (no per-batch broadcasting arithmetic) and still equals the per-sample path
bit for bit.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..cameras import mirror_points, normalize_pixels


@dataclass
class PreparedShard:
    """Arrays of one shard, F frames, J joints, n clips.

    offsets: (n + 1,) int64 frame offsets of the clips. camera: (n, 6) float32 fx, fy,
    cx, cy, width, height (px). rel3d: (F, J, 3) float32 camera-frame joints minus the root
    joint, metres; with ``mirrored`` (2F, J, 3): frames F.. are the mirror images (left and
    right joints swapped, x negated). root: (F, 3) or (2F, 3) float32, metres, the same
    way. norm2d: (F + 1, J, 2) or (2F + 1, J, 2) float32, ``X / w * 2 - [1, h / w]`` with
    the clip's camera, mirrored the same way, and a last frame of zeros. ``frames``: F.
    """

    offsets: np.ndarray
    camera: np.ndarray
    rel3d: np.ndarray
    root: np.ndarray
    norm2d: np.ndarray
    mirrored: bool

    @property
    def frames(self) -> int:
        return int(self.offsets[-1])


def prepare_shard(arrays: dict[str, np.ndarray], root: int, flip_perm: np.ndarray,
                  mirrored: bool) -> PreparedShard:
    """The PreparedShard of one shard's arrays.

    Parameters
    ----------
    arrays : dict, ``Corpus.shard_arrays`` output (``joints_2d`` (F, J, 2) px,
        ``joints_3d_camera`` (F, J, 3) m, ``offsets`` (n + 1,), ``camera`` (n, 6), float32)
    root : int, the root joint's index
    flip_perm : (J,) int, the left / right permutation (used when ``mirrored``)
    mirrored : bool, also hold the mirror image of every frame (frames F..2F-1)
    """
    offsets, camera = arrays["offsets"], arrays["camera"]
    j3d = arrays["joints_3d_camera"]
    base = j3d[:, root].copy()                                            # (F, 3)
    rel = j3d - base[:, None]
    per_frame = np.repeat(np.arange(len(camera)), np.diff(offsets))       # clip of each frame
    norm2d = normalize_pixels(arrays["joints_2d"], camera[per_frame, 4, None],
                              camera[per_frame, 5, None]).astype(np.float32)
    if mirrored:  # negation is exact: the same values as mirroring after the gather
        rel = np.concatenate([rel, mirror_points(rel, flip_perm)])
        norm2d = np.concatenate([norm2d, mirror_points(norm2d, flip_perm)])
        base = np.concatenate([base, mirror_points(base)])
    # one zero frame last: non-key-frames gather it (no scatter into a zeroed batch)
    norm2d = np.concatenate([norm2d, np.zeros((1, *norm2d.shape[1:]), np.float32)])
    return PreparedShard(offsets, camera, rel, base, norm2d, mirrored)


@dataclass
class PreparedWorld:
    """The world joints of one shard as planes, for gathers of fresh-view windows.

    offsets: (n + 1,) int64 frame offsets of the clips. planes: (3, F, J) float32, the
    world x, y, z (m) of every joint, one plane per coordinate (a batch gathers each
    straight into its own plane, ``view_tensors``); with ``mirrored`` (3, 2F, J): frames
    F.. hold the same frames with the left and right joints swapped (nothing negated:
    the view rule mirrors).
    """

    offsets: np.ndarray
    planes: np.ndarray
    mirrored: bool

    @property
    def frames(self) -> int:
        return int(self.offsets[-1])


def prepare_world(arrays: dict[str, np.ndarray], flip_perm: np.ndarray,
                  mirrored: bool) -> PreparedWorld:
    """The PreparedWorld of one shard's arrays (``Corpus.shard_arrays`` of a corpus opened
    with ``world=True``: ``joints_3d_world`` (F, J, 3) m, ``offsets`` (n + 1,)); with
    ``mirrored`` also the frames with left / right joints swapped (``flip_perm`` (J,))."""
    world = arrays["joints_3d_world"]
    if mirrored:
        world = np.concatenate([world, world[:, flip_perm]])
    planes = np.ascontiguousarray(world.transpose(2, 0, 1), dtype=np.float32)
    return PreparedWorld(arrays["offsets"], planes, mirrored)


class PreparedCache:
    """The last ``size`` PreparedShards / PreparedWorlds (LRU), built from the corpus on
    first use; the corpus's own cache of raw arrays is bypassed (``keep=False``), so
    memory holds one copy per shard: about 1.04 times the raw frames, twice that with
    mirrored frames."""

    def __init__(self, size: int) -> None:
        self.size = size
        self._items: OrderedDict[tuple[int, bool, bool], PreparedShard | PreparedWorld] = \
            OrderedDict()

    def get(self, corpus, index: int, mirrored: bool) -> PreparedShard:
        """The stored views of shard ``index``, mirrored frames too when ``mirrored``."""
        return self._get(corpus, index, mirrored, False)

    def get_world(self, corpus, index: int, mirrored: bool) -> PreparedWorld:
        """The world planes of shard ``index``, joint-swapped frames too when ``mirrored``."""
        return self._get(corpus, index, mirrored, True)

    def _get(self, corpus, index: int, mirrored: bool, world: bool) -> Any:
        key = (index, mirrored, world)
        if key in self._items:
            self._items.move_to_end(key)
            return self._items[key]
        arrays = corpus.shard_arrays(index, keep=False)
        prepared = prepare_world(arrays, corpus.flip_perm, mirrored) if world else \
            prepare_shard(arrays, corpus.root, corpus.flip_perm, mirrored)
        self._items[key] = prepared
        while len(self._items) > self.size:
            self._items.popitem(last=False)
        return prepared
