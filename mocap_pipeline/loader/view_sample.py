"""What the views drawn at training time look like, for a report: a deterministic sample
of training windows of a corpus with world joints, a view drawn for each by each rule
(pass 0, seed 0), and the numbers a reader checks before training on them: how many
windows the in_view rule could not place, how deep the roots stand against the rig's own
range, and how many joints fall outside the image."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..cameras.depth import rig_depth_range
from .corpus import Corpus
from .dataset import PoseWindows
from .views import VIEW_RULES, drawn_depths
from .windows import WindowSpec

#: the AMASS pre-training windows (``uplift/configs/amass_351.yaml``)
REPORT_SPEC = WindowSpec(351, 5, (5, 10, 20))


def sample_fresh_views(folder: str | Path, *, spec: WindowSpec = REPORT_SPEC,
                       max_windows: int = 2000, seed: int = 0) -> dict[str, Any]:
    """Views of up to `max_windows` training windows, evenly spread over the corpus, by
    each rule; JSON-friendly.

    Parameters
    ----------
    folder : str or Path, a corpus with world joints (``store: world`` or ``keep_world``)
    spec : WindowSpec, the windows (default: the AMASS recipe's N = 351, s_out 5)
    max_windows : int, how many windows at most
    seed : int, the draws' seed (views of pass 0)

    Returns ``{"frames", "windows", "rig_range_m", "rules": {rule: {"unplaced_share",
    "root_depth" (``drawn_depths`` of the centre frames), "joints_off_image_share"
    (2D joints of every window frame outside the image)}}}``.
    """
    corpus = Corpus(folder, None, world=True)
    out: dict[str, Any] = {"frames": spec.frames, "rules": {}}
    for rule in VIEW_RULES:
        ds = PoseWindows(corpus, spec, train=True, seed=seed, views="fresh", view_rule=rule)
        index = np.unique(np.linspace(0, len(ds) - 1, min(max_windows, len(ds)))
                          .round().astype(np.int64))
        off, keyed, depth, unplaced = 0, 0, [], 0
        for a in range(0, len(index), 256):
            b = ds.batch(index[a:a + 256])
            mask = b["keyframe_mask"].numpy()
            off += _off_image(b["pose_2d"].numpy(), mask, b["camera"].numpy())
            keyed += int(mask.sum()) * len(corpus.joint_names)
            depth.append(b["view_root_depth_m"].numpy())
            unplaced += int(b["view_unplaced"].sum())
        out["windows"] = len(index)
        out["rig_range_m"] = [round(x, 4) for x in rig_depth_range(ds.views.rig)]
        out["rules"][rule] = {
            "unplaced_share": round(unplaced / max(len(index), 1), 6),
            "root_depth": drawn_depths(np.concatenate(depth), ds.views.rig),
            "joints_off_image_share": round(off / max(keyed, 1), 6)}
    return out


def _off_image(pose_2d: np.ndarray, keyframe_mask: np.ndarray, camera: np.ndarray) -> int:
    """Key-frame 2D joints (normalised, ``X / w * 2 - [1, h / w]``) outside the image:
    x outside [-1, 1] or y outside [-h / w, h / w]."""
    aspect = (camera[:, 5] / camera[:, 4])[:, None, None]
    x, y = pose_2d[..., 0], pose_2d[..., 1]
    outside = (np.abs(x) > 1) | (np.abs(y) > aspect)
    return int((outside & keyframe_mask[:, :, None]).sum())
