"""What the command modules share: exit codes, output folders, corpus checks."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def make_output(folder: str | Path) -> None:
    """Create an --output folder before any work; ConfigError (exit 2) when it is a file."""
    from ..storage import make_output_folder

    make_output_folder(Path(folder))


def is_corpus(folder: Path) -> bool:
    """True when `folder` has a readable manifest that matches its JSON Schema; else says
    what is wrong on stderr (the caller exits 2)."""
    from ..shards import schema_errors

    path = folder / "manifest.json"
    if not path.is_file():
        print(f"error: {path} not found (not a corpus folder)", file=sys.stderr)
        return False
    try:
        problems = schema_errors(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        problems = [f"not valid JSON ({exc})"]
    if problems:
        print(f"error: {path} is damaged: {problems[0]}"
              f"{f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''}; run "
              f"`mocap-pipeline validate {folder}`, or rerun the `mocap-pipeline run` that made "
              "it", file=sys.stderr)
        return False
    return True


def warn_unfinished(folder: Path) -> None:
    """A warning on stderr when a run is writing `folder` or was interrupted."""
    from ..shards import unfinished_run

    unfinished = unfinished_run(folder)
    if unfinished:
        print(f"warning: {unfinished}; what follows describes the last finished run",
              file=sys.stderr)


def note_synthetic(folder: str | Path, prefix: str = "") -> str | None:
    """One line on stderr when the corpus in `folder` was made with the synthetic body
    models (``<prefix>note: <folder>: built with ... SYNTHETIC body models ...``); returns
    the notice (None: real body models, or no corpus folder)."""
    from ..shards import synthetic_notice

    notice = synthetic_notice(folder) if Path(folder).is_dir() else None
    if notice:
        print(f"{prefix}note: {notice}", file=sys.stderr)
    return notice


def _positive(kind: type) -> Callable[[str], Any]:
    """An argparse type: a finite number of `kind` above 0."""
    def parse(text: str) -> Any:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not (math.isfinite(value) and value > 0):
            raise argparse.ArgumentTypeError(f"{text!r}: give a finite number above 0")
        return value
    return parse


def input_limit_options(p: argparse.ArgumentParser) -> None:
    """--max-frames and --max-array-mb: what a prepared ``.npz`` input may hold, checked
    from its zip directory and array headers before anything is decompressed."""
    from ..sources.amass import ReadLimits

    p.add_argument("--max-frames", type=_positive(int), default=ReadLimits.max_frames,
                   metavar="N", help="frames per sequence; longer ones are refused "
                   f"(default {ReadLimits.max_frames:,})")
    p.add_argument("--max-array-mb", type=_positive(float),
                   default=ReadLimits.max_array_bytes / 2**20, metavar="MB",
                   help="decompressed MiB per member of an input .npz, refused before "
                   f"decompressing (default {ReadLimits.max_array_bytes / 2**20:g})")


def read_limits(args: argparse.Namespace) -> Any:
    """The ``sources.amass.ReadLimits`` of ``input_limit_options``."""
    from ..sources.amass import ReadLimits

    return ReadLimits(max_frames=args.max_frames,
                      max_array_bytes=int(args.max_array_mb * 2**20))
