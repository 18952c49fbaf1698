"""A corpus folder for training: its manifest, shards checked against it, a shard cache."""

from __future__ import annotations

import functools
import json
import os
import warnings
from collections import OrderedDict
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, SyntheticDataWarning
from ..files import sha256_file
from ..kinds import WORLD as WORLD_KIND
from ..kinds import manifest_kind
from ..regressors import joint_set_from_dict
from ..shards import SYNTHETIC_NOTICE, read_shard_data, unfinished_run
from ..shards.schema import WORLD, ShardData

# ---------------------------------------------------------------------- the corpus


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
    starts: np.ndarray | None = None  # (n,) first frame of those clips in the shard's frames
    frames: int = 0                   # frames of the whole shard (every split)
    sources: np.ndarray | None = None  # (n,) relpath (source sequence) of those clips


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

    world: read the world joints too (for views drawn afresh). A world corpus (config
    ``store: world``, ``kind`` "world") stores nothing else: it opens only with world=True,
    and a reader that needs stored views (world=False) gets a one-line ConfigError.
    """

    def __init__(self, folder: str | Path, splits: Sequence[str] | str | None = "train",
                 cache_shards: int = 4, verify: bool = True, world: bool = False) -> None:
        self.folder = Path(folder)
        self.verify, self.world = verify, world
        unfinished = unfinished_run(self.folder)
        if unfinished:
            raise ConfigError(unfinished)
        try:
            self.manifest = json.loads((self.folder / "manifest.json").read_text())
        except OSError:
            raise ConfigError(f"{self.folder}: no manifest.json (not a corpus folder; run "
                              "`mocap-pipeline run` first)") from None
        wanted = {splits} if isinstance(splits, str) else set(splits) if splits else None
        self.kind: str = manifest_kind(self.manifest)
        if self.kind == WORLD_KIND and not world:
            raise ConfigError(no_stored_views(self.folder))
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
        if world and self.kind != WORLD_KIND and not self.manifest["config"].get("keep_world"):
            raise ConfigError(f"{self.folder / 'manifest.json'}: key 'keep_world' is false: "
                              "the corpus stores no world joints, so views cannot be drawn "
                              "afresh; rerun `mocap-pipeline run` with `keep_world: true` in "
                              "the pipeline config (or use the stored views)")
        self.shards: list[_Shard] = []
        for s, stat in zip(listed, stats, strict=True):
            lengths, split, relpaths = self._clip_table(s)
            keep = np.nonzero([wanted is None or x in wanted for x in split])[0]
            if len(keep):
                starts = np.concatenate([[0], np.cumsum(lengths)])[keep]
                self.shards.append(_Shard(self.folder / s["path"], keep, lengths[keep], stat,
                                          starts, int(lengths.sum()), relpaths[keep]))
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

    def _clip_table(self, shard: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        path = self.folder / shard["path"]
        try:
            data = read_shard_data(path, verify=self.verify,
                                   only=("num_frames", "split", "relpath"))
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
        return lengths, np.asarray(data.columns["split"], dtype=object), \
            np.asarray(data.columns["relpath"], dtype=object)

    @property
    def num_clips(self) -> int:
        return sum(len(s.clip_ids) for s in self.shards)

    def clip_lengths(self) -> list[np.ndarray]:
        return [s.lengths for s in self.shards]

    def shard_arrays(self, index: int, keep: bool = True) -> dict[str, np.ndarray]:
        """Frames and per-clip camera values of shard `index` (cached): ``joints_2d``
        (F, J, 2) pixels, ``joints_3d_camera`` (F, J, 3) metres, ``offsets`` (clips + 1,)
        frame offsets of the shard's clips, ``camera`` (clips, 6) float32; with ``world``
        also ``joints_3d_world`` (F, J, 3) metres (placed, z-up) on the same offsets; a
        world corpus's shards give only ``joints_3d_world`` (unplaced) and ``offsets``.
        keep=False: a shard not in the cache is read without entering it (for callers
        that keep a derived copy of their own)."""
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
        columns = (WORLD,) if self.kind == WORLD_KIND else \
            _LOADER_COLUMNS + ((WORLD,) if self.world else ())
        try:
            data = read_shard_data(shard.path, verify=self.verify, only=columns)
        except Exception as error:  # any reader failure (BadInput, Arrow, HDF5, CRC)
            raise _refuse(shard.path, "read", f"unreadable ({_first_line(error)})") from error
        if self.kind == WORLD_KIND:
            arrays = {WORLD: data.frames[WORLD], "offsets": data.offsets[WORLD]}
            return self._cached(index, arrays, keep)
        c = data.columns
        arrays = {
            "joints_2d": data.frames["joints_2d"],
            "joints_3d_camera": data.frames["joints_3d_camera"],
            "offsets": data.offsets["joints_3d_camera"],
            "camera": np.stack([c["camera_fx"], c["camera_fy"], c["camera_cx"], c["camera_cy"],
                                c["camera_width"], c["camera_height"]], 1).astype(np.float32),
        }
        if self.world:
            arrays["joints_3d_world"] = _world_frames(shard, data)
        return self._cached(index, arrays, keep)

    def _cached(self, index: int, arrays: dict[str, np.ndarray], keep: bool
                ) -> dict[str, np.ndarray]:
        """`arrays` of shard `index`, entered in the LRU cache when `keep`."""
        if not keep:
            return arrays
        self._cache[index] = arrays
        while len(self._cache) > self.cache_shards:
            self._cache.popitem(last=False)
        return arrays


def no_stored_views(folder: Path) -> str:
    """The one line a reader that needs stored views gives for a world corpus."""
    return (f"{folder / 'manifest.json'}: a world corpus (config store: world) has no stored "
            "views: draw them at training time with views='fresh' (make_loader, PoseWindows "
            "on Corpus(..., world=True)); readers of stored views (evaluation, prediction, "
            "view exports) need a view corpus (store: views)")


def _world_frames(shard: _Shard, data: ShardData) -> np.ndarray:
    """(F, J, 3) float32 world joints on the camera frames' offsets; every clip of the
    split must have them (a clip without them is refused naming the shard)."""
    has = data.has_world
    if has is None or not has[shard.clip_ids].all():
        raise ConfigError(f"{shard.path}: column {WORLD!r}: some clips of the split store no "
                          "world joints; rerun `mocap-pipeline run` with `keep_world: true`")
    if has.all():
        return data.frames[WORLD]
    offsets, world_offsets = data.offsets["joints_3d_camera"], data.offsets[WORLD]
    out = np.full(data.frames["joints_3d_camera"].shape, np.nan, np.float32)
    for i in np.flatnonzero(has):  # per clip: only shards mixing both kinds get here
        out[offsets[i]:offsets[i + 1]] = data.frames[WORLD][world_offsets[i]:world_offsets[i + 1]]
    return out
