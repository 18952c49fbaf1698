"""Error against speed (the paper's supplementary, "Error Modes and Limitations" and its
figure of MPJPE against the ground-truth pose velocity).

The relative pose velocity of a pose P_t (its equation):

    v_t = 1/J sum_j || (P_t,j - P_t,r) - (P_t-1,j - P_t-1,r) ||_2

over all J joints (the root r too, whose term is zero), with the root (pelvis) r. The
paper reports it in m/s, so the per-frame displacement is multiplied by the clip's frame
rate; the first frame of a clip has no previous pose: NaN.

``speed_bins``: the velocities divided into equal intervals of `bin_width_m_s` from 0
([k w, (k + 1) w), the last one holding the fastest frame), the MPJPE of all estimated
poses in each interval, for each series of per-frame errors (one per s_in, or adaptive
setting), and the cumulative distribution (CDF) of the velocities: the share of frames
slower than each interval's right edge. Frames without a velocity (the first of each clip)
are left out of every bin and of the CDF.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def pose_velocity(poses: np.ndarray, root: int, fps: float) -> np.ndarray:
    """(T,) relative pose velocity v_t (m/s) of a pose sequence; v_0 is NaN.

    Parameters
    ----------
    poses : array (T, J, 3), metres (any origin: made root-relative here)
    root : int, index of the root joint
    fps : float, the sequence's frame rate (Hz)
    """
    rel = np.asarray(poses, dtype=np.float64)
    rel = rel - rel[:, root:root + 1]
    velocity = np.full(len(rel), np.nan)
    if len(rel) > 1:
        velocity[1:] = np.linalg.norm(np.diff(rel, axis=0), axis=-1).mean(-1) * fps
    return velocity


def speed_bins(velocity_m_s: np.ndarray, errors_mm: dict[str, np.ndarray],
               bin_width_m_s: float = 0.1) -> dict[str, Any]:
    """MPJPE per equal velocity interval and the velocity CDF, as a report entry.

    Parameters
    ----------
    velocity_m_s : array (F,), the ground-truth velocity of every frame (NaN: no velocity)
    errors_mm : {label: array (F,)}, per-frame MPJPE (mm) of each series, same frames
    bin_width_m_s : float, the width of an interval (m/s)

    Returns ``{"bin_width_m_s", "edges_m_s" (B + 1), "frames" (B), "cdf_pct" (B),
    "mpjpe_mm": {label: (B) list, NaN for an empty interval}, "frames_without_velocity"}``.
    """
    if not bin_width_m_s > 0:
        raise ValueError(f"bin_width_m_s must be positive, got {bin_width_m_s}")
    velocity = np.asarray(velocity_m_s, dtype=np.float64)
    known = np.isfinite(velocity)
    index = np.floor(velocity[known] / bin_width_m_s).astype(np.int64)
    bins = int(index.max()) + 1 if len(index) else 0
    frames = np.bincount(index, minlength=bins)
    out: dict[str, Any] = {
        "bin_width_m_s": float(bin_width_m_s),
        "edges_m_s": [round(k * bin_width_m_s, 9) for k in range(bins + 1)],
        "frames": frames.tolist(),
        "cdf_pct": (100 * np.cumsum(frames) / max(int(known.sum()), 1)).tolist(),
        "frames_without_velocity": int((~known).sum()), "mpjpe_mm": {}}
    for label, err in errors_mm.items():
        sums = np.bincount(index, weights=np.asarray(err, np.float64)[known], minlength=bins)
        out["mpjpe_mm"][label] = [float(s / n) if n else math.nan
                                  for s, n in zip(sums, frames, strict=True)]
    return out


def speed_lines(speed: dict[str, Any]) -> list[str]:
    """Markdown lines of a ``speed_bins`` entry: one row per interval (frames, CDF, the
    MPJPE of each series), empty intervals kept (their MPJPE a dash)."""
    labels = list(speed["mpjpe_mm"])
    lines = ["", "## MPJPE against the ground-truth pose velocity", "",
             f"Relative pose velocity v_t (m/s) in intervals of {speed['bin_width_m_s']:g} "
             "m/s; CDF: the share of frames slower than the interval's right edge; "
             f"{speed['frames_without_velocity']} first frames of clips have no velocity.",
             "", "| v_t (m/s) | frames | CDF (%) | " + " | ".join(
                 f"MPJPE (mm), {label}" for label in labels) + " |",
             "|---" * (3 + len(labels)) + "|"]
    edges = speed["edges_m_s"]
    for k, n in enumerate(speed["frames"]):
        cells = [_mm(speed["mpjpe_mm"][label][k]) for label in labels]
        lines.append(f"| {edges[k]:.2f}-{edges[k + 1]:.2f} | {n} | "
                     f"{speed['cdf_pct'][k]:.1f} | " + " | ".join(cells) + " |")
    return lines


def _mm(value: float) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.1f}"
