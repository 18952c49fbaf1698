"""Corpus exports other training code reads without this package.

- ``videopose3d``: ``data_3d_<name>.npz`` / ``data_2d_<name>_<det>.npz`` as VideoPose3D
  and code built on it read them, and ``cameras_<name>.npz`` with each view's camera;
- ``npz``: plain NumPy ``<split>.npz`` files (no pickles).
Both read the corpus through ``corpus_arrays`` (the loader's checks, sha256 included) and
write each file atomically, a ``README.md`` and an ``export.json`` index beside them.
"""

from __future__ import annotations

import re
from pathlib import Path

from ..errors import ConfigError
from ..files import write_bytes
from . import npz, videopose3d
from .corpus_arrays import CorpusArrays, read_corpus
from .output import INDEX, finish_output, prepare_output
from .takes import Take, group_takes, source_extrinsics, source_world, take_world

FORMATS = ("videopose3d", "npz")
__all__ = ["FORMATS", "INDEX", "CorpusArrays", "Take", "export_corpus", "group_takes",
           "read_corpus", "source_extrinsics", "source_world", "take_world"]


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
    out = prepare_output(output, folder, overwrite)
    arrays = read_corpus(folder, None if split == "all" else split)
    try:
        return _write(arrays, fmt, out, name, split, h36m32)
    except OSError as error:  # permissions, a full disk: each file is whole or absent
        raise ConfigError(f"{error.filename or out}: cannot write the export "
                          f"({error.strerror or error}); check the --output folder") from None


def _write(arrays: CorpusArrays, fmt: str, out: Path, name: str, split: str,
           h36m32: bool) -> list[Path]:
    if fmt == "videopose3d":
        written = videopose3d.write_videopose3d(arrays, out, name, h36m32)
        text = videopose3d.readme(arrays, name, split, h36m32)
    else:
        written = npz.write_split_npz(arrays, out)
        text = npz.readme(arrays, written, split)
    write_bytes(out / "README.md", text.encode())
    written.append(out / "README.md")
    about = {"format": fmt, "split": split, "h36m32": h36m32,
             "corpus": str(arrays.folder.resolve()),
             "config_sha256": arrays.manifest.get("config_sha256"),
             "synthetic_body_models": bool(arrays.manifest.get("synthetic_body_models")),
             "clips": arrays.num_clips, "frames": int(arrays.offsets[-1])}
    return [*written, finish_output(out, written, about)]
