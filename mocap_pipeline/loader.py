"""Training windows from a corpus: the paper's sparse-to-dense samples as torch tensors.

A sample is centred on one frame t of one clip. Its output grid holds ``M = (N - 1) /
s_out + 1`` frames ``t + s_out * k`` for ``k = -(M - 1) / 2 .. (M - 1) / 2`` (N = 351,
s_out = 5 gives 71; N = 81, s_out = 2 gives 41). Grid frames past a clip's ends repeat its
first / last frame (edge padding). A grid frame is a key-frame when its frame index is a
multiple of s_in plus a phase. Training: every frame is a centre, s_in is drawn from
``in_strides`` and the phase among those that put key-frames on the sample's grid
(``phase = t mod s_out + s_out * j``). Evaluation: key-frames start at the first frame
(phase 0) and the centres are the output frames (t multiple of s_out), as at inference.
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

import functools
import json
import math
import os
import warnings
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, IterableDataset, Sampler, get_worker_info

from .errors import ConfigError
from .files import sha256_file
from .regressors import joint_set_from_dict
from .shards import SYNTHETIC_NOTICE, read_shard_data, unfinished_run


@dataclass(frozen=True)
class WindowSpec:
    """Window of ``frames`` (N, odd) at output stride ``out_stride`` (s_out); key-frame
    strides ``in_strides`` (s_in, multiples of s_out); ``eval_stride`` for evaluation."""

    frames: int = 81
    out_stride: int = 2
    in_strides: tuple[int, ...] = (4, 10, 20)
    eval_stride: int | None = None

    def __post_init__(self) -> None:
        if self.frames < 1 or self.frames % 2 == 0:
            raise ConfigError(f"window frames must be odd and positive, got {self.frames}")
        if (self.frames - 1) % (2 * self.out_stride):
            raise ConfigError(f"(frames - 1) = {self.frames - 1} must be a multiple of "
                              f"2 * out_stride = {2 * self.out_stride}")
        for s in self.in_strides + ((self.eval_stride,) if self.eval_stride else ()):
            if s % self.out_stride:
                raise ConfigError(f"input stride {s} is not a multiple of the output "
                                  f"stride {self.out_stride}")

    @property
    def tokens(self) -> int:
        """M, frames on the output grid."""
        return (self.frames - 1) // self.out_stride + 1

    def offsets(self) -> np.ndarray:
        """(M,) frame offsets of the output grid from the centre."""
        half = (self.tokens - 1) // 2
        return np.arange(-half, half + 1) * self.out_stride


def window_indices(centre: int, num_frames: int, spec: WindowSpec) -> tuple[np.ndarray,
                                                                             np.ndarray]:
    """(grid frame indices (M,), clamped into the clip for edge padding (M,))."""
    grid = centre + spec.offsets()
    return grid, np.clip(grid, 0, num_frames - 1)


def keyframe_mask(grid: np.ndarray, in_stride: int, phase: int) -> np.ndarray:
    """(M,) bool: frame index = phase (mod in_stride)."""
    return (grid - phase) % in_stride == 0


_M64 = (1 << 64) - 1


def _mix64(z: np.ndarray) -> np.ndarray:
    """splitmix64's finaliser on uint64 arrays (wrapping arithmetic)."""
    z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    return z ^ (z >> np.uint64(31))


def sample_draws(seed: int, epoch: int, index: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                      np.ndarray]:
    """Three independent uint64 random words per sample index (B,), a pure function of
    (seed, epoch, index), so that one sample and a batch of samples draw the same values."""
    index = np.asarray(index, dtype=np.int64).astype(np.uint64)
    with np.errstate(over="ignore"):
        key = _mix64(np.array([seed & _M64], dtype=np.uint64))
        key = _mix64(key ^ np.uint64(epoch & _M64))
        base = _mix64(key + index * np.uint64(0x9E3779B97F4A7C15))
        return tuple(_mix64(base ^ np.uint64(k)) for k in (1, 2, 3))  # type: ignore[return-value]


# ---------------------------------------------------------------------- the corpus


