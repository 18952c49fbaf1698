"""Writing a corpus folder, the same way for every kind of corpus.

The caller holds the folder's lock (``storage.exclusive``) for the whole write; a marker
(``shards.IN_PROGRESS``) says a run is writing until the manifest is in place; every file
is written atomically (a temporary name, then a rename), and a write that fails for lack
of space or permission is a one-line error (``storage.writing``); the manifest comes last.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from .files import write_json
from .parts import PartManifest, ShardEntry
from .records import Clip, WorldClip
from .regressors import JointSet
from .shards import IN_PROGRESS, write_shard
from .storage import writing


def mark_in_progress(out: Path, inputs: int) -> None:
    """Mark `out` as being written (start time, process id, number of `inputs`)."""
    with writing(out / IN_PROGRESS):
        write_json(out / IN_PROGRESS, {"started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                       "pid": os.getpid(), "inputs": inputs})


def unmark(out: Path) -> None:
    """Remove the marker (a run that wrote nothing leaves the folder as it was)."""
    (out / IN_PROGRESS).unlink(missing_ok=True)


def write_shard_file(path: Path, clips: list[Clip | WorldClip], fmt: str, joint_set: JointSet,
                     extra: dict[str, Any]) -> ShardEntry:
    """Write `clips` as the shard at `path` and return its entry.

    Parameters
    ----------
    path : Path
        The shard file, ``<out>/shard-NNNNN<suffix of fmt>``.
    clips : list of Clip or WorldClip
        At least one clip, all of one kind (views: Clip, world: WorldClip) and `joint_set`.
    fmt : str
        ``"parquet"`` or ``"hdf5"``.
    joint_set : JointSet
        Its name and joint names go into the shard's metadata.
    extra : dict
        Further metadata of the shard (JSON values).
    """
    with writing(path):
        info = write_shard(path, clips, fmt, joint_set=joint_set.name,
                           joint_names=list(joint_set.names), extra=extra)
    return ShardEntry.written(path, fmt, info)


def write_part(out: Path, part: PartManifest) -> Path:
    """Write `part` as ``<out>/parts/<task>.json``; returns the path."""
    path = out / "parts" / f"{part.task}.json"
    with writing(path):
        write_json(path, part.to_dict())
    return path


def publish_manifest(out: Path, manifest: dict[str, Any]) -> Path:
    """Write ``<out>/manifest.json`` (after every shard) and remove the marker."""
    path = out / "manifest.json"
    with writing(path):
        write_json(path, manifest)
    unmark(out)
    return path
