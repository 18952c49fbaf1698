"""What a trained model must beat: the validation MPJPE of two poses that ignore the input.

- the mean pose: the mean root-relative pose of the training split, one pose for every
  validation centre (a model that learned nothing of the 2D input can reach it);
- the zero pose: every joint at the root (its MPJPE is the mean distance of the joints
  from the root, a scale of the validation poses).

Both are scored on the centres ``uplift.evaluate.ValidationSet`` (or
``FreshValidationSet``) scores, with the MPJPE of ``uplift.metrics``, in mm.

``pose_baselines`` is the pure computation; ``run_baselines`` gathers its inputs for a
training run and keeps them in the run folder (``baselines.json``), so a resumed run and
its learning curve reuse them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from mocap_pipeline.files import write_json
from mocap_pipeline.loader import Corpus

from .evaluate import ValidationSet, corpus_sequences
from .fresh_validation import FreshValidationSet
from .metrics import mpjpe

if TYPE_CHECKING:
    from .data import StreamBatches
    from .recipe import TrainConfig
    from .training import Training

#: the file ``run_baselines`` keeps them in, in the run folder
BASELINES_FILE = "baselines.json"
#: rows of fresh-view training batches the mean pose is taken over (views are drawn per
#: window and pass, so the training poses exist only as drawn)
FRESH_MEAN_ROWS = 2048
BASELINE_KEYS = ("mean_pose_mpjpe_mm", "zero_pose_mpjpe_mm")


def mean_root_relative_pose(poses_m: Iterable[np.ndarray], root: int) -> np.ndarray:
    """(J, 3) float64 metres: the mean over every pose of `poses_m` after subtracting its
    root joint.

    Parameters
    ----------
    poses_m : iterable of float arrays (..., J, 3), metres, any origin (e.g. one per
        shard or batch)
    root : int, the root joint
    """
    total, count = None, 0
    for poses in poses_m:
        p = np.asarray(poses, dtype=np.float64).reshape(-1, *np.shape(poses)[-2:])
        rel = p - p[:, root: root + 1]
        total = rel.sum(0) if total is None else total + rel.sum(0)
        count += len(rel)
    if not count:
        raise ValueError("no training poses to average")
    return total / count


def pose_baselines(mean_pose_m: np.ndarray, val_poses_m: np.ndarray, root: int
                   ) -> dict[str, float]:
    """MPJPE (mm) of the mean pose and of the zero pose against the validation poses.

    Parameters
    ----------
    mean_pose_m : float array (J, 3), metres, root-relative (``mean_root_relative_pose``)
    val_poses_m : float array (N, J, 3), metres, the ground truth of the validation
        centres (any origin: the MPJPE subtracts the root)
    root : int, the root joint

    Returns
    -------
    {"mean_pose_mpjpe_mm": float, "zero_pose_mpjpe_mm": float}; NaN for no poses.
    """
    g = torch.as_tensor(np.asarray(val_poses_m, dtype=np.float64))
    if not len(g):
        return dict.fromkeys(BASELINE_KEYS, math.nan)
    mean = torch.as_tensor(np.asarray(mean_pose_m, dtype=np.float64)).expand_as(g)
    return {"mean_pose_mpjpe_mm": 1000 * float(mpjpe(mean, g, root)),
            "zero_pose_mpjpe_mm": 1000 * float(mpjpe(torch.zeros_like(g), g, root))}


# ------------------------------------------------------------------ the poses of a run


def stored_training_poses(corpus: Corpus) -> Iterator[np.ndarray]:
    """(F, J, 3) camera-frame metres of the clips of `corpus`'s split, shard by shard (the
    stored views, not mirrored)."""
    for si, shard in enumerate(corpus.shards):
        arrays = corpus.shard_arrays(si)
        off = arrays["offsets"]
        clips = shard.clip_ids.tolist()
        yield np.concatenate([arrays["joints_3d_camera"][int(off[c]): int(off[c + 1])]
                              for c in clips]) if clips else np.zeros((0, 0, 3))


def fresh_training_poses(batches: StreamBatches, rows: int = FRESH_MEAN_ROWS
                         ) -> Iterator[np.ndarray]:
    """(B, M, J, 3) root-relative metres of the first steps' batches (their drawn views and
    mirrors, as training sees them) until `rows` rows."""
    seen, step = 0, 0
    while seen < rows:
        pose = batches[step]["pose_3d"].cpu().numpy()
        seen += len(pose)
        step += 1
        yield pose


def validation_poses(val: ValidationSet | FreshValidationSet, batch_size: int = 512
                     ) -> np.ndarray:
    """(N, J, 3) metres: the ground truth of every centre `val` scores, in its order."""
    if isinstance(val, ValidationSet):
        return np.concatenate([val.seqs[j.seq].pose_3d[j.centres] for j in val.jobs]) \
            if val.jobs else np.zeros((0, len(val.joints.names), 3))
    parts = []
    for ds, idx in val.by_stride:
        for a in range(0, len(idx), batch_size):
            pose = ds.batch(idx[a:a + batch_size])["pose_3d"]
            parts.append(pose[:, pose.shape[1] // 2].cpu().numpy())
    return np.concatenate(parts)


def training_baselines(t: Training) -> dict[str, float] | None:
    """``pose_baselines`` of a run: the mean pose of its training split (stored views: every
    frame; fresh views: ``FRESH_MEAN_ROWS`` rows of its first batches) on its validation
    centres; None without validation."""
    if t.val is None:
        return None
    dataset = t.batches.dataset
    poses = stored_training_poses(dataset.corpus) if dataset.views is None else \
        fresh_training_poses(t.batches)
    mean = mean_root_relative_pose(poses, t.joints.root)
    return pose_baselines(mean, validation_poses(t.val, t.cfg.batch_size), t.joints.root)


def _cache_key(cfg: TrainConfig) -> dict:
    return {"train_split": cfg.train_split, "val_split": cfg.val_split, "views": cfg.views,
            "val_centre_stride": cfg.val_centre_stride, "frames": cfg.frames,
            "seed": cfg.seed}


def run_baselines(t: Training) -> dict[str, float] | None:
    """The run's baselines (``training_baselines``), read from ``t.out/baselines.json``
    when it holds those of the same splits and windows, else computed and written there
    (when the folder exists). None without validation."""
    path = Path(t.out) / BASELINES_FILE
    key = _cache_key(t.cfg)
    if path.is_file():
        saved = json.loads(path.read_text())
        if saved.get("of") == key:
            return {k: float(saved[k]) for k in BASELINE_KEYS}
    scores = training_baselines(t)
    if scores is not None and path.parent.is_dir():
        write_json(path, {**scores, "of": key})
    return scores


def corpus_baselines(corpus_dir: str | Path, cfg: TrainConfig, split: str = "val"
                     ) -> dict[str, float]:
    """``pose_baselines`` of a stored-view corpus without a run: the mean pose of every
    frame of ``cfg.train_split`` on the centres of ``ValidationSet`` over `split` (a centre
    every ``cfg.val_centre_stride`` frames)."""
    corpus = Corpus(corpus_dir, cfg.train_split)
    mean = mean_root_relative_pose(stored_training_poses(corpus), int(corpus.root))
    seqs, joints = corpus_sequences(corpus_dir, split)
    val = ValidationSet(seqs, cfg.spec(), cfg.in_strides, joints, cfg.val_centre_stride,
                        actions=False)
    return pose_baselines(mean, validation_poses(val), joints.root)
