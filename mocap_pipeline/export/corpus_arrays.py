"""A corpus split read whole for export, every shard checked against the manifest first.

The checks are the loader's (``loader.Corpus``): no run in progress, the manifest's joint
set, each shard's size, sha256, clip and frame counts and joint names, Parquet page CRCs;
a shard that changes after it was hashed is refused too. Failures raise
``ShardIntegrityError`` / ``ConfigError`` naming the file and the fix. ``read_corpus``
reads a view corpus (``CorpusArrays``), ``read_world_corpus`` a world corpus
(``WorldArrays``: whole sequences, world joints only).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError
from ..loader.corpus import Corpus, ShardIntegrityError
from ..shards import read_shard_data

#: what an export reads of a shard: every clip column but the placement attempts, the
#: camera-frame and 2D frames (world joints, when stored, follow from these and the camera)
COLUMNS = ("clip_id", "relpath", "subset", "subject", "sequence", "split", "fps",
           "num_frames", "camera_name", "camera_width", "camera_height", "camera_fx",
           "camera_fy", "camera_cx", "camera_cy", "camera_k", "camera_p", "camera_R",
           "camera_t", "camera_distortion_model", "placement_yaw_rad", "placement_offset_m",
           "placement_frame_start", "placement_frame_stop")
FRAMES = ("joints_3d_camera", "joints_2d")
#: what an export reads of a world corpus's shard: the ids and the world joints
WORLD_COLUMNS = ("clip_id", "relpath", "subset", "subject", "sequence", "split", "fps",
                 "num_frames")
WORLD_FRAMES = ("joints_3d_world",)


@dataclass
class CorpusArrays:
    """The clips of some splits of a corpus, in corpus order (manifest shards, then rows).

    columns: ``COLUMNS`` name -> (C,) values, or (C, n) float64 for vectors (camera_R is
        (C, 9) row-major world-to-camera); strings are object arrays of str.
    joints_3d_camera: (F, J, 3) float32, metres, camera frame (x right, y down, z forward).
    joints_2d: (F, J, 2) float32, pixels, with the camera's lens distortion.
    offsets: (C + 1,) int64; clip i is frames ``offsets[i]:offsets[i + 1]``.
    joint_set: the manifest's joint set (name, names, parents, root, flip_left, flip_right).
    detected_2d: True when some shard says its 2D joints are detections, not projections.
    manifest: the corpus's parsed manifest.json.
    """

    folder: Path
    columns: dict[str, np.ndarray]
    joints_3d_camera: np.ndarray
    joints_2d: np.ndarray
    offsets: np.ndarray
    joint_set: dict[str, Any]
    detected_2d: bool
    manifest: dict[str, Any]

    @property
    def num_clips(self) -> int:
        return int(len(self.offsets) - 1)

    def clip_frames(self, name: str, clip: int) -> np.ndarray:
        """Frames of one clip of ``joints_3d_camera`` or ``joints_2d``: (T, J, C)."""
        return getattr(self, name)[self.offsets[clip]:self.offsets[clip + 1]]

    def splits(self) -> list[str]:
        """The splits present, in first-seen order."""
        return list(dict.fromkeys(self.columns["split"].tolist()))


@dataclass
class WorldArrays:
    """The sequences of some splits of a world corpus, in corpus order.

    columns: ``WORLD_COLUMNS`` name -> (C,) values (strings as object arrays of str).
    joints_3d_world: (F, J, 3) float32, metres, the source's world frame (z up), unplaced.
    offsets: (C + 1,) int64; sequence i is frames ``offsets[i]:offsets[i + 1]``.
    joint_set, manifest: as in CorpusArrays.
    """

    folder: Path
    columns: dict[str, np.ndarray]
    joints_3d_world: np.ndarray
    offsets: np.ndarray
    joint_set: dict[str, Any]
    manifest: dict[str, Any]

    @property
    def num_clips(self) -> int:
        return int(len(self.offsets) - 1)

    def clip_frames(self, clip: int) -> np.ndarray:
        """World joints (T, J, 3) of sequence `clip`."""
        return self.joints_3d_world[self.offsets[clip]:self.offsets[clip + 1]]

    def splits(self) -> list[str]:
        """The splits present, in first-seen order."""
        return list(dict.fromkeys(self.columns["split"].tolist()))


def read_corpus(folder: str | Path, split: str | None) -> CorpusArrays:
    """Every clip of `split` (None: all splits) of a view corpus folder, checked as the
    loader checks it (sha256 of every shard included). Raises ConfigError when no clip
    matches, or (one line) for a world corpus."""
    corpus = Corpus(folder, split, cache_shards=1, verify=True)
    parts = _read_all(corpus, split, COLUMNS, FRAMES)
    columns = {name: np.concatenate([p[0][name] for p in parts]) for name in COLUMNS}
    frames = {name: np.concatenate([p[1][name] for p in parts]) for name in FRAMES}
    lengths = np.concatenate([p[2] for p in parts])
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return CorpusArrays(corpus.folder, columns, frames["joints_3d_camera"],
                        frames["joints_2d"], offsets, dict(corpus.manifest["joint_set"]),
                        any(p[3] for p in parts), corpus.manifest)


def read_world_corpus(folder: str | Path, split: str | None) -> WorldArrays:
    """Every sequence of `split` (None: all splits) of a world corpus folder, checked as
    the loader checks it. Raises ConfigError when no sequence matches."""
    corpus = Corpus(folder, split, cache_shards=1, verify=True, world=True)
    parts = _read_all(corpus, split, WORLD_COLUMNS, WORLD_FRAMES)
    columns = {name: np.concatenate([p[0][name] for p in parts]) for name in WORLD_COLUMNS}
    lengths = np.concatenate([p[2] for p in parts])
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    return WorldArrays(corpus.folder, columns,
                       np.concatenate([p[1]["joints_3d_world"] for p in parts]), offsets,
                       dict(corpus.manifest["joint_set"]), corpus.manifest)


def _read_all(corpus: Corpus, split: str | None, columns: tuple[str, ...],
              frames: tuple[str, ...]) -> list[tuple[dict, dict, np.ndarray, bool]]:
    """``_read_shard`` of every shard holding clips of the split (ConfigError: none)."""
    parts = [_read_shard(shard, columns, frames) for shard in corpus.shards]
    if not parts:
        present = sorted(corpus.manifest["totals"]["per_split"])
        raise ConfigError(f"{corpus.folder}: no clip in split {split!r} (the corpus holds "
                          f"{', '.join(present) or 'no clip at all'}); pick another --split")
    return parts


def _read_shard(shard, columns_read: tuple[str, ...] = COLUMNS,
                frames_read: tuple[str, ...] = FRAMES) -> tuple[dict, dict, np.ndarray, bool]:
    """(columns, frames, lengths, detected_2d) of the split's clips of one checked shard."""
    path = shard.path
    try:
        stat = path.stat()
    except OSError:
        raise ShardIntegrityError(f"{path}: open: removed after its sha256 was checked; "
                                  "rerun the export") from None
    if (stat.st_size, stat.st_mtime_ns) != tuple(shard.stat):
        raise ShardIntegrityError(f"{path}: changed: size or modification time changed after "
                                  "its sha256 was checked; rerun the export")
    try:
        data = read_shard_data(path, verify=True, only=columns_read + frames_read)
    except Exception as error:  # any reader failure (BadInput, Arrow, HDF5, CRC)
        first = (str(error).strip().splitlines() or [type(error).__name__])[0]
        raise ShardIntegrityError(f"{path}: read: unreadable ({first}); run `mocap-pipeline "
                                  "validate CORPUS` to see every problem") from error
    keep = shard.clip_ids
    columns = {name: data.columns[name][keep] for name in columns_read}
    frames = {}
    for name in frames_read:
        start, stop = data.offsets[name][keep], data.offsets[name][keep + 1]
        index = np.concatenate([np.arange(a, b) for a, b in zip(start, stop, strict=True)])
        frames[name] = data.frames[name][index]
    detected = data.meta.get("extra", {}).get("joints_2d") == "detected"
    return columns, frames, shard.lengths, detected
