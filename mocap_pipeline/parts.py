"""Part-manifests (``parts/<task>.json``): what one task of a run wrote, typed.

A part-manifest names its task, the task key (``resume.task_key``), every input record of
the task (``records.InputRecord``), the config hash, its shard entry (or none when the task
gave no clip), the source frames read and the seconds it took. The manifest is put
together from the parts, so ``to_dict`` gives exactly the JSON the runner writes and
``from_dict`` reads it back or raises MalformedPart with the reason a resume reports.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .records import InputRecord

#: the keys of an input record and of a shard entry, as written
INPUT_KEYS = frozenset(f.name for f in dataclasses.fields(InputRecord))
SHARD_KEYS = frozenset(("path", "format", "clips", "frames", "bytes", "sha256"))

UNREADABLE = "its part-manifest is unreadable or lists no inputs"
BAD_SHARD = "its part-manifest's shard entry or clip counts are malformed"


class MalformedPart(Exception):
    """A part-manifest that cannot be read as one; the message says why (for a warning)."""


@dataclass(frozen=True)
class ShardEntry:
    """One shard file as its part-manifest and the manifest's ``shards`` record it.

    Parameters
    ----------
    path : str
        File name inside the corpus folder (``shard-00000.parquet``).
    format : str
        ``"parquet"`` or ``"hdf5"``.
    clips, frames : int
        Clips in the shard and frames over all of them.
    bytes : int
        File size.
    sha256 : str
        sha256 of the file, hex.
    """

    path: str
    format: str
    clips: int
    frames: int
    bytes: int
    sha256: str

    @classmethod
    def written(cls, path: Path, fmt: str, info: dict[str, Any]) -> ShardEntry:
        """The entry of a shard ``shards.write_shard`` wrote at `path` (its returned
        clips, frames, bytes and sha256 in `info`)."""
        return cls(path.name, fmt, **info)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: Any) -> ShardEntry:
        """Inverse of ``to_dict``; MalformedPart on other keys or value types."""
        if not isinstance(data, dict) or set(data) != SHARD_KEYS:
            raise MalformedPart(BAD_SHARD)
        if not all(isinstance(data[k], str) for k in ("path", "format", "sha256")) or \
                not all(_is_int(data[k]) for k in ("clips", "frames", "bytes")):
            raise MalformedPart(BAD_SHARD)
        return cls(**data)


@dataclass(frozen=True)
class PartManifest:
    """What one task wrote (see the module docstring).

    Parameters
    ----------
    task : str
        The task's name, also its shard's stem (``shard-00000``).
    index : int
        The task's position in the plan (the manifest orders parts by it).
    task_key : str
        sha256 identity of the task's result (``resume.task_key``), hex.
    inputs : tuple of InputRecord
        One record per input of the task, in plan order.
    config_sha256 : str or None
        The config hash; None only in parts of older versions (their task key has it).
    shard : ShardEntry or None
        The shard written, or None when no input gave a clip.
    source_frames : int
        Frames read from the inputs (before resampling).
    seconds : float
        Wall time of the task, seconds, rounded to milliseconds.
    """

    task: str
    index: int
    task_key: str
    inputs: tuple[InputRecord, ...]
    config_sha256: str | None
    shard: ShardEntry | None
    source_frames: int
    seconds: float

    @property
    def clips(self) -> int:
        return sum(i.clips for i in self.inputs)

    @property
    def frames(self) -> int:
        return sum(i.frames for i in self.inputs)

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON values, the part-manifest file's content."""
        out = {"task": self.task, "index": self.index, "task_key": self.task_key,
               "inputs": [i.to_dict() for i in self.inputs],
               "config_sha256": self.config_sha256,
               "shard": None if self.shard is None else self.shard.to_dict(),
               "source_frames": self.source_frames, "seconds": self.seconds}
        if self.config_sha256 is None:  # an older part: written without it
            del out["config_sha256"]
        return out

    @classmethod
    def from_dict(cls, data: Any) -> PartManifest:
        """Inverse of ``to_dict``; MalformedPart naming what does not fit."""
        if not isinstance(data, dict):
            raise MalformedPart(UNREADABLE)
        inputs = data.get("inputs")
        if not isinstance(inputs, list) or not all(isinstance(i, dict) for i in inputs):
            raise MalformedPart(UNREADABLE)
        keys = {"task", "index", "task_key", "inputs", "shard", "source_frames", "seconds"}
        odd = (set(data) - keys - {"config_sha256"}) | (keys - set(data))
        if odd:
            raise MalformedPart(f"its part-manifest has other keys than a part's "
                                f"({', '.join(sorted(map(str, odd)))})")
        types = {"task": str, "task_key": str, "config_sha256": (str, type(None)),
                 "seconds": (int, float)}
        for key, kind in types.items():
            if not isinstance(data.get(key), kind) or isinstance(data.get(key), bool):
                raise MalformedPart(f"its part-manifest's {key!r} is malformed")
        for key in ("index", "source_frames"):
            if not _is_int(data[key]):
                raise MalformedPart(f"its part-manifest's {key!r} is malformed")
        return cls(data["task"], data["index"], data["task_key"],
                   tuple(_input_record(i) for i in inputs), data.get("config_sha256"),
                   None if data["shard"] is None else ShardEntry.from_dict(data["shard"]),
                   data["source_frames"], data["seconds"])


def read_part(path: Path) -> PartManifest | None:
    """The part-manifest at `path`, or None when there is none; MalformedPart when the
    file cannot be read or is not a part-manifest."""
    if not path.exists():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):  # unreadable bytes or not JSON (JSONDecodeError)
        raise MalformedPart(UNREADABLE) from None
    return PartManifest.from_dict(data)


def _input_record(data: dict[str, Any]) -> InputRecord:
    """An input record as written (every field of InputRecord, nothing else)."""
    if set(data) != INPUT_KEYS:
        raise MalformedPart("its part-manifest's input records have other keys than "
                            "this version writes")
    if not (isinstance(data["relpath"], str) and isinstance(data["sha256"], str)
            and isinstance(data["status"], str) and _is_int(data["bytes"])):
        raise MalformedPart("its part-manifest's input records are malformed")
    if not all(_is_int(data[k]) for k in ("clips", "frames", "source_frames")):
        raise MalformedPart(BAD_SHARD)
    return InputRecord(**data)


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
