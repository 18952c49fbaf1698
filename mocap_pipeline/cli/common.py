"""What the command modules share: exit codes, output folders, corpus checks."""

from __future__ import annotations

import json
import sys
from pathlib import Path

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
