"""Corpora of the target datasets (Human3.6M, MPI-INF-3DHP) in the same shards, manifest
and checks as the AMASS corpora, so the loader and the training code read them alike."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from .errors import BadInput, input_reason
from .files import sha256_file, write_json
from .records import Clip, InputRecord
from .regressors import load_joint_set
from .shards import FORMATS, build_manifest, write_shard
from .sources.h36m import array_digest, h36m_clips, load_positions_2d, load_positions_3d


def write_h36m_corpus(data_3d: str | Path, out: str | Path, data_2d: str | Path | None = None,
                      fmt: str = "parquet", clips_per_shard: int = 64) -> dict:
    """Convert the prepared Human3.6M files into a corpus folder; returns the manifest.

    Every (subject, action) is one input record (sha256 of its 3D array), split by subject
    (S9, S11 test). With `data_2d` the shards hold detector 2D (marked
    ``joints_2d: detected`` in their metadata, so validation skips the reprojection
    check); without it, the projections of the 3D joints.
    """
    pos3d = load_positions_3d(data_3d)
    pos2d = load_positions_2d(data_2d) if data_2d is not None else None
    name = Path(data_3d).name
    clips = h36m_clips(pos3d, pos2d, source=name)
    extra = {"source": "h36m", "joints_2d": "detected" if pos2d is not None else "projected"}
    config = {"source": "h36m", "data_3d": name,
              "data_2d": None if data_2d is None else Path(data_2d).name, "format": fmt,
              "fps": 50.0, "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    def describe(c: Clip) -> tuple[int, str, int]:
        world = pos3d[c.subject][c.sequence]
        return world.nbytes, array_digest(world), len(world)

    return _write_corpus(clips, out, fmt, "h36m17", clips_per_shard, extra, config, describe)


def write_3dhp_test_corpus(root: str | Path, out: str | Path, fmt: str = "parquet",
                           annot3: str = "annot3", clips_per_shard: int = 64) -> dict:
    """Convert the MPI-INF-3DHP test set (``<root>/TS*/annot_data.mat``) into a corpus of
    valid-frame clips (2D marked ``annotated``), each at its sequence's full rate
    (TS1-TS4 25 Hz, TS5-TS6 50 Hz: ``fps_by_relpath``; the model sees 25 Hz, ``fps``);
    3D from `annot3` (``annot3`` or ``univ_annot3``, recorded). Returns the manifest."""
    from .sources.mpi_inf_3dhp import MODEL_FPS, SEQUENCE_FPS, clips_of_test_set

    clips = clips_of_test_set(root, annot3=annot3)
    config = {"source": "mpi_inf_3dhp_test", "root": Path(root).name, "format": fmt,
              "fps": MODEL_FPS, "annot3": annot3,
              "fps_by_relpath": {f"{s}/annot_data.mat": f for s, f in SEQUENCE_FPS.items()
                                 if f != MODEL_FPS},
              "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    def describe(c: Clip) -> tuple[int, str, int]:
        path = Path(root) / c.relpath
        with h5py.File(path, "r") as f:
            frames = int(np.asarray(f["valid_frame"][()]).size)
        return path.stat().st_size, sha256_file(path), frames

    return _write_corpus(clips, out, fmt, "mpi_inf_3dhp17", clips_per_shard,
                         {"source": "mpi_inf_3dhp_test", "joints_2d": "annotated",
                          "joints_3d": annot3}, config, describe)


def write_3dhp_train_corpus(root: str | Path, out: str | Path, fmt: str = "parquet",
                            cameras: tuple[int, ...] | None = None, annot3: str = "annot3",
                            fps: float = 25.0, clips_per_shard: int = 64) -> dict:
    """Convert the MPI-INF-3DHP training set (``<root>/S*/Seq*/annot.mat`` and
    ``camera.calibration``) into a corpus (split ``train``, 2D ``annotated``): valid
    frames of `cameras` (default the common 8), resampled to `fps`. A sequence that
    cannot be read is skipped with its reason. Returns the manifest."""
    from .sources.mpi_inf_3dhp import (
        SEQUENCE_INFO,
        TRAINING_CAMERAS,
        find_sequences,
        require_scipy,
        training_sequence_clips,
    )

    require_scipy()
    cameras = tuple(TRAINING_CAMERAS if cameras is None else cameras)
    clips, skipped = [], []
    for subject, sequence in find_sequences(root):
        relpath = f"{subject}/{sequence}/annot.mat"
        try:
            clips += training_sequence_clips(root, subject, sequence, cameras, annot3, fps)
        except BadInput as exc:
            path = Path(root) / relpath
            skipped.append(InputRecord(relpath, path.stat().st_size, sha256_file(path),
                                       status="skipped", reason=input_reason(str(exc), str(path)),
                                       split="train").to_dict())
    config = {"source": "mpi_inf_3dhp_train", "root": Path(root).name, "format": fmt,
              "fps": float(fps), "cameras": list(cameras), "annot3": annot3,
              "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    def describe(c: Clip) -> tuple[int, str, int, float]:
        path = Path(root) / c.relpath
        frames, source_fps = SEQUENCE_INFO[(c.subject, c.sequence)]
        return path.stat().st_size, sha256_file(path), frames, source_fps

    return _write_corpus(clips, out, fmt, "mpi_inf_3dhp17", clips_per_shard,
                         {"source": "mpi_inf_3dhp_train", "joints_2d": "annotated",
                          "joints_3d": annot3}, config, describe, skipped)


def _write_corpus(clips: list[Clip], out: str | Path, fmt: str, joint_set: str,
                  clips_per_shard: int, extra: dict, config: dict, describe,
                  skipped: list[dict] | None = None) -> dict:
    """Shards of `clips` (sequences kept whole), manifest last; `describe(clip)` gives the
    (bytes, sha256, frames[, fps]) of the clip's source sequence for its input record;
    `skipped`: input records of inputs that gave no clips."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    js = load_joint_set(joint_set)
    parts = []
    for n, group in enumerate(_pack(clips, clips_per_shard)):
        path = out / f"shard-{n:05d}{FORMATS[fmt][0]}"
        info = write_shard(path, group, fmt, joint_set=js.name, joint_names=list(js.names),
                           extra=extra)
        parts.append({"inputs": _inputs(group, describe), "shard": {
            "path": path.name, "format": fmt, **info}})
    if skipped:
        parts.append({"inputs": list(skipped), "shard": None})
    manifest = build_manifest(config, parts, js)
    write_json(out / "manifest.json", manifest)
    return manifest


def _pack(clips: list[Clip], per_shard: int) -> list[list[Clip]]:
    """Consecutive groups of about `per_shard` clips; a sequence's clips stay together."""
    groups, current = [], []
    for c in clips:
        if current and len(current) >= per_shard and c.relpath != current[-1].relpath:
            groups.append(current)
            current = []
        current.append(c)
    return groups + ([current] if current else [])


def _inputs(group: list[Clip], describe) -> list[dict]:
    """One input record per sequence of the group (all its clips are in it);
    `describe(clip)` gives the sequence's (bytes, sha256, source frames[, source fps]),
    the source rate defaulting to the clip's."""
    out: dict[str, InputRecord] = {}
    for c in group:
        if c.relpath not in out:
            size, sha, frames, *rate = describe(c)
            out[c.relpath] = InputRecord(c.relpath, int(size), sha, source_frames=int(frames),
                                         source_fps=float(rate[0] if rate else c.fps),
                                         split=c.split)
        out[c.relpath].clips += 1
        out[c.relpath].frames += c.num_frames
    return [rec.to_dict() for rec in out.values()]
