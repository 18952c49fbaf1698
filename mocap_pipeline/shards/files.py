"""Small file helpers shared by the shard writers, readers and the validator."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import BadInput
from ..files import sha256_file
from .schema import ShardData


def file_info(path: str | os.PathLike, data: ShardData) -> dict:
    """What a writer returns: {"clips", "frames", "bytes", "sha256"} of a written shard."""
    return {"clips": data.num_clips, "frames": data.num_frames,
            "bytes": Path(path).stat().st_size, "sha256": sha256_file(path)}


def shard_error(path: str | os.PathLike, check: str, detail: str) -> BadInput:
    """A one-line error ``<file>: <check>: <detail>`` (the validator's line format)."""
    return BadInput(f"{path}: {check}: {one_line(detail)}")


def one_line(text: object) -> str:
    """Collapse whitespace (library messages span lines) so a problem stays one line."""
    return " ".join(str(text).split())
