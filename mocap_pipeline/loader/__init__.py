"""Training windows from a corpus: the paper's sparse-to-dense samples as torch tensors.

A sample is centred on one frame t of one clip. Its output grid holds ``M = (N - 1) /
s_out + 1`` frames ``t + s_out * k`` for ``k = -(M - 1) / 2 .. (M - 1) / 2`` (N = 351,
s_out = 5 gives 71; N = 81, s_out = 2 gives 41). Grid frames past a clip's ends repeat the
first / last grid frame inside the clip (the authors' edge padding, ``grid_frames``). A
grid frame is a key-frame when its frame index is a multiple of s_in plus a phase.
Training: every frame is a centre, s_in is drawn from ``in_strides`` and the phase among
those that put key-frames on the sample's grid (``phase = t mod s_out + s_out * j``), or
both are given (``KeyframeDraws``, e.g. the authors' ``lockstep_draws``). Evaluation:
key-frames start at the first frame (phase 0) and the centres are the output frames (t
multiple of s_out), as at inference.
Only key-frames carry 2D input; the model fills in the rest.

Tensors of a sample (J joints):
- ``pose_2d`` (M, J, 2) float32: 2D joints normalised with the clip's camera,
  ``X / w * 2 - [1, h / w]``; zero at non-key-frames.
- ``keyframe_mask`` (M,) bool.
- ``pose_3d`` (M, J, 3) float32: camera-frame joints relative to the root joint, metres.
- ``root_3d`` (M, 3) float32: the root joint, camera frame, metres.
- ``camera`` (6,) float32: fx, fy, cx, cy, width, height (pixels).
- ``in_stride``, ``clip``, ``frame``: ints (s_in used, clip number, centre frame).
A flipped sample mirrors the image (x -> -x in normalised 2D and in camera 3D) and swaps
the joint set's left/right joints, as common uplifting code does (the mirror line is the
image's centre column, not the principal point: off by cx - w / 2, a few pixels).
"""


from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from .corpus import Corpus, ShardIntegrityError, SyntheticDataWarning, clip_table
from .dataset import PoseWindows
from .samplers import ShardMixSampler, ShardPoolSampler, ShardStream
from .views import VIEW_RULES, BatchViews, FreshViews, ViewRule, ViewTally, drawn_depths
from .windows import (
    KeyframeDraws,
    WindowSpec,
    grid_frames,
    keyframe_mask,
    lockstep_draws,
    lockstep_supported,
    sample_draws,
    window_indices,
)

__all__ = [
    "VIEW_RULES", "BatchViews", "Corpus", "FreshViews", "KeyframeDraws", "PoseWindows",
    "ShardIntegrityError", "ShardMixSampler", "ShardPoolSampler", "ShardStream",
    "SyntheticDataWarning", "ViewRule", "ViewTally", "WindowSpec", "clip_table",
    "drawn_depths", "grid_frames", "keyframe_mask", "lockstep_draws", "lockstep_supported",
    "make_loader", "sample_draws", "window_indices",
]


def _passthrough(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return batch


def make_loader(folder: str | Path, split: str | Sequence[str] | None = "train",
                spec: WindowSpec = WindowSpec(), batch_size: int = 512, train: bool = True,
                flip: str = "none", num_workers: int = 0, seed: int = 0,
                centre_stride: int = 1, shards_at_once: int | None = None,
                verify: bool = True, pool_shards: int = 32, views: str = "stored",
                view_rule: str = "in_view") -> DataLoader:
    """A torch DataLoader of PoseWindows batches (dicts of (B, ...) tensors, built whole by
    ``PoseWindows.batch``) over a corpus folder.

    Order: a ShardPoolSampler over ``pool_shards`` open shards per process (memory: that
    many shards per worker); ``shards_at_once`` (older behaviour): ShardMixSampler groups
    of that many shards instead. With workers, each worker streams shards of its own
    (ShardStream). Call ``loader.dataset.set_epoch(e)`` (or the sampler's) before each
    epoch. verify: see ``Corpus`` (sha256 of every shard against the manifest, Parquet
    page checksums), checked here, before any batch. views: "stored" or "fresh" (a view
    drawn from the corpus's rig per window and epoch by ``view_rule``, "in_view" or
    "authors", from the world joints alone: ``keep_world: true`` corpora and world corpora,
    which have no stored views: "stored" is a one-line ConfigError for them).
    """
    cache = shards_at_once or pool_shards
    corpus = Corpus(folder, split, cache_shards=cache, verify=verify, world=views == "fresh")
    ds = PoseWindows(corpus, spec, train=train, flip=flip, centre_stride=centre_stride,
                     seed=seed, views=views, view_rule=view_rule)
    sampler: ShardMixSampler | ShardPoolSampler
    if shards_at_once:
        sampler = ShardMixSampler(ds, shards_at_once, seed, shuffle=train)
        stream = ShardStream(ds, sampler, batch_size)
    else:
        sampler = ShardPoolSampler(ds, batch_size, pool_shards, seed, shuffle=train)
        stream = ShardStream(ds, sampler)
    if num_workers > 0:  # workers are re-created per epoch, so they see set_epoch
        return DataLoader(stream, batch_size=None, num_workers=num_workers,
                          collate_fn=_passthrough)
    if shards_at_once:
        return DataLoader(stream, batch_size=None, collate_fn=_passthrough)
    return DataLoader(ds, sampler=sampler, batch_size=None, collate_fn=_passthrough)
