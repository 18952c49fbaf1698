"""MPI-INF-3DHP scores per joint group and per activity, beside the overall PCK / AUC, as
the dataset's public MATLAB evaluation scripts tabulate them (``mpii_evaluate_errors``:
sequence-wise and activity-wise tables; ``mpii_compute_3d_pck``: PCK at 150 mm and AUC
over 0:5:150 mm per joint group and "Total").

Facts of those scripts followed here:

- joint groups (``mpii_get_pck_auc_joint_groups``), over the test set's first 14 joints:
  Head (head top), Neck, Shou, Elbow, Wrist, Hip, Knee, Ankle (left and right together);
  "Total" pools the 14 joints (their curves weighted by group size).
- activities (``mpii_get_activity_name``), the test set's per-frame
  ``activity_annotation`` 1-7: Standing/Walking, Exercising, Sitting, Reaching/Crouching,
  On The Floor, Sports, Miscellaneous; "All" is every frame.
- MPJPE per activity: the mean over frames and all 17 joints of the root-relative
  error.

Our choices: the coarse body parts head (head top, neck), torso (shoulders, hips), arms
(elbows, wrists) and legs (knees, ankles) are unions of the script's groups, a partition
of its 14 joints (the script prints only its eight groups). A joint counts as correct at
error <= threshold, as ``uplift.scores.pck_scores`` for the overall scores (the script
writes ``<``; the two differ only for errors exactly on a threshold); both AUC ranges are
reported, the script's 0:5:150 mm first. The activities come from the test set's own
``annot_data.mat`` files (the corpus does not store them): ``uplift evaluate
--3dhp-root``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.sources.mpi_inf_3dhp import read_test_activities

from .evaluate import EvalSequence
from .scores import pck_scores

#: the joint groups of the dataset's script, by joint name (mpi_inf_3dhp17 names)
JOINT_GROUPS = {"Head": ("head_top",), "Neck": ("neck",),
                "Shou": ("right_shoulder", "left_shoulder"),
                "Elbow": ("right_elbow", "left_elbow"), "Wrist": ("right_wrist", "left_wrist"),
                "Hip": ("right_hip", "left_hip"), "Knee": ("right_knee", "left_knee"),
                "Ankle": ("right_ankle", "left_ankle")}
#: coarse body parts as unions of the script's groups (our choice)
BODY_PARTS = {"head": ("Head", "Neck"), "torso": ("Shou", "Hip"), "arms": ("Elbow", "Wrist"),
              "legs": ("Knee", "Ankle")}
#: the script's activity names of activity_annotation 1-7
ACTIVITIES = {1: "Standing/Walking", 2: "Exercising", 3: "Sitting", 4: "Reaching/Crouching",
              5: "On The Floor", 6: "Sports", 7: "Miscellaneous"}


def group_scores(joint_err_mm: np.ndarray, names: Sequence[str]) -> dict[str, Any]:
    """PCK / AUC (percent) per joint group, per body part and in total.

    Parameters
    ----------
    joint_err_mm : array (F, J), root-relative error of every joint of every frame (mm)
    names : the J joint names (must hold the 14 joints of ``JOINT_GROUPS``)

    Returns ``{"groups": {group: pck_scores}, "parts": {part: pck_scores},
    "total": pck_scores}`` over the groups' joints.
    """
    missing = sorted({n for js in JOINT_GROUPS.values() for n in js} - set(names))
    if missing:
        raise ValueError(f"joint set lacks the MPI-INF-3DHP joints {missing}")
    cols = {g: [list(names).index(n) for n in js] for g, js in JOINT_GROUPS.items()}
    groups = {g: pck_scores(joint_err_mm[:, c]) for g, c in cols.items()}
    parts = {p: pck_scores(joint_err_mm[:, [i for g in gs for i in cols[g]]])
             for p, gs in BODY_PARTS.items()}
    every = [i for c in cols.values() for i in c]
    return {"groups": groups, "parts": parts, "total": pck_scores(joint_err_mm[:, every])}


def breakdown(joint_err_mm: np.ndarray, names: Sequence[str], sequences: np.ndarray,
              activities: np.ndarray | None) -> dict[str, Any]:
    """The script's tables of one s_in: per sequence, per activity (when known) and all
    frames, each with frames, MPJPE (mm, all J joints) and ``group_scores``.

    Parameters
    ----------
    joint_err_mm : array (F, J), every scored frame's joint errors (mm)
    names : the J joint names
    sequences : array (F,) of str, each frame's test sequence (TS1 ...)
    activities : array (F,) of int (1-7) or None
    """
    def row(sel: np.ndarray) -> dict[str, Any]:
        err = joint_err_mm[sel]
        return {"frames": int(sel.sum()), "mpjpe_mm": float(err.mean()) if err.size else
                float("nan"), **group_scores(err, names)}

    out: dict[str, Any] = {"per_sequence": {s: row(sequences == s)
                                            for s in sorted(set(sequences.tolist()))}}
    if activities is not None:
        out["per_activity"] = {name: row(activities == k) for k, name in ACTIVITIES.items()
                               if (activities == k).any()}
    out["all"] = row(np.ones(len(joint_err_mm), dtype=bool))
    return out


def frame_activities(seqs: Sequence[EvalSequence], root: str | Path) -> np.ndarray:
    """(F,) int: the activity of every frame of the clips, in order, read from
    ``<root>/<sequence>/annot_data.mat`` (``activity_annotation``) at the clip's frames of
    its recording (``frame_start`` + index); ConfigError naming the file and the fix."""
    root = Path(root)
    cache: dict[str, np.ndarray] = {}
    out = []
    for seq in seqs:
        path = root / seq.sequence / "annot_data.mat"
        if seq.sequence not in cache:
            if not path.is_file():
                raise ConfigError(f"{path}: no such file; --3dhp-root must be the "
                                  "MPI-INF-3DHP test set folder holding TS1 ... TS6 (the "
                                  "one the corpus was made from)")
            cache[seq.sequence] = read_test_activities(path)
        labels = cache[seq.sequence]
        stop = seq.frame_start + len(seq)
        if stop > len(labels):
            raise ConfigError(f"{path}: activity_annotation has {len(labels)} frames, clip "
                              f"{seq.name} needs frames {seq.frame_start}-{stop}: not the "
                              "test set the corpus was made from")
        out.append(labels[seq.frame_start:stop])
    return np.concatenate(out) if out else np.zeros(0, dtype=np.int64)

