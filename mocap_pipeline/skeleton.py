"""The SMPL-family skeletons: joint names and parents in file order (the one copy).

SMPL has K = 24 joints, SMPL-H 52 (no SMPL hand joints, 15 finger joints per hand) and
SMPL-X 55 (jaw and eyes before the hands). Joints 0..21 (the body) are shared by all three.
"""

from __future__ import annotations

import numpy as np

MODEL_TYPES = ("smpl", "smplh", "smplx")
#: skeleton joints per model type (root + body + face / hands)
NUM_JOINTS = {"smpl": 24, "smplh": 52, "smplx": 55}

BODY_NAMES = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2",
    "left_ankle", "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar",
    "right_collar", "head", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
)
BODY_PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
NUM_BODY = len(BODY_NAMES)
FINGERS = ("index", "middle", "pinky", "ring", "thumb")
FACE_NAMES = ("jaw", "left_eye", "right_eye")


def hand_names(side: str) -> tuple[str, ...]:
    """15 finger joints of one hand in SMPL-H order (index, middle, pinky, ring, thumb)."""
    return tuple(f"{side}_{f}{i}" for f in FINGERS for i in (1, 2, 3))


def joint_names(model_type: str) -> tuple[str, ...]:
    """Skeleton joint names (K,) of a model type in file order (K = 24, 52 or 55)."""
    if model_type not in MODEL_TYPES:
        raise ValueError(f"unknown body model type {model_type!r} (smpl, smplh or smplx)")
    if model_type == "smpl":
        return BODY_NAMES + ("left_hand", "right_hand")
    hands = hand_names("left") + hand_names("right")
    if model_type == "smplh":
        return BODY_NAMES + hands
    return BODY_NAMES + FACE_NAMES + hands


def parent_name(name: str) -> str | None:
    """Parent joint of `name` (None for the root): hands and faces hang off wrists and head."""
    if name in BODY_NAMES:
        p = BODY_PARENTS[BODY_NAMES.index(name)]
        return None if p < 0 else BODY_NAMES[p]
    if name in FACE_NAMES:
        return "head"
    side, rest = name.split("_", 1)
    if rest == "hand" or rest[-1] == "1":  # SMPL's hand and each finger's base: the wrist
        return f"{side}_wrist"
    return name[:-1] + str(int(rest[-1]) - 1)


def parents(model_type: str) -> np.ndarray:
    """(K,) int64 parent index of each joint of a model type; -1 for the root."""
    names = joint_names(model_type)
    return np.array([-1 if parent_name(n) is None else names.index(parent_name(n))
                     for n in names], dtype=np.int64)
