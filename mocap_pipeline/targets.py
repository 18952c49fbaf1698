"""Corpora of the target datasets (Human3.6M) in the same shards, manifest and checks as
the AMASS corpora, so the loader and the training code read both alike."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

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
                           fps: float = 50.0, clips_per_shard: int = 64) -> dict:
    """Convert the MPI-INF-3DHP test set (``<root>/TS*/annot_data.mat``) into a corpus of
    valid-frame clips (2D marked ``annotated``); returns the manifest."""
    from .sources.mpi_inf_3dhp import clips_of_test_set

    clips = clips_of_test_set(root, fps=fps)
    config = {"source": "mpi_inf_3dhp_test", "root": Path(root).name, "format": fmt,
              "fps": fps, "placement": {"margin_px": 0.0}, "clips_per_shard": clips_per_shard}
    def describe(c: Clip) -> tuple[int, str, int]:
        path = Path(root) / c.relpath
        with h5py.File(path, "r") as f:
            frames = int(np.asarray(f["valid_frame"][()]).size)
        return path.stat().st_size, sha256_file(path), frames

    return _write_corpus(clips, out, fmt, "mpi_inf_3dhp17", clips_per_shard,
                         {"source": "mpi_inf_3dhp_test", "joints_2d": "annotated"}, config,
                         describe)


def _write_corpus(clips: list[Clip], out: str | Path, fmt: str, joint_set: str,
                  clips_per_shard: int, extra: dict, config: dict, describe) -> dict:
    """Shards of `clips` (sequences kept whole), manifest last; `describe(clip)` gives the
    (bytes, sha256, frames) of the clip's source sequence for its input record."""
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
    `describe(clip)` gives the sequence's (bytes, sha256, source frames)."""
    out: dict[str, InputRecord] = {}
    for c in group:
        if c.relpath not in out:
            size, sha, frames = describe(c)
            out[c.relpath] = InputRecord(c.relpath, int(size), sha, source_frames=int(frames),
                                         source_fps=float(c.fps), split=c.split)
        out[c.relpath].clips += 1
        out[c.relpath].frames += c.num_frames
    return [rec.to_dict() for rec in out.values()]