class SyntheticDataWarning(UserWarning):
    """A corpus made with the synthetic body models (not SMPL) is being read."""


@functools.cache
def _warn_synthetic(folder: Path) -> None:
    """Warn once per corpus folder and process, however many loaders (train, val) open it."""
    warnings.warn(f"{folder}: {SYNTHETIC_NOTICE}", SyntheticDataWarning, stacklevel=3)


@dataclass
class _Shard:
    path: Path
    clip_ids: np.ndarray      # (n,) clip numbers within the shard, of the split
    lengths: np.ndarray       # (n,) frames of those clips
    stat: tuple[int, int] = (0, 0)   # (bytes, mtime ns) when it was checked


class ShardIntegrityError(ConfigError):
    """A shard differs from what the corpus manifest records (corrupt, replaced, edited)."""


_FIX = ("the corpus is damaged or was changed after it was written: run `mocap-pipeline "
        "validate CORPUS` to see every problem, then rerun the same `mocap-pipeline run` "
        "command (it redoes the shards whose checksum differs)")


def _refuse(path: Path, check: str, detail: str) -> ShardIntegrityError:
    return ShardIntegrityError(f"{path}: {check}: {detail}; {_FIX}")


def _first_line(error: BaseException) -> str:
    text = str(error).strip()
    return (text.splitlines()[0] if text else type(error).__name__)[:300]


