"""The dataset of windows: one sample per centre frame, or whole batches at once."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch
from torch.utils.data import Dataset

from ..errors import ConfigError
from .corpus import Corpus
from .windows import WindowSpec, keyframe_mask, sample_draws, window_indices

# ---------------------------------------------------------------------- the dataset


class PoseWindows(Dataset):
    """One sample per centre frame (every ``centre_stride``-th frame of every clip).

    train: random s_in from ``spec.in_strides`` and random key-frame phase per sample
    (seeded by ``seed``, the epoch set with ``set_epoch`` and the index: ``sample_draws``);
    otherwise s_in ``spec.eval_stride`` (default the first of ``in_strides``) with phase 0.
    flip: "none", "random" (half of the samples, seeded), or "always".

    ``ds[i]`` builds one sample (the reference); ``ds.batch(indices)`` builds a batch (B,
    ...) of the same samples at once with vectorised gathers (what ``make_loader`` uses);
    ``__getitems__`` (torch's batched fetch) returns that batch as a list of samples.
    """

    def __init__(self, corpus: Corpus, spec: WindowSpec = WindowSpec(), train: bool = True,
                 flip: str = "none", centre_stride: int = 1, seed: int = 0) -> None:
        if flip not in ("none", "random", "always"):
            raise ConfigError(f"flip must be none, random or always, got {flip!r}")
        self.corpus, self.spec, self.train, self.flip = corpus, spec, train, flip
        self.seed, self.epoch = seed, 0
        if not train:  # evaluation centres are output frames: key-frames then lie on the grid
            centre_stride = math.lcm(centre_stride, spec.out_stride)
        counts, self._where = [], []
        for si, lengths in enumerate(corpus.clip_lengths()):
            for ci, n in enumerate(lengths):
                counts.append((int(n) + centre_stride - 1) // centre_stride)
                self._where.append((si, ci))
        self.centre_stride = centre_stride
        self._starts = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        self._clip_base = np.cumsum([0] + [len(s.clip_ids) for s in corpus.shards])
        # per (shard, clip) entry: shard, clip row in the shard file, frames, clip number
        where = np.array(self._where, dtype=np.int64).reshape(-1, 2)
        self._e_shard = where[:, 0]
        self._e_row = np.array([corpus.shards[si].clip_ids[ci] for si, ci in self._where],
                               dtype=np.int64)
        self._e_len = np.array([corpus.shards[si].lengths[ci] for si, ci in self._where],
                               dtype=np.int64)
        self._e_clip = (self._clip_base[self._e_shard] + where[:, 1]).astype(np.int64)

    def __len__(self) -> int:
        return int(self._starts[-1])

    def set_epoch(self, epoch: int) -> None:
        """New random strides, phases and flips for training epoch `epoch`."""
        self.epoch = epoch

    def locate(self, index: int) -> tuple[int, int, int]:
        """(shard, clip within the shard's kept clips, centre frame) of sample `index`."""
        k = int(np.searchsorted(self._starts, index, side="right") - 1)
        si, ci = self._where[k]
        return si, ci, int(index - self._starts[k]) * self.centre_stride

    def shard_of(self, index: int) -> int:
        return self.locate(index)[0]

    def __getitem__(self, index: int | Sequence[int]) -> dict[str, torch.Tensor]:
        """Sample `index`; a sequence of indices (a batch sampler's batch): ``batch``."""
        if not isinstance(index, (int, np.integer)):
            return self.batch(index)
        if not 0 <= index < len(self):
            raise IndexError(index)
        si, ci, centre = self.locate(index)
        shard = self.corpus.shards[si]
        arrays = self.corpus.shard_arrays(si)
        clip = int(shard.clip_ids[ci])
        lo, hi = int(arrays["offsets"][clip]), int(arrays["offsets"][clip + 1])
        d_stride, d_phase, d_flip = (int(d[0]) for d in
                                     sample_draws(self.seed, self.epoch, np.array([index])))
        if self.train:
            s_in = self.spec.in_strides[d_stride % len(self.spec.in_strides)]
            s_out = self.spec.out_stride
            phase = (centre % s_out + s_out * (d_phase % (s_in // s_out))) % s_in
        else:
            s_in, phase = self.spec.eval_stride or self.spec.in_strides[0], 0
        flip = self.flip == "always" or (self.flip == "random" and bool(d_flip & 1))
        return self._sample(arrays, lo, hi, clip, centre, s_in, phase, flip,
                            int(self._clip_base[si] + ci))

    def _sample(self, arrays, lo, hi, clip, centre, s_in, phase, flip, clip_number):
        grid, idx = window_indices(centre, hi - lo, self.spec)
        mask = keyframe_mask(grid, s_in, phase)
        cam = arrays["camera"][clip]
        w, h = cam[4], cam[5]
        p2d = arrays["joints_2d"][lo + idx] / w * 2 - np.array([1.0, h / w], np.float32)
        p3d = arrays["joints_3d_camera"][lo + idx]
        root = p3d[:, self.corpus.root].copy()
        rel = p3d - root[:, None]
        if flip:
            perm = self.corpus.flip_perm
            p2d, rel = p2d[:, perm] * [-1.0, 1.0], rel[:, perm] * [-1.0, 1.0, 1.0]
            root = root * [-1.0, 1.0, 1.0]
        p2d = np.where(mask[:, None, None], p2d, 0.0)
        return {
            "pose_2d": torch.as_tensor(p2d, dtype=torch.float32),
            "keyframe_mask": torch.as_tensor(mask),
            "pose_3d": torch.as_tensor(rel, dtype=torch.float32),
            "root_3d": torch.as_tensor(root, dtype=torch.float32),
            "camera": torch.as_tensor(cam),
            "in_stride": torch.tensor(s_in),
            "clip": torch.tensor(clip_number),
            "frame": torch.tensor(centre),
            "flipped": torch.tensor(flip),
        }


    def __getitems__(self, indices: Sequence[int]) -> list[dict[str, torch.Tensor]]:
        """torch's batched fetch: the samples of ``batch(indices)``, one dict each."""
        b = self.batch(indices)
        return [{k: v[i] for k, v in b.items()} for i in range(len(indices))]

    def batch(self, indices: Sequence[int] | np.ndarray) -> dict[str, torch.Tensor]:
        """Samples ``indices`` (B,) at once, in that order: the same tensors as
        ``ds[i]`` stacked (``pose_2d`` (B, M, J, 2), ``keyframe_mask`` (B, M), ``pose_3d``
        (B, M, J, 3) metres, ``root_3d`` (B, M, 3) metres, ``camera`` (B, 6), ``in_stride``,
        ``clip``, ``frame`` (B,) int64, ``flipped`` (B,) bool). Fastest when the indices
        are sorted (then each shard's samples are one contiguous block of the output)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(idx) and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"sample index out of range 0..{len(self) - 1}")
        entry = np.searchsorted(self._starts, idx, side="right") - 1
        shard = self._e_shard[entry]
        if len(idx) > 1 and (np.diff(shard) < 0).any():  # build shard-sorted, then reorder
            order = np.argsort(shard, kind="stable")
            out = self.batch(idx[order])
            inverse = torch.from_numpy(np.argsort(order))
            return {k: v[inverse] for k, v in out.items()}
        spec, b = self.spec, len(idx)
        centre = (idx - self._starts[entry]) * self.centre_stride
        s_out = spec.out_stride
        d_stride, d_phase, d_flip = sample_draws(self.seed, self.epoch, idx)
        if self.train:
            strides = np.asarray(spec.in_strides, dtype=np.int64)
            s_in = strides[(d_stride % np.uint64(len(strides))).astype(np.int64)]
            j = (d_phase % (s_in // s_out).astype(np.uint64)).astype(np.int64)
            phase = (centre % s_out + s_out * j) % s_in
        else:
            s_in = np.full(b, spec.eval_stride or spec.in_strides[0], dtype=np.int64)
            phase = np.zeros(b, dtype=np.int64)
        flip = np.full(b, self.flip == "always") if self.flip != "random" else \
            (d_flip & np.uint64(1)).astype(bool)
        grid = centre[:, None] + spec.offsets()[None]                       # (B, M)
        frame = np.clip(grid, 0, self._e_len[entry][:, None] - 1)
        mask = (grid - phase[:, None]) % s_in[:, None] == 0
        m, nj = spec.tokens, len(self.corpus.joint_names)
        p2d = np.zeros((b, m, nj, 2), np.float32)
        p3d = np.empty((b, m, nj, 3), np.float32)
        camera = np.empty((b, 6), np.float32)
        cuts = np.flatnonzero(np.diff(shard)) + 1
        for a, z in zip(np.r_[0, cuts], np.r_[cuts, b], strict=True):
            arrays = self.corpus.shard_arrays(int(shard[a]))
            rows = self._e_row[entry[a:z]]
            fidx = arrays["offsets"][rows][:, None] + frame[a:z]            # (b, M)
            np.take(arrays["joints_3d_camera"], fidx, axis=0, out=p3d[a:z])
            camera[a:z] = arrays["camera"][rows]
            # 2D only at key-frames (zero elsewhere): x / w * 2 - [1, h / w]
            kb, km = np.nonzero(mask[a:z])
            cam = camera[a:z][kb]
            w = cam[:, 4, None, None]
            off = np.stack([np.ones_like(cam[:, 4]), cam[:, 5] / cam[:, 4]], 1)[:, None]
            p2d[a + kb, km] = arrays["joints_2d"][fidx[kb, km]] / w * 2 - off
        root = p3d[:, :, self.corpus.root].copy()                           # (B, M, 3)
        p3d -= root[:, :, None]
        if flip.any():
            f, perm = np.flatnonzero(flip), self.corpus.flip_perm
            sign3 = np.array([-1.0, 1.0, 1.0], np.float32)
            p3d[f] = p3d[f][:, :, perm] * sign3
            p2d[f] = p2d[f][:, :, perm] * np.array([-1.0, 1.0], np.float32)
            root[f] *= sign3
        return {
            "pose_2d": torch.from_numpy(p2d),
            "keyframe_mask": torch.from_numpy(mask),
            "pose_3d": torch.from_numpy(p3d),
            "root_3d": torch.from_numpy(root),
            "camera": torch.from_numpy(camera),
            "in_stride": torch.from_numpy(s_in),
            "clip": torch.from_numpy(self._e_clip[entry]),
            "frame": torch.from_numpy(centre),
            "flipped": torch.from_numpy(flip),
        }
