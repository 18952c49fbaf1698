"""MPI-INF-3DHP: its calibration files and training rig, and its test set as clips."""

from .calibration import Y_UP_TO_Z_UP, read_3dhp_calibration, training_rig
from .test_set import (
    NUM_JOINTS,
    SEQUENCES,
    clips_of_test_set,
    read_test_sequence,
    sequence_camera,
    valid_runs,
)

__all__ = [
    "NUM_JOINTS", "SEQUENCES", "Y_UP_TO_Z_UP", "clips_of_test_set", "read_3dhp_calibration",
    "read_test_sequence", "sequence_camera", "training_rig", "valid_runs",
]