def clip_table(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(num_frames (n,), split (n,)) of a shard's clips, without reading any frames."""
    data = read_shard_data(path, only=("num_frames", "split"))
    return (data.columns["num_frames"].astype(np.int64),
            np.asarray(data.columns["split"], dtype=object))


#: what the loader reads of a shard (frames it does not use, e.g. world joints, stay on disk)
_LOADER_COLUMNS = ("joints_2d", "joints_3d_camera", "camera_fx", "camera_fy", "camera_cx",
                   "camera_cy", "camera_width", "camera_height")


def _file_stat(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_size, st.st_mtime_ns


class Corpus:
    """A corpus folder (``manifest.json`` + shards), restricted to some splits.

    Shards are read on demand and kept in a small LRU cache (``cache_shards``), so a
    corpus larger than memory works with a sampler that visits a few shards at a time
    (``ShardMixSampler``, ``ShardPoolSampler``).

    Integrity (before any sample can be built): every listed shard must exist with the
    manifest's size, clip and frame counts, and joint set (name and joint names in the
    shard's metadata); with ``verify`` (default) also the manifest's sha256 of its bytes
    (hashed once, at opening, in threads), and Parquet page checksums are checked on every
    read of frames. A shard whose size or modification time changes after it was checked
    is refused when its frames are read. Failures raise ``ShardIntegrityError`` naming
    the shard file and the fix.
    """

    def __init__(self, folder: str | Path, splits: Sequence[str] | str | None = "train",
                 cache_shards: int = 4, verify: bool = True) -> None:
        self.folder = Path(folder)
        self.verify = verify
        unfinished = unfinished_run(self.folder)
        if unfinished:
            raise ConfigError(unfinished)
        try:
            self.manifest = json.loads((self.folder / "manifest.json").read_text())
        except OSError:
            raise ConfigError(f"{self.folder}: no manifest.json (not a corpus folder; run "
                              "`mocap-pipeline run` first)") from None
        wanted = {splits} if isinstance(splits, str) else set(splits) if splits else None
        if self.manifest.get("synthetic_body_models"):
            _warn_synthetic(self.folder.resolve())
        # joint_set_from_dict validates names, parents, root and the flip lists
        js = joint_set_from_dict(self.manifest["joint_set"], str(self.folder / "manifest.json"))
        self.joint_set_name: str = js.name
        self.joint_names: list[str] = js.names
        self.root: int = js.root
        self.flip_perm = js.flip_permutation()
        listed = self.manifest["shards"]
        stats = [self._check_file(s) for s in listed]
        if verify:
            self._check_hashes(listed)
        self.shards: list[_Shard] = []
        for s, stat in zip(listed, stats, strict=True):
            lengths, split = self._clip_table(s)
            keep = np.nonzero([wanted is None or x in wanted for x in split])[0]
            if len(keep):
                self.shards.append(_Shard(self.folder / s["path"], keep, lengths[keep], stat))
        self.cache_shards = cache_shards
        self._cache: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()

    def _check_file(self, shard: dict) -> tuple[int, int]:
        path = self.folder / shard["path"]
        try:
            stat = _file_stat(path)
        except OSError:
            raise _refuse(path, "open", "listed in manifest.json but missing") from None
        if stat[0] != shard["bytes"]:
            raise _refuse(path, "size", f"{stat[0]} bytes, manifest.json says {shard['bytes']}")
        return stat

    def _check_hashes(self, listed: list[dict]) -> None:
        paths = [self.folder / s["path"] for s in listed]
        with ThreadPoolExecutor(max(1, min(8, os.cpu_count() or 1))) as pool:
            digests = list(pool.map(sha256_file, paths))  # hashlib releases the GIL
        for path, shard, digest in zip(paths, listed, digests, strict=True):
            if digest != shard["sha256"]:
                raise _refuse(path, "sha256", "its bytes differ from the checksum in "
                              "manifest.json (corrupt, or another file under this name)")

    def _clip_table(self, shard: dict) -> tuple[np.ndarray, np.ndarray]:
        path = self.folder / shard["path"]
        try:
            data = read_shard_data(path, verify=self.verify, only=("num_frames", "split"))
        except Exception as error:  # any reader failure (BadInput, Arrow, HDF5, CRC)
            raise _refuse(path, "read", f"unreadable ({_first_line(error)})") from error
        meta = data.meta
        if meta.get("joint_set") != self.joint_set_name or \
                list(meta.get("joint_names", [])) != self.joint_names:
            raise _refuse(path, "joint_set", f"the shard holds joint set "
                          f"{meta.get('joint_set')!r} ({len(meta.get('joint_names', []))} "
                          f"joints), manifest.json says {self.joint_set_name!r} "
                          f"({len(self.joint_names)} joints, or other names)")
        lengths = data.columns["num_frames"].astype(np.int64)
        if len(lengths) != shard["clips"] or int(lengths.sum()) != shard["frames"]:
            raise _refuse(path, "counts", f"holds {len(lengths)} clips / {int(lengths.sum())}"
                          f" frames, manifest.json says {shard['clips']} / {shard['frames']}")
        return lengths, np.asarray(data.columns["split"], dtype=object)

    @property
    def num_clips(self) -> int:
        return sum(len(s.clip_ids) for s in self.shards)

    def clip_lengths(self) -> list[np.ndarray]:
        return [s.lengths for s in self.shards]

    def shard_arrays(self, index: int) -> dict[str, np.ndarray]:
        """Frames and per-clip camera values of shard `index` (cached): ``joints_2d``
        (F, J, 2) pixels, ``joints_3d_camera`` (F, J, 3) metres, ``offsets`` (clips + 1,)
        frame offsets of the shard's clips, ``camera`` (clips, 6) float32."""
        if index in self._cache:
            self._cache.move_to_end(index)
            return self._cache[index]
        shard = self.shards[index]
        if self.verify:
            try:
                stat = _file_stat(shard.path)
            except OSError:
                raise _refuse(shard.path, "open", "missing (removed after it was checked)") \
                    from None
            if stat != shard.stat:
                raise _refuse(shard.path, "changed", "size or modification time changed "
                              "after the loader checked its sha256")
        try:
            data = read_shard_data(shard.path, verify=self.verify, only=_LOADER_COLUMNS)
        except Exception as error:  # any reader failure (BadInput, Arrow, HDF5, CRC)
            raise _refuse(shard.path, "read", f"unreadable ({_first_line(error)})") from error
        c = data.columns
        arrays = {
            "joints_2d": data.frames["joints_2d"],
            "joints_3d_camera": data.frames["joints_3d_camera"],
            "offsets": data.offsets["joints_3d_camera"],
            "camera": np.stack([c["camera_fx"], c["camera_fy"], c["camera_cx"], c["camera_cy"],
                                c["camera_width"], c["camera_height"]], 1).astype(np.float32),
        }
        self._cache[index] = arrays
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return arrays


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


class ShardMixSampler(Sampler[int]):
    """Every sample once per epoch, in random order, visiting ``shards_at_once`` shards at a
    time so a corpus larger than memory streams through the shard cache."""

    def __init__(self, dataset: PoseWindows, shards_at_once: int = 4, seed: int = 0,
                 shuffle: bool = True) -> None:
        self.dataset, self.k, self.seed, self.shuffle = dataset, shards_at_once, seed, shuffle
        self.epoch = 0
        starts = dataset._starts
        by_shard: dict[int, list[tuple[int, int]]] = {}
        for k, (si, _) in enumerate(dataset._where):
            by_shard.setdefault(si, []).append((int(starts[k]), int(starts[k + 1])))
        self._ranges = [by_shard[s] for s in sorted(by_shard)]

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return len(self.dataset)

    def groups(self) -> Iterator[np.ndarray]:
        """The epoch's sample indices, one array per group of ``shards_at_once`` shards."""
        rng = np.random.default_rng((self.seed, self.epoch))
        order = rng.permutation(len(self._ranges)) if self.shuffle else \
            np.arange(len(self._ranges))
        for g in range(0, len(order), self.k):
            idx = np.concatenate([np.arange(a, b) for s in order[g:g + self.k]
                                  for a, b in self._ranges[s]])
            yield rng.permutation(idx) if self.shuffle else idx

    def __iter__(self) -> Iterator[int]:
        for group in self.groups():
            yield from group.tolist()


class ShardPoolSampler(Sampler[list[int]]):
    """Batches of sample indices (a batch sampler): every sample once per epoch, drawn
    across a pool of ``pool_shards`` open shards.

    Shards enter the pool in a random order; each batch takes its samples from the pool's
    shards in proportion to what each has left (a uniformly random interleaving of the
    pool's remaining samples), and a shard that runs out is replaced by the next one. So
    at most ``pool_shards`` shards are needed at a time (the Corpus must cache that many:
    memory is bounded by ``pool_shards`` shards per process). Each batch's indices are
    sorted (shard-major), which ``PoseWindows.batch`` gathers fastest. shuffle=False: the
    samples in order, in consecutive batches.
    """

    def __init__(self, dataset: PoseWindows, batch_size: int = 512, pool_shards: int = 32,
                 seed: int = 0, shuffle: bool = True, drop_last: bool = False) -> None:
        if pool_shards < 1 or batch_size < 1:
            raise ConfigError("pool_shards and batch_size must be positive")
        if dataset.corpus.cache_shards < pool_shards:
            raise ConfigError(f"pool_shards={pool_shards} needs a Corpus with cache_shards >= "
                              f"{pool_shards} (has {dataset.corpus.cache_shards})")
        self.dataset, self.batch_size, self.pool = dataset, batch_size, pool_shards
        self.seed, self.shuffle, self.drop_last, self.epoch = seed, shuffle, drop_last, 0
        self._ranges = ShardMixSampler(dataset, 1, seed, shuffle)._ranges

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        n = len(self.dataset)
        return n // self.batch_size if self.drop_last else -(-n // self.batch_size)

    def __iter__(self) -> Iterator[list[int]]:
        for batch in self.batches():
            yield batch.tolist()

    def batches(self, worker: int = 0, workers: int = 1) -> Iterator[np.ndarray]:
        """The epoch's batches (sorted index arrays); with ``workers``, worker ``worker``'s
        share: the shards order[worker::workers], with a pool of its own."""
        rng = np.random.default_rng((self.seed, self.epoch))
        order = rng.permutation(len(self._ranges)) if self.shuffle else \
            np.arange(len(self._ranges))
        rng = np.random.default_rng((self.seed, self.epoch, worker))
        queue = [np.concatenate([np.arange(a, b) for a, b in self._ranges[s]])
                 for s in order[worker::workers]]
        if not self.shuffle:
            flat = np.concatenate(queue) if queue else np.zeros(0, np.int64)
            for a in range(0, len(flat), self.batch_size):
                if not self.drop_last or a + self.batch_size <= len(flat):
                    yield flat[a:a + self.batch_size]
            return
        pool: list[np.ndarray] = []
        nxt, pending = 0, []
        while True:
            while len(pool) < self.pool and nxt < len(queue):
                pool.append(rng.permutation(queue[nxt]))
                nxt += 1
            if not pool:
                break
            left = np.array([len(p) for p in pool], dtype=np.int64)
            want = min(self.batch_size - sum(len(x) for x in pending), int(left.sum()))
            take = rng.multivariate_hypergeometric(left, want)
            for k in range(len(pool)):
                pending.append(pool[k][:take[k]])
                pool[k] = pool[k][take[k]:]
            pool = [p for p in pool if len(p)]
            if sum(len(x) for x in pending) == self.batch_size:
                yield np.sort(np.concatenate(pending))
                pending = []
        if pending and not self.drop_last:
            rest = np.concatenate(pending)
            if len(rest):
                yield np.sort(rest)


class ShardStream(IterableDataset):
    """The samples of a sampler's epoch as a stream in which each DataLoader worker takes
    shards of its own, so a worker reads only its shards and holds only their cache.

    With a ShardMixSampler, group g goes to worker g mod workers and the stream yields
    single samples (batch them with the DataLoader's ``batch_size``), or whole batches of
    ``batch_size`` when that is given here. With a ShardPoolSampler, each worker runs a
    pool over its share of the shards and the stream yields whole batches
    (``PoseWindows.batch``): use ``DataLoader(stream, batch_size=None)``.
    """

    def __init__(self, dataset: PoseWindows, sampler: ShardMixSampler | ShardPoolSampler,
                 batch_size: int | None = None) -> None:
        self.dataset, self.sampler, self.batch_size = dataset, sampler, batch_size

    def __len__(self) -> int:
        if isinstance(self.sampler, ShardPoolSampler):
            return len(self.sampler)
        return len(self.dataset) if self.batch_size is None else \
            -(-len(self.dataset) // self.batch_size)

    def set_epoch(self, epoch: int) -> None:
        self.dataset.set_epoch(epoch)
        self.sampler.set_epoch(epoch)

    def __iter__(self) -> Iterator[dict[str, torch.Tensor]]:
        info = get_worker_info()
        worker, workers = (0, 1) if info is None else (info.id, info.num_workers)
        if isinstance(self.sampler, ShardPoolSampler):
            for batch in self.sampler.batches(worker, workers):
                yield self.dataset.batch(batch)
            return
        for g, group in enumerate(self.sampler.groups()):
            if g % workers == worker:
                if self.batch_size is None:
                    for i in group:
                        yield self.dataset[int(i)]
                else:
                    for a in range(0, len(group), self.batch_size):
                        yield self.dataset.batch(np.sort(group[a:a + self.batch_size]))


def _passthrough(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return batch


def make_loader(folder: str | Path, split: str | Sequence[str] | None = "train",
                spec: WindowSpec = WindowSpec(), batch_size: int = 512, train: bool = True,
                flip: str = "none", num_workers: int = 0, seed: int = 0,
                centre_stride: int = 1, shards_at_once: int | None = None,
                verify: bool = True, pool_shards: int = 32) -> DataLoader:
    """A torch DataLoader of PoseWindows batches (dicts of (B, ...) tensors, built whole by
    ``PoseWindows.batch``) over a corpus folder.

    Order: a ShardPoolSampler over ``pool_shards`` open shards per process (memory: that
    many shards per worker); ``shards_at_once`` (older behaviour): ShardMixSampler groups
    of that many shards instead. With workers, each worker streams shards of its own
    (ShardStream). Call ``loader.dataset.set_epoch(e)`` (or the sampler's) before each
    epoch. verify: see ``Corpus`` (sha256 of every shard against the manifest, Parquet
    page checksums), checked here, before any batch.
    """
    cache = shards_at_once or pool_shards
    corpus = Corpus(folder, split, cache_shards=cache, verify=verify)
    ds = PoseWindows(corpus, spec, train=train, flip=flip, centre_stride=centre_stride,
                     seed=seed)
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
