"""MPI-INF-3DHP: its calibration files and training rig, its training set and its test set
as clips."""

from .calibration import TRAINING_CAMERAS, Y_UP_TO_Z_UP, read_3dhp_calibration, training_rig
from .test_set import (
    MODEL_FPS,
    NUM_JOINTS,
    SEQUENCE_FPS,
    SEQUENCES,
    clips_of_test_sequence,
    clips_of_test_set,
    read_test_activities,
    read_test_sequence,
    sequence_camera,
    sequences_of_test_set,
    valid_runs,
)
from .training_set import (
    ALL_JOINTS,
    KEPT_JOINTS,
    SEQUENCE_INFO,
    TRAIN_FPS,
    find_sequences,
    parse_cameras,
    read_annot_mat,
    require_scipy,
    resampled_runs,
    training_sequence_clips,
)

__all__ = [
    "ALL_JOINTS", "KEPT_JOINTS", "MODEL_FPS", "NUM_JOINTS", "SEQUENCES", "SEQUENCE_FPS",
    "SEQUENCE_INFO", "TRAINING_CAMERAS", "TRAIN_FPS", "Y_UP_TO_Z_UP", "clips_of_test_sequence",
    "clips_of_test_set",
    "find_sequences", "parse_cameras", "read_3dhp_calibration", "read_annot_mat",
    "read_test_activities", "read_test_sequence", "require_scipy", "resampled_runs",
    "sequence_camera",
    "sequences_of_test_set", "training_rig",
    "training_sequence_clips", "valid_runs",
]
