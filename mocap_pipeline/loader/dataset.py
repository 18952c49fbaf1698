"""The dataset of windows: one sample per centre frame, or whole batches at once."""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from ..cameras import mirror_points, normalize_pixels
from ..errors import ConfigError
from ..kinds import WORLD
from .corpus import Corpus, no_stored_views
from .prepared import PreparedCache
from .views import VIEW_RULES, FreshViews, window_tensors
from .windows import (
    KeyframeDraws,
    WindowSpec,
    grid_frames,
    keyframe_mask,
    sample_draws,
    window_indices,
)

# ---------------------------------------------------------------------- the dataset


class PoseWindows(Dataset):
    """One sample per centre frame (every ``centre_stride``-th frame of every clip).

    Parameters
    ----------
    corpus : Corpus, the clips of one split (``Corpus(..., world=True)`` for fresh views)
    spec : WindowSpec, N frames (odd) at output stride s_out, key-frame strides s_in
        (``in_strides``, frames) and the evaluation stride
    train : bool, True: s_in drawn from ``spec.in_strides`` and a random key-frame phase per
        sample (seeded by ``seed``, the epoch set with ``set_epoch`` and the index:
        ``sample_draws``); False: s_in ``spec.eval_stride`` (default the first of
        ``in_strides``) with phase 0, and centres on the output grid
    flip : str, "none", "random" (half of the samples, seeded) or "always": mirrored samples
    centre_stride : int, frames between the centres of consecutive samples of a clip
    seed : int, the seed of every draw (s_in, phase, flip, fresh views)
    views : str, "stored" (the corpus's views) or "fresh" (a view drawn from the corpus's
        rig for each sample and epoch from its world joints, ``loader.views``; samples
        then also hold ``view_camera`` (rig camera index), ``view_yaw_rad`` (rad),
        ``view_offset_m`` (3,) m (the placement of the window's world joints, as
        ``placement.Placement`` has them; 0 for the authors rule), ``view_unplaced``
        (bool: no in_view candidate fitted, the fallback was used) and
        ``view_root_depth_m`` (m, the root depth of the centre frame)); no stored view,
        2D or camera is read. A world corpus (``store: world``) has no stored views:
        "fresh" only, its windows taken from whole sequences
    view_rule : str, fresh views: "in_view" (default) or "authors" (``loader.views``)
    view_root_depth_m : (float, float) or None, m, fresh in_view views: every frame's root
        depth range (None: the rig's own, ``cameras.depth.rig_depth_range``)
    view_device : str or torch.device, where fresh views are computed ("cpu", "cuda"):
        their tensors (pose_2d, pose_3d, root_3d) are returned on it
    view_dtype : torch.float32 (default) or torch.float64, the dtype they are computed in

    ``ds[i]`` builds one sample (the reference); ``ds.batch(indices)`` builds a batch (B,
    ...) of the same samples at once with vectorised gathers (what ``make_loader`` uses);
    ``__getitems__`` (torch's batched fetch) returns that batch as a list of samples.
    """

    def __init__(self, corpus: Corpus, spec: WindowSpec = WindowSpec(), train: bool = True,
                 flip: str = "none", centre_stride: int = 1, seed: int = 0,
                 views: str = "stored", *, view_rule: str = "in_view",
                 view_root_depth_m: tuple[float, float] | None = None,
                 view_device: str | torch.device = "cpu",
                 view_dtype: torch.dtype = torch.float32) -> None:
        if flip not in ("none", "random", "always"):
            raise ConfigError(f"flip must be none, random or always, got {flip!r}")
        if views not in ("stored", "fresh"):
            raise ConfigError(f"views must be stored or fresh, got {views!r}")
        if view_rule not in VIEW_RULES:
            raise ConfigError(f"view_rule must be one of {', '.join(VIEW_RULES)}, got "
                              f"{view_rule!r}")
        if views == "fresh" and not corpus.world:
            raise ConfigError("views='fresh' needs the world joints: open the corpus with "
                              "Corpus(..., world=True)")
        if views == "stored" and corpus.kind == WORLD:
            raise ConfigError(no_stored_views(corpus.folder))
        self.corpus, self.spec, self.train, self.flip = corpus, spec, train, flip
        self.views = FreshViews.of_corpus(
            corpus.folder, corpus.manifest, corpus.root, rule=view_rule,
            root_depth_m=view_root_depth_m, device=view_device, dtype=view_dtype) \
            if views == "fresh" else None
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
        # first frame of each entry's clip in its shard's frames, and the shard's frames
        self._e_start = np.array([corpus.shards[si].starts[ci] for si, ci in self._where],
                                 dtype=np.int64)
        self._e_shard_frames = np.array([corpus.shards[si].frames for si, _ in self._where],
                                        dtype=np.int64)
        self._prepared = PreparedCache(corpus.cache_shards)
        self._planes: tuple[np.ndarray, np.ndarray] | None = None  # fresh views' world
        #: build batches in shared memory (set in DataLoader workers: no copy on hand-over)
        self.shared_outputs = False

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
        if self.views is not None:  # one window of the batched views: the same values
            return {k: v[0] for k, v in self.batch([index]).items()}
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
        grid, idx = window_indices(centre, hi - lo, self.spec)
        j2d, j3d, cam = (arrays["joints_2d"][lo + idx], arrays["joints_3d_camera"][lo + idx],
                         arrays["camera"][clip])
        return self._sample(j2d, j3d, cam, grid, centre, s_in, phase, flip,
                            int(self._clip_base[si] + ci))

    def _sample(self, j2d, j3d, cam, grid, centre, s_in, phase, flip, clip_number):
        """One window from its frames' pixels j2d (M, J, 2) and camera-frame joints j3d
        (M, J, 3) (float32, edge padding done) and its camera (6,) float32."""
        mask = keyframe_mask(grid, s_in, phase)
        p2d = normalize_pixels(j2d, cam[4], cam[5])
        p3d = j3d
        root = p3d[:, self.corpus.root].copy()
        rel = p3d - root[:, None]
        if flip:
            perm = self.corpus.flip_perm
            p2d, rel = mirror_points(p2d, perm), mirror_points(rel, perm)
            root = mirror_points(root)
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

    @property
    def mirrors_world(self) -> bool:
        """True when a flip mirrors the world window before its view is drawn (fresh
        views, authors rule), so a flipped row must come from ``batch(..., flip=)``, not
        from mirroring a batch's tensors."""
        return self.views is not None and self.views.rule.rule == "authors"

    def batch(self, indices: Sequence[int] | np.ndarray,
              flip: Sequence[bool] | np.ndarray | None = None, *,
              keyframes: KeyframeDraws | None = None) -> dict[str, torch.Tensor]:
        """Samples ``indices`` (B,) at once, in that order: the same tensors as
        ``ds[i]`` stacked (``pose_2d`` (B, M, J, 2), ``keyframe_mask`` (B, M), ``pose_3d``
        (B, M, J, 3) metres, ``root_3d`` (B, M, 3) metres, ``camera`` (B, 6), ``in_stride``,
        ``clip``, ``frame`` (B,) int64, ``flipped`` (B,) bool). Fastest when the indices
        are sorted (then each shard's samples are one contiguous block of the output).
        flip: (B,) bool, which samples are mirrored, instead of the dataset's ``flip``
        draws (a sample may then appear twice, plain and mirrored, under one view).
        keyframes: the key-frame strides and shifts of the B samples, given (the
        authors' draws, ``lockstep_draws``) instead of drawn here (training only)."""
        idx = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(idx) and (idx.min() < 0 or idx.max() >= len(self)):
            raise IndexError(f"sample index out of range 0..{len(self) - 1}")
        if flip is not None:
            flip = np.asarray(flip, dtype=bool).reshape(-1)
            if flip.shape != idx.shape:
                raise ValueError(f"flip has {flip.size} values for {idx.size} samples")
        entry = np.searchsorted(self._starts, idx, side="right") - 1
        shard = self._e_shard[entry]
        if len(idx) > 1 and (np.diff(shard) < 0).any():  # build shard-sorted, then reorder
            order = np.argsort(shard, kind="stable")
            given = None if keyframes is None else KeyframeDraws(
                keyframes.in_stride[order], keyframes.shift[order])
            out = self.batch(idx[order], None if flip is None else np.asarray(flip)[order],
                             keyframes=given)
            inverse = torch.from_numpy(np.argsort(order))
            return {k: v[inverse.to(v.device)] for k, v in out.items()}
        centre = (idx - self._starts[entry]) * self.centre_stride
        s_in, phase, drawn = self._draws(idx, centre)
        flip = drawn if flip is None else np.asarray(flip, dtype=bool)
        if keyframes is not None:
            if not self.train:
                raise ValueError("key-frame draws are given for training windows only")
            s_in = np.asarray(keyframes.in_stride, dtype=np.int64)
            phase = keyframes.phase(centre, self.spec.out_stride)
        grid = centre[:, None] + self.spec.offsets()[None]                  # (B, M)
        frame = grid_frames(centre, self._e_len[entry], self.spec)
        mask = (grid - phase[:, None]) % s_in[:, None] == 0
        if self.views is not None:
            out = self._fresh(idx, entry, shard, frame, mask, flip)
        else:
            out = self._gather(entry, shard, frame, mask, flip)
        out = {k: v if isinstance(v, torch.Tensor) else torch.from_numpy(v)
               for k, v in out.items()}
        return out | {
            "keyframe_mask": torch.from_numpy(mask),
            "in_stride": torch.from_numpy(s_in),
            "clip": torch.from_numpy(self._e_clip[entry]),
            "frame": torch.from_numpy(centre),
            "flipped": torch.from_numpy(flip),
        }

    def _draws(self, idx: np.ndarray, centre: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s_in (B,) int64, key-frame phase (B,) int64, flipped (B,) bool) of samples
        idx with centre frames `centre`, as ``__getitem__`` draws them one by one."""
        spec, b = self.spec, len(idx)
        d_stride, d_phase, d_flip = sample_draws(self.seed, self.epoch, idx)
        if self.train:
            strides = np.asarray(spec.in_strides, dtype=np.int64)
            s_in = strides[(d_stride % np.uint64(len(strides))).astype(np.int64)]
            s_out = spec.out_stride
            j = (d_phase % (s_in // s_out).astype(np.uint64)).astype(np.int64)
            phase = (centre % s_out + s_out * j) % s_in
        else:
            s_in = np.full(b, spec.eval_stride or spec.in_strides[0], dtype=np.int64)
            phase = np.zeros(b, dtype=np.int64)
        flip = np.full(b, self.flip == "always") if self.flip != "random" else \
            (d_flip & np.uint64(1)).astype(bool)
        return s_in, phase, flip

    def _gather(self, entry: np.ndarray, shard: np.ndarray, frame: np.ndarray,
                mask: np.ndarray, flip: np.ndarray) -> dict[str, np.ndarray]:
        """The stored views' arrays of a shard-sorted batch: three gathers per shard from
        its PreparedShard (mirrored frames for flipped samples; 2D from its zero frame
        at non-key-frames)."""
        b, m = frame.shape
        nj = len(self.corpus.joint_names)
        mirrored = self.flip != "none" or bool(flip.any())
        fidx = self._e_start[entry][:, None] + frame                         # (B, M)
        frames = self._e_shard_frames[entry][:, None]
        if mirrored:
            fidx += frames * flip[:, None]                   # the mirrored copies
        idx2d = np.where(mask, fidx, frames * (1 + mirrored))   # the zero frame
        tensors, (p2d, p3d, root, camera) = zip(*(
            _buffer(shape, self.shared_outputs)
            for shape in ((b, m, nj, 2), (b, m, nj, 3), (b, m, 3), (b, 6))), strict=True)
        cuts = np.flatnonzero(np.diff(shard)) + 1
        for a, z in zip(np.r_[0, cuts], np.r_[cuts, b], strict=True):
            prep = self._prepared.get(self.corpus, int(shard[a]), mirrored)
            camera[a:z] = prep.camera[self._e_row[entry[a:z]]]
            # indices are in range by construction: mode="clip" skips numpy's buffered
            # bounds check (several times slower with ``out``)
            np.take(prep.rel3d, fidx[a:z], axis=0, out=p3d[a:z], mode="clip")
            np.take(prep.root, fidx[a:z], axis=0, out=root[a:z], mode="clip")
            np.take(prep.norm2d, idx2d[a:z], axis=0, out=p2d[a:z], mode="clip")
        return dict(zip(("pose_2d", "pose_3d", "root_3d", "camera"), tensors, strict=True))

    def _fresh(self, idx: np.ndarray, entry: np.ndarray, shard: np.ndarray,
               frame: np.ndarray, mask: np.ndarray, flip: np.ndarray) -> dict[str, Any]:
        """A shard-sorted batch with views drawn afresh (``views``) from the world joints
        alone (nothing else of the corpus is read), on the views' device. Flipped samples
        are gathered with left and right joints swapped; the authors rule then mirrors the
        world, the in_view rule the image (``window_tensors``)."""
        views = self.views
        planes, roots = self._world_planes(entry, shard, frame, flip)
        world_flip = flip if self.mirrors_world else None
        drawn = views.draw_planes(planes, self.seed, self.epoch, idx, world_flip,
                                  scratch=True, roots=roots)
        out: dict[str, Any] = window_tensors(drawn, self.corpus.root, mask,
                                             None if self.mirrors_world else flip)
        camera = drawn.camera.cpu()
        return out | {"camera": torch.from_numpy(views.intrinsics[camera.numpy()]),
                      "view_camera": camera, "view_yaw_rad": drawn.yaw_rad.cpu(),
                      "view_offset_m": drawn.offset_m.cpu(),
                      "view_unplaced": ~drawn.placed.cpu(),
                      "view_root_depth_m": out["root_3d"][:, frame.shape[1] // 2, 2].cpu()}

    def _world_planes(self, entry: np.ndarray, shard: np.ndarray, frame: np.ndarray,
                      flip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """((3, B, M, J), (3, B, M)) float32 world x, y, z planes (m) of a shard-sorted
        batch's grid frames ``frame`` (B, M) (clip frame indices, edge padding done), of
        every joint and of the root (copied from the joints' planes once gathered: one
        strided copy, cheaper than a gather of its own); rows ``flip`` with their left
        and right joints swapped. The arrays are reused by the next call (their pages
        stay mapped)."""
        b, m = frame.shape
        shape = (3, b, m, len(self.corpus.joint_names))
        if self._planes is None or self._planes[0].shape != shape:
            self._planes = np.empty(shape, np.float32), np.empty(shape[:3], np.float32)
        out, roots = self._planes
        mirrored = bool(flip.any())
        cuts = np.flatnonzero(np.diff(shard)) + 1
        for a, z in zip(np.r_[0, cuts], np.r_[cuts, b], strict=True):
            prep = self._prepared.get_world(self.corpus, int(shard[a]), mirrored)
            fidx = prep.offsets[self._e_row[entry[a:z]]][:, None] + frame[a:z]
            if mirrored:
                fidx += prep.frames * flip[a:z, None]
            for c in range(3):  # in range by construction (see _gather)
                np.take(prep.planes[c], fidx, axis=0, out=out[c, a:z], mode="clip")
        np.copyto(roots, out[..., self.corpus.root])
        return out, roots


def _buffer(shape: tuple[int, ...], shared: bool) -> tuple[torch.Tensor, np.ndarray]:
    """An uninitialised float32 tensor and its NumPy view; shared: in shared memory from
    the start, so that a DataLoader worker hands it over without copying it (torch would
    otherwise copy every tensor of a batch into new shared memory)."""
    if not shared:
        array = np.empty(shape, np.float32)
        return torch.from_numpy(array), array
    # torch's own constructor of shared storage (what ``share_memory_`` uses, minus the copy)
    storage = torch.UntypedStorage._new_shared(4 * math.prod(shape))
    tensor = torch.empty(0, dtype=torch.float32).set_(storage, 0, shape)
    return tensor, tensor.numpy()
