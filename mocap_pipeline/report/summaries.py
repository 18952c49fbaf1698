"""Small summaries shared by the view and the world statistics: frames per key,
percentiles, each clip's source-sequence length."""

from __future__ import annotations

from collections import Counter

import numpy as np

from ..resample import output_length

PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def sequence_frames(manifest: dict, relpaths: list[str]) -> np.ndarray:
    """(n,) int64 length at the corpus rate of each clip's source sequence, from the
    manifest's record of the input (frames and rate as read, after any fps override)."""
    fps = float(manifest["config"]["fps"])
    length = {i["relpath"]: output_length(int(i["source_frames"]), float(i["source_fps"]), fps)
              for i in manifest["inputs"] if i["status"] == "ok" and i.get("source_fps")}
    return np.asarray([length[r] for r in relpaths], dtype=np.int64)


def frames_by(keys: list[str], frames: np.ndarray) -> dict[str, int]:
    """Frames summed per key (e.g. camera or split of each clip), sorted by key."""
    counts: Counter[str] = Counter()
    for key, n in zip(keys, frames.tolist(), strict=True):
        counts[key] += n
    return dict(sorted(counts.items()))


def percentiles(x: np.ndarray, extremes: tuple[float, float] | None = None
                ) -> dict[str, float]:
    """{"p0": .., "p5": .., ..., "p100": ..} of values x (N,), rounded to 4 decimals.

    Parameters
    ----------
    x : (N,) float, the values (or a uniform sample of them)
    extremes : (min, max) of all the values x samples, for p0 and p100; None: x's own
    """
    out = {f"p{p}": round(float(np.percentile(x, p)), 4) for p in PERCENTILES}
    if extremes is not None:
        out["p0"], out["p100"] = round(float(extremes[0]), 4), round(float(extremes[1]), 4)
    return out
