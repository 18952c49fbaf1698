"""Rest-pose joint centres of the synthetic bodies (metres, model frame: y up, faces +z,
left side +x; a T-pose), per gender."""

from __future__ import annotations

import numpy as np

from ..skeleton import joint_names

GENDERS = ("male", "female", "neutral")
# (sx, sy, sz) scale about the pelvis joint applied to the neutral body, per gender
_GENDER_SCALE = {"male": (1.05, 1.03, 1.05), "female": (0.95, 0.97, 0.95),
                 "neutral": (1.0, 1.0, 1.0)}
_PELVIS = np.array([0.0, -0.225, 0.0])
#: x -> -x: the left side's points mirrored to the right side
MIRROR = np.array([-1.0, 1.0, 1.0])


def neutral_joints() -> dict[str, np.ndarray]:
    """Joint centres (3,) in metres of the neutral body, both sides."""
    centre = {
        "pelvis": (0.0, -0.225, 0.0), "spine1": (0.0, -0.115, 0.0), "spine2": (0.0, 0.0, 0.0),
        "spine3": (0.0, 0.06, 0.0), "neck": (0.0, 0.28, 0.0), "head": (0.0, 0.355, 0.0),
        "jaw": (0.0, 0.37, 0.025),
    }
    left = {
        "hip": (0.085, -0.31, 0.0), "knee": (0.10, -0.70, 0.0), "ankle": (0.09, -1.10, -0.03),
        "foot": (0.105, -1.155, 0.10), "collar": (0.075, 0.195, 0.0),
        "shoulder": (0.185, 0.225, 0.0), "elbow": (0.43, 0.215, -0.01),
        "wrist": (0.665, 0.215, 0.0), "eye": (0.032, 0.44, 0.075),
    }
    for finger, (base, step) in finger_layout().items():
        for i in range(3):
            left[f"{finger}{i + 1}"] = tuple(np.asarray(base) + np.asarray(step) * i)
    left["hand"] = left["middle1"]  # SMPL's hand joint sits at the middle knuckle
    out = {k: np.array(v, dtype=np.float64) for k, v in centre.items()}
    for k, v in left.items():
        out[f"left_{k}"] = np.array(v, dtype=np.float64)
        out[f"right_{k}"] = np.array(v, dtype=np.float64) * MIRROR
    return out


def finger_layout() -> dict[str, tuple[tuple[float, ...], tuple[float, ...]]]:
    """Left-hand finger base joint (3,) m and phalanx step (3,) m; palm down along +x."""
    return {
        "index": ((0.755, 0.213, 0.028), (0.030, -0.001, 0.001)),
        "middle": ((0.760, 0.213, 0.007), (0.033, -0.001, 0.0)),
        "pinky": ((0.748, 0.211, -0.033), (0.024, -0.001, -0.001)),
        "ring": ((0.755, 0.212, -0.013), (0.030, -0.001, -0.0005)),
        "thumb": ((0.690, 0.205, 0.025), (0.026, -0.003, 0.017)),
    }


def gender_transform(points: np.ndarray, gender: str) -> np.ndarray:
    """Scale neutral points (..., 3) m about the pelvis to the gender's build."""
    if gender not in GENDERS:
        raise ValueError(f"gender must be one of {GENDERS}, got {gender!r}")
    return _PELVIS + (points - _PELVIS) * np.array(_GENDER_SCALE[gender])


def intended_joints(model_type: str, gender: str) -> np.ndarray:
    """(K, 3) rest-pose joint centres in metres that `J_regressor @ v_template` reproduces."""
    table = neutral_joints()
    neutral = np.stack([table[n] for n in joint_names(model_type)])
    return gender_transform(neutral, gender)
