"""Plain data records passed between stages (dataclasses of NumPy arrays).

Conventions: metres; AMASS/world frame is z-up; axis-angle poses in the body model's
kinematic order (SMPL 24, SMPL-H 52, SMPL-X 55 joints, root first).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np


@dataclass
class Motion:
    """One motion sequence in SMPL-family parameters.

    poses: (T, 3K) float64 axis-angle, K = skeleton.NUM_JOINTS[model_type], kinematic order
        (SMPL-X: root, 21 body, jaw, left eye, right eye, 15 left hand, 15 right hand).
    trans: (T, 3) float64 root translation, metres, z-up world.
    betas: (B,) float64 shape coefficients (all of them, e.g. 16 for AMASS).
    dmpls: (T, D) float64 soft-tissue coefficients, or None.
    fps: frames per second of `poses`.
    relpath: path of the source file relative to the archive root (POSIX separators).
    """

    poses: np.ndarray
    trans: np.ndarray
    betas: np.ndarray
    dmpls: np.ndarray | None
    gender: str
    fps: float
    model_type: str
    subset: str
    subject: str
    sequence: str
    relpath: str
    split: str = "train"
    expression: np.ndarray | None = None
    v_template: np.ndarray | None = None  # (V, 3) subject template (SMPL-X stageii), or None

    @property
    def num_frames(self) -> int:
        return int(self.poses.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.poses.shape[1] // 3)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, seconds."""
        return (self.num_frames - 1) / self.fps

    def replace(self, **changes) -> Motion:
        return dataclasses.replace(self, **changes)


@dataclass(frozen=True)
class Skipped:
    """An input that produced nothing, with a one-line reason a user can act on."""

    relpath: str
    reason: str


@dataclass
class Clip:
    """One view of one clip of a motion: what a shard stores per clip.

    joints_3d_camera: (T, J, 3) float32 metres, camera frame (x right, y down, z forward).
    joints_2d: (T, J, 2) float32 pixels, with the camera's lens distortion.
    joints_3d_world: (T, J, 3) float32 metres, z-up world after placement, or None.
    camera: the camera as plain values (``Camera.to_dict()``: name, width, height, fx, fy,
        cx, cy, k (3), p (2), R (3x3 world-to-camera), t (3) metres, distortion_model).
    placement: ``Placement.to_dict()`` (camera_name, yaw_rad, offset_m, frame_start,
        frame_stop, attempts): frames are indices into the resampled sequence.
    clip_id: unique in a corpus: ``<relpath>#<clip>.<view>``.
    """

    clip_id: str
    relpath: str
    subset: str
    subject: str
    sequence: str
    split: str
    gender: str
    model_type: str
    fps: float
    joint_set: str
    camera: dict
    placement: dict
    joints_3d_camera: np.ndarray
    joints_2d: np.ndarray
    joints_3d_world: np.ndarray | None = None

    @property
    def num_frames(self) -> int:
        return int(self.joints_3d_camera.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.joints_3d_camera.shape[1])


@dataclass
class WorldClip:
    """One whole resampled sequence in the world frame: what a world corpus's shard stores
    per clip (no camera, no placement, no view: views are drawn at training time).

    joints_3d_world: (T, J, 3) float32 metres, the source's world frame (AMASS: z-up,
        the motion's own ``trans``), as the body model and regressor give them, unplaced.
    clip_id: unique in a corpus: ``<relpath>#0-<T>`` (the whole sequence).
    """

    clip_id: str
    relpath: str
    subset: str
    subject: str
    sequence: str
    split: str
    gender: str
    model_type: str
    fps: float
    joint_set: str
    joints_3d_world: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.joints_3d_world.shape[0])

    @property
    def num_joints(self) -> int:
        return int(self.joints_3d_world.shape[1])


@dataclass
class InputRecord:
    """How one input file was accounted for (a row of the manifest's ``inputs``)."""

    relpath: str
    bytes: int
    sha256: str
    status: str = "ok"
    reason: str | None = None
    clips: int = 0
    frames: int = 0
    source_frames: int = 0
    source_fps: float | None = None
    model_type: str | None = None
    split: str | None = None
    synthetic_model: bool | None = None  # converted with the synthetic stand-ins (not SMPL)

    def to_dict(self) -> dict:
        return dict(self.__dict__)
