"""The uplifting authors' AMASS layout, for world corpora: one ``<SUBSET>.npz`` per AMASS
subset, as their public converter writes it with ``np.savez_compressed(positions_3d=...)``:

- ``positions_3d[subject][sequence]`` = ``{"positions_3d": (T, J, 3) float32, "frame_rate":
  fps}``: metres, the AMASS world frame (z up), joints in the joint set's order (h36m17:
  the fitted Human3.6M regressor's rows), the whole resampled sequence. ``sequence`` is
  the file's path below the subject folder without ``.npz`` (the file stem in AMASS's
  layout); files directly in a subset folder have subject ``""``.

The value is a pickled dict, as the layout demands (their loader opens it with
``np.load(path, allow_pickle=True)["positions_3d"].item()`` and asserts ``frame_rate ==
50``; they project it through Human3.6M cameras on the fly). ``sources.h36m``'s restricted
unpickler reads it back without running pickles.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..files import write_bytes
from .corpus_arrays import WorldArrays
from .videopose3d import object_npz

#: the file name of inputs that lie directly in the archive's root (no subset folder)
NO_SUBSET = "no_subset"


def sequence_key(relpath: str) -> tuple[str, str, str]:
    """(subset, subject, sequence) of an input's relative path, as the layout names them:
    ``CMU/01/01_01_poses.npz`` -> ("CMU", "01", "01_01_poses")."""
    parts = relpath[:-4].split("/") if relpath.endswith(".npz") else relpath.split("/")
    if len(parts) == 1:
        return NO_SUBSET, "", parts[0]
    if len(parts) == 2:
        return parts[0], "", parts[1]
    return parts[0], parts[1], "/".join(parts[2:])


def amass_content(arrays: WorldArrays) -> dict[str, dict[str, dict[str, dict[str, Any]]]]:
    """{subset: {subject: {sequence: {"positions_3d", "frame_rate"}}}} of every sequence."""
    out: dict[str, dict[str, dict[str, dict[str, Any]]]] = {}
    for i, relpath in enumerate(arrays.columns["relpath"].tolist()):
        subset, subject, sequence = sequence_key(str(relpath))
        out.setdefault(subset, {}).setdefault(subject, {})[sequence] = {
            "positions_3d": np.ascontiguousarray(arrays.clip_frames(i), dtype=np.float32),
            "frame_rate": float(arrays.columns["fps"][i])}
    return out


def write_amass(arrays: WorldArrays, out: Path) -> list[Path]:
    """One ``<SUBSET>.npz`` per subset present (sorted), atomically each; their paths."""
    written = []
    for subset, subjects in sorted(amass_content(arrays).items()):
        path = out / f"{subset}.npz"
        write_bytes(path, object_npz({"positions_3d": subjects}))
        written.append(path)
    return written


README = """\
# AMASS-layout export of {corpus} (the uplifting authors' format)

Made by `mocap-pipeline export --format amass` (split: {split}) from a world corpus. {notice}
Files: {files}, one per AMASS subset.

`positions_3d[subject][sequence]` is a dict: `positions_3d` (T, {joints}, 3) float32,
metres, the AMASS world frame (z up), joints in the order {names}; `frame_rate` (Hz, {fps}).
Each sequence is whole (no cuts, no views, no placement). `sequence` is the file's path
below the subject folder without `.npz`.

```python
import numpy as np
data = np.load("{first}", allow_pickle=True)["positions_3d"].item()
subject = next(iter(data)); sequence = next(iter(data[subject]))
joints = data[subject][sequence]["positions_3d"]          # (T, {joints}, 3) metres, z up
```
"""


def readme(arrays: WorldArrays, paths: list[Path], split: str) -> str:
    """The README.md written beside the files."""
    rates = sorted({float(f) for f in arrays.columns["fps"].tolist()})
    return README.format(corpus=arrays.folder.name, split=split,
                         notice=arrays.manifest.get("notice", ""),
                         files=", ".join(f"`{p.name}`" for p in paths), first=paths[0].name,
                         joints=len(arrays.joint_set["names"]),
                         names=", ".join(arrays.joint_set["names"]),
                         fps=", ".join(f"{r:g}" for r in rates))
