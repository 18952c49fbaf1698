"""The export's output folder: refused when it holds something unless asked to overwrite,
and an ``export.json`` index written last (which files, from which corpus)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..errors import ConfigError
from ..files import sha256_file, write_json

INDEX = "export.json"


def prepare_output(output: str | Path, corpus: Path, overwrite: bool) -> Path:
    """The output folder after refusing a file, the corpus folder or a folder inside it,
    and a non-empty folder unless `overwrite` (checked before anything is read or
    written; the writers create the folder)."""
    out = Path(output)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: --output is a file, not a folder; give a folder to write "
                          "the export into")
    resolved, source = out.resolve(), corpus.resolve()
    if resolved == source or source in resolved.parents:
        raise ConfigError(f"{out}: --output is the corpus folder or inside it; give a folder "
                          "outside the corpus")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise ConfigError(f"{out}: the output folder is not empty; pass --overwrite to write "
                          "the export into it anyway, or give an empty or new folder")
    return out


def finish_output(out: Path, written: Sequence[Path], about: dict[str, Any]) -> Path:
    """Write ``export.json`` (`about` plus each written file's size and sha256) and remove
    the files an earlier export listed there that this one did not write again."""
    index = out / INDEX
    names = {p.name for p in written}
    for stale in _listed(index) - names:
        (out / stale).unlink(missing_ok=True)
    files = [{"path": p.name, "bytes": p.stat().st_size, "sha256": sha256_file(p)}
             for p in written]
    write_json(index, {**about, "files": files})
    return index


def _listed(index: Path) -> set[str]:
    """Plain file names an earlier ``export.json`` lists (nothing else is ever removed)."""
    try:
        files = json.loads(index.read_text())["files"]
        names = {str(f["path"]) for f in files}
    except (OSError, ValueError, KeyError, TypeError):
        return set()
    return {n for n in names if n and n == Path(n).name and n not in (".", "..", INDEX)}
