"""Corpus exports other training code reads without this package.

- ``videopose3d``: ``data_3d_<name>.npz`` / ``data_2d_<name>_<det>.npz`` as VideoPose3D
  and code built on it read them, and ``cameras_<name>.npz`` with each view's camera;
- ``amass`` (world corpora): one ``<SUBSET>.npz`` per subset in the uplifting authors'
  AMASS layout (whole sequences, world frame);
- ``npz``: plain NumPy ``<split>.npz`` files (no pickles), of either kind.
All read the corpus through ``corpus_arrays`` (the loader's checks, sha256 included) and
write each file atomically, a ``README.md`` and an ``export.json`` index beside them. A
format the corpus's kind cannot give (VideoPose3D of a world corpus: no views; AMASS of a
view corpus: cut, placed clips) is refused in one line naming the kind and what to use.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from ..errors import ConfigError
from ..files import write_bytes
from ..kinds import VIEWS, WORLD, manifest_kind
from . import amass, npz, videopose3d
from .corpus_arrays import CorpusArrays, WorldArrays, read_corpus, read_world_corpus
from .output import INDEX, finish_output, prepare_output
from .takes import Take, group_takes, source_extrinsics, source_world, take_world

FORMATS = ("videopose3d", "amass", "npz")
#: the formats each corpus kind can be exported in
KIND_FORMATS = {VIEWS: ("videopose3d", "npz"), WORLD: ("amass", "npz")}
__all__ = ["FORMATS", "INDEX", "KIND_FORMATS", "CorpusArrays", "Take", "WorldArrays",
           "export_corpus", "group_takes", "read_corpus", "read_world_corpus",
           "source_extrinsics", "source_world", "take_world"]


def export_corpus(corpus: str | Path, fmt: str, output: str | Path, split: str = "all",
                  overwrite: bool = False, name: str | None = None,
                  h36m32: bool = False) -> list[Path]:
    """Export `split` ("all": every split) of a corpus folder in format `fmt` into the
    folder `output`; returns the written files (``export.json`` last).

    name: the dataset name in the VideoPose3D file names (default: the corpus folder's
    name, letters, digits, ``-`` and ``_`` kept). h36m32: VideoPose3D 3D in Human3.6M's
    32-joint layout (``videopose3d.to_h36m32``). Raises ConfigError (one line: file,
    problem, fix) on a bad corpus or output folder.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown export format {fmt!r} (expected {', '.join(FORMATS)})")
    if h36m32 and fmt != "videopose3d":
        raise ConfigError("--h36m32 applies to --format videopose3d only")
    folder = Path(corpus)
    name = name or re.sub(r"[^A-Za-z0-9_-]+", "_", folder.resolve().name).strip("_") or "corpus"
    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_-]*", name):
        raise ConfigError(f"--name {name!r}: use letters, digits, '-' and '_' only (it is "
                          "part of the file names)")
    kind = _kind_of(folder)
    if fmt not in KIND_FORMATS[kind]:
        raise ConfigError(_refusal(folder, kind, fmt))
    out = prepare_output(output, folder, overwrite)
    wanted = None if split == "all" else split
    try:
        if kind == WORLD:
            return _write_world(read_world_corpus(folder, wanted), fmt, out, split)
        return _write(read_corpus(folder, wanted), fmt, out, name, split, h36m32)
    except OSError as error:  # permissions, a full disk: each file is whole or absent
        raise ConfigError(f"{error.filename or out}: cannot write the export "
                          f"({error.strerror or error}); check the --output folder") from None


def _kind_of(folder: Path) -> str:
    """The corpus kind its manifest names (views when it cannot be read: the reader then
    says what is wrong with the folder)."""
    try:
        return manifest_kind(json.loads((folder / "manifest.json").read_text()))
    except (OSError, ValueError):
        return VIEWS


def _refusal(folder: Path, kind: str, fmt: str) -> str:
    """The one line for a format the corpus's kind cannot give."""
    where = folder / "manifest.json"
    if kind == WORLD:
        return (f"{where}: a world corpus (config store: world) has no views, cameras or 2D "
                f"to export as --format {fmt}; export its whole sequences with --format amass "
                "(the uplifting authors' AMASS layout) or --format npz, or make a view "
                "corpus (store: views) for view exports")
    return (f"{where}: --format {fmt} writes the whole sequences of a world corpus; this is "
            "a view corpus (clips placed in views, cut where a view could not hold them): "
            "export it with --format videopose3d or npz, or make a world corpus "
            "(store: world) of the same archive")


def _write_world(arrays: WorldArrays, fmt: str, out: Path, split: str) -> list[Path]:
    if fmt == "amass":
        written = amass.write_amass(arrays, out)
        text = amass.readme(arrays, written, split)
    else:
        written = npz.write_world_npz(arrays, out)
        text = npz.world_readme(arrays, written, split)
    return _finish(arrays, fmt, out, split, False, written, text)


def _finish(arrays: CorpusArrays | WorldArrays, fmt: str, out: Path, split: str,
            h36m32: bool, written: list[Path], text: str) -> list[Path]:
    """Write the README and ``export.json`` beside the `written` files; every path."""
    write_bytes(out / "README.md", text.encode())
    written.append(out / "README.md")
    about = {"format": fmt, "split": split, "h36m32": h36m32,
             "corpus": str(arrays.folder.resolve()),
             "config_sha256": arrays.manifest.get("config_sha256"),
             "synthetic_body_models": bool(arrays.manifest.get("synthetic_body_models")),
             "clips": arrays.num_clips, "frames": int(arrays.offsets[-1])}
    return [*written, finish_output(out, written, about)]


def _write(arrays: CorpusArrays, fmt: str, out: Path, name: str, split: str,
           h36m32: bool) -> list[Path]:
    if fmt == "videopose3d":
        written = videopose3d.write_videopose3d(arrays, out, name, h36m32)
        text = videopose3d.readme(arrays, name, split, h36m32)
    else:
        written = npz.write_split_npz(arrays, out)
        text = npz.readme(arrays, written, split)
    return _finish(arrays, fmt, out, split, h36m32, written, text)
