"""Training batches in the authors' order: pass after pass over every window of the corpus.

The stream of a run is a sequence of passes; pass p is an order of all its samples, a
permutation drawn from ``(seed, p)`` (``shuffle="global"``, as the authors' generators
shuffle all windows) or the loader's ``ShardMixSampler`` order (``shuffle="shards"``: a
few shards at a time, for corpora larger than memory; its batches are less diverse, see
``batch_diversity``). Step k takes stream positions ``[k L, (k + 1) L)``, L =
``TrainConfig.loaded_per_step``; a batch may run over the end of a pass into the next (as
the authors' ``dataset.repeat().batch()``), so every sample is used exactly once per
pass and epochs (6,000 steps) are independent of passes.

Samples: with in-batch flips a sample is a window and the batch is the L windows
followed by their mirrors (2L rows; fresh views of the authors' rule: the mirrored world
window through the same camera); with flips as separate samples a pass holds every
window twice (code ``i`` plain, ``i + n`` mirrored), so half of all rows are mirrored;
without flips a sample is a window. Key-frame stride and phase come from ``PoseWindows``
(seeded by seed, ``2 * pass + mirrored`` and the window) or, with ``phase_draw:
authors``, from the stream position (``lockstep_draws``), so a batch depends on the step
number alone: resuming at step k needs no other data-order state.
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np
import torch
from torch.utils.data import Dataset

from mocap_pipeline.cameras import mirror_points
from mocap_pipeline.loader import KeyframeDraws, PoseWindows, ShardMixSampler, lockstep_draws


def mirror(pose_2d: torch.Tensor, pose_3d: torch.Tensor, perm: torch.Tensor
           ) -> tuple[torch.Tensor, torch.Tensor]:
    """Mirror images (``cameras.mirror_points``) of a batch's poses.

    Parameters
    ----------
    pose_2d : tensor (B, M, J, 2), normalised 2D
    pose_3d : tensor (B, M, J, 3), camera-frame metres
    perm : LongTensor (J,), the corpus's flip permutation (left / right joints swapped)
    """
    return mirror_points(pose_2d, perm), mirror_points(pose_3d, perm)


class WindowStream:
    """Which samples each training step uses (see the module docstring).

    dataset: the training windows (n of them); per_step: samples per step (L);
    separate_flips: each window twice per pass, plain and mirrored. Data-parallel
    (``uplift.distributed``): rank `rank` of `world` takes the contiguous ``L / world``
    positions ``[k L + rank L / world, k L + (rank + 1) L / world)`` of step k, so the
    ranks' shares of a step are disjoint and make up its L samples."""

    def __init__(self, dataset: PoseWindows, per_step: int, separate_flips: bool = False,
                 shuffle: str = "global", shards_at_once: int = 4, seed: int = 0, *,
                 rank: int = 0, world: int = 1) -> None:
        if shuffle not in ("global", "shards"):
            raise ValueError(f"shuffle must be global or shards, got {shuffle!r}")
        if per_step % world or not 0 <= rank < world:
            raise ValueError(f"{per_step} samples per step do not divide among {world} ranks")
        self.rank, self.world = rank, world
        self.n = len(dataset)
        if self.n == 0:
            raise ValueError("the training split has no windows")
        self.per_step, self.separate_flips = per_step, separate_flips
        self.shuffle, self.seed = shuffle, seed
        self.pass_length = 2 * self.n if separate_flips else self.n
        self._sampler = ShardMixSampler(dataset, shards_at_once, seed) \
            if shuffle == "shards" else None
        self._orders: OrderedDict[int, np.ndarray] = OrderedDict()

    def pass_order(self, p: int) -> np.ndarray:
        """(pass_length,) int64 sample codes of pass `p` in the order they are used."""
        if p in self._orders:
            return self._orders[p]
        if self._sampler is None:
            order = np.random.default_rng((self.seed, p)).permutation(self.pass_length)
        else:
            self._sampler.set_epoch(p)
            parts = []
            for g, group in enumerate(self._sampler.groups()):
                if self.separate_flips:
                    rng = np.random.default_rng((self.seed, p, g))
                    group = rng.permutation(np.concatenate([group, group + self.n]))
                parts.append(group)
            order = np.concatenate(parts).astype(np.int64)
        self._orders[p] = order
        while len(self._orders) > 2:  # a batch spans at most two passes
            self._orders.popitem(last=False)
        return order

    def positions(self, step: int) -> np.ndarray:
        """(L / world,) int64 stream positions of 0-based step `step` this rank loads:
        ``[k L, (k + 1) L)`` in one process."""
        share = self.per_step // self.world
        first = step * self.per_step + self.rank * share
        return np.arange(first, first + share, dtype=np.int64)

    def codes(self, step: int) -> tuple[np.ndarray, np.ndarray]:
        """(sample codes (L / world,), pass of each) of 0-based step `step`."""
        passes, offsets = np.divmod(self.positions(step), self.pass_length)
        codes = np.empty_like(offsets)
        for p in np.unique(passes):
            sel = passes == p
            codes[sel] = self.pass_order(int(p))[offsets[sel]]
        return codes, passes

    def windows(self, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(window index, mirrored bool, pass), each (L / world,), of step `step`."""
        codes, passes = self.codes(step)
        return codes % self.n, codes >= self.n, passes


class StreamBatches(Dataset):
    """Map-style dataset whose item k is the whole batch of step k (for a DataLoader with
    ``batch_size=None``; workers then build whole batches). Items hold ``pose_2d``
    (B, M, J, 2), ``keyframe_mask`` (B, M), ``pose_3d`` (B, M, J, 3) root-relative metres,
    ``root_3d`` (B, M, 3) metres (mirrored with its row), ``camera`` (B, 6) px (the view's,
    also for a mirrored row), and per row ``index`` (window), ``clip``, ``frame``
    (centre), ``mirrored``, ``pass``; with fresh views also ``view_unplaced`` and
    ``view_root_depth_m``. A mirrored row mirrors the image of its window (stored
    views, in_view), or with the authors' rule (``PoseWindows.mirrors_world``) is the
    world window mirrored, projected through the camera of its pass (an in-batch mirror:
    the camera of the window it follows).

    phase_draw: "uniform" (the windows' own draws, seeded by seed, pass and window) or
    "authors" (``lockstep_draws``: the draws the authors' generators give the window at
    each stream position; with in-batch flips a mirror shares its window's draw, as
    theirs)."""

    def __init__(self, dataset: PoseWindows, stream: WindowStream, in_batch_flip: bool,
                 flip_perm: np.ndarray | list[int], phase_draw: str = "uniform") -> None:
        if phase_draw not in ("uniform", "authors"):
            raise ValueError(f"phase_draw must be uniform or authors, got {phase_draw!r}")
        self.dataset, self.stream, self.in_batch_flip = dataset, stream, in_batch_flip
        self.perm = torch.as_tensor(np.asarray(flip_perm), dtype=torch.long)
        self.phase_draw = phase_draw

    def __len__(self) -> int:  # steps of one pass, for progress bars; any step is valid
        return -(-self.stream.pass_length // self.stream.per_step)

    def __getitem__(self, step: int) -> dict[str, torch.Tensor]:
        index, mirrored, passes = self.stream.windows(int(step))
        keyframes = lockstep_draws(self.stream.seed, self.stream.positions(int(step)),
                                   self.dataset.spec) if self.phase_draw == "authors" else None
        epochs = 2 * passes + mirrored.astype(np.int64)
        if self.dataset.mirrors_world:
            return self._world_mirrors(index, mirrored, passes, epochs, keyframes)
        batch = _stack_rows(self.dataset, index, epochs, keyframes=keyframes)
        batch["index"] = torch.as_tensor(index)
        batch["mirrored"] = torch.as_tensor(mirrored)
        batch["pass"] = torch.as_tensor(passes)
        if mirrored.any():
            sel = batch["mirrored"].to(batch["pose_2d"].device)
            batch["pose_2d"][sel], batch["pose_3d"][sel] = mirror(
                batch["pose_2d"][sel], batch["pose_3d"][sel], self.perm.to(sel.device))
            batch["root_3d"][sel] = mirror_points(batch["root_3d"][sel])
        if self.in_batch_flip:
            perm = self.perm.to(batch["pose_2d"].device)
            f2, f3 = mirror(batch["pose_2d"], batch["pose_3d"], perm)
            batch = {"pose_2d": torch.cat([batch["pose_2d"], f2]),
                     "pose_3d": torch.cat([batch["pose_3d"], f3]),
                     "root_3d": torch.cat([batch["root_3d"], mirror_points(batch["root_3d"])]),
                     "mirrored": torch.cat([batch["mirrored"], ~batch["mirrored"]]),
                     **{k: torch.cat([batch[k], batch[k]]) for k in
                        ("keyframe_mask", "camera", "clip", "frame", "index", "pass",
                         *_VIEW_KEYS) if k in batch}}
        return batch

    def _world_mirrors(self, index: np.ndarray, mirrored: np.ndarray, passes: np.ndarray,
                       epochs: np.ndarray, keyframes: KeyframeDraws | None
                       ) -> dict[str, torch.Tensor]:
        """The batch when a flip mirrors the world window (fresh views, authors rule):
        mirrored rows are built mirrored by the dataset, an in-batch mirror under the
        camera of the window it mirrors (same pass: same draws, key-frames included)."""
        if self.in_batch_flip:
            index, passes = np.r_[index, index], np.r_[passes, passes]
            epochs, mirrored = np.r_[epochs, epochs], np.r_[mirrored, ~mirrored]
            if keyframes is not None:
                keyframes = KeyframeDraws(np.r_[keyframes.in_stride, keyframes.in_stride],
                                          np.r_[keyframes.shift, keyframes.shift])
        batch = _stack_rows(self.dataset, index, epochs, mirrored, keyframes)
        batch["index"] = torch.as_tensor(index)
        batch["mirrored"] = torch.as_tensor(mirrored)
        batch["pass"] = torch.as_tensor(passes)
        return batch


#: per-row fields of fresh views (``loader.views``): the in_view fallback flag and the
#: centre frame's root depth (m)
_VIEW_KEYS = ("view_unplaced", "view_root_depth_m")
_ROW_KEYS = ("pose_2d", "keyframe_mask", "pose_3d", "root_3d", "camera", "clip", "frame",
             *_VIEW_KEYS)


def _stack_rows(dataset: PoseWindows, index: np.ndarray, epochs: np.ndarray,
                flip: np.ndarray | None = None, keyframes: KeyframeDraws | None = None
                ) -> dict[str, torch.Tensor]:
    """``dataset[index[r]]`` under epoch ``epochs[r]`` for every row r (mirrored where
    ``flip[r]``, when given), stacked: built with the dataset's batched path, one call
    per distinct epoch (a step spans one or two passes, plain and mirrored), then put
    back in row order; `keyframes`: the rows' key-frame draws, given."""
    out: dict[str, torch.Tensor] = {}
    for epoch in np.unique(epochs):
        rows = np.flatnonzero(epochs == epoch)
        dataset.set_epoch(int(epoch))
        given = None if keyframes is None else KeyframeDraws(keyframes.in_stride[rows],
                                                             keyframes.shift[rows])
        part = dataset.batch(index[rows], None if flip is None else flip[rows],
                             keyframes=given)
        for k in _ROW_KEYS:
            if k not in part:
                continue
            if k not in out:
                out[k] = torch.empty((len(index), *part[k].shape[1:]), dtype=part[k].dtype,
                                     device=part[k].device)
            out[k][torch.as_tensor(rows, device=part[k].device)] = part[k]
    return out


def batch_diversity(dataset: PoseWindows, stream: WindowStream, steps: int
                    ) -> dict[str, float]:
    """Mean number of distinct clips and distinct shards among the windows loaded by each
    of the first `steps` steps of `stream` (mirrors not counted twice)."""
    clips, shards = [], []
    for step in range(steps):
        index, _, _ = stream.windows(step)
        where = {dataset.locate(int(i))[:2] for i in index}  # (shard, clip in shard)
        clips.append(len(where))
        shards.append(len({s for s, _ in where}))
    return {"clips_per_batch": float(np.mean(clips)),
            "shards_per_batch": float(np.mean(shards)),
            "windows_per_batch": float(stream.per_step)}
