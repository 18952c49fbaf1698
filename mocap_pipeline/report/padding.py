"""How much of each training window is edge padding, and how deep the subjects stand.

The loader's windows are N frames (N odd) centred on every frame of a clip; a window
reaching past a clip's end repeats the clip's edge frame (edge padding: frozen poses). A
padded frame lies either beyond the real ends of the source sequence (there was nothing
to show) or inside the sequence beyond a clip cut (placement, or ``clip_frames``, cut
there: frames the corpus could have shown). The two are counted apart.

Root depth is compared with the rig's own range: the camera depths at which the rig's
floor region puts a standing subject's root.
"""

from __future__ import annotations

from typing import Any

import numpy as np

# one copy of the depth range and shares, beside the rig (the loader's views use them too)
from ..cameras.depth import ROOT_HEIGHT_M, depth_against, rig_depth_range, share

__all__ = ["REPORT_WINDOWS", "ROOT_HEIGHT_M", "depth_against", "rig_depth_range",
           "window_padding"]

#: window lengths the report prints (the paper's two models: N = 81 and N = 351)
REPORT_WINDOWS = (81, 351)


def _ramp_sum(peak: np.ndarray, count: np.ndarray) -> np.ndarray:
    """sum_{k=0}^{count-1} max(0, peak - k), elementwise for int arrays peak, count."""
    m = np.clip(np.minimum(count, peak), 0, None)
    return m * peak - m * (m - 1) // 2


def window_padding(starts: np.ndarray, stops: np.ndarray, sequence_frames: np.ndarray,
                   window: int) -> dict[str, Any]:
    """Padding of the windows of ``window`` frames centred on every frame of every clip.

    starts, stops: (n,) int, clip i is frames [starts[i], stops[i]) of its source sequence
    (at the corpus rate); sequence_frames: (n,) int, that sequence's length. Returns
    windows (count), window_frames (windows * N), and the shares of window frames that are
    padding beyond the sequence's ends (sequence_ends) and beyond clip cuts (clip_cuts).
    """
    if window < 1 or window % 2 == 0:
        raise ValueError(f"window must be odd and positive, got {window}")
    s, e, total = (np.asarray(a, dtype=np.int64) for a in (starts, stops, sequence_frames))
    if np.any(s < 0) or np.any(e <= s) or np.any(e > total):
        raise ValueError("clips must be non-empty ranges inside their sequences")
    half, length = (window - 1) // 2, e - s
    peak = np.full_like(length, half)
    padded = 2 * _ramp_sum(peak, length)               # both sides: same ramp from the edge
    ends = _ramp_sum(half - s, length) + _ramp_sum(half - (total - e), length)
    frames = int(length.sum()) * window
    return {"windows": int(length.sum()), "window_frames": frames,
            "sequence_ends": share(int(ends.sum()), frames),
            "clip_cuts": share(int((padded - ends).sum()), frames)}
