"""Synthetic demo and test data in the real file layouts (NOT SMPL, NOT AMASS).

The SMPL-family model files and AMASS are licensed and never shipped, so the demo and the
tests run the real loading code, smplx and every stage on stand-ins made here:

- ``body_models``: SMPL / SMPL-H / SMPL-X / DMPL files (``mesh``: the template surface,
  ``rest_pose``: its joint centres);
- ``motion``: plausible AMASS-convention motions (``motion_plans``: one plan per kind,
  ``curves``: angle curves and rotations);
- ``archive``: the demo archive (every AMASS quirk, three deliberately bad files), the
  long-locomotion archive (20 to 60 s sequences) and benchmark archives of any size.

Every byte written is a function of the inputs: never use these files for research results.
"""

from .archive import write_archive, write_demo_archive, write_long_archive
from .body_models import (
    NOTICE,
    NUM_BETAS,
    NUM_VERTICES,
    build_arrays,
    build_dmpl,
    dmpl_path,
    model_path,
    write_all,
    write_body_model,
    write_dmpl,
)
from .motion import make_motion, num_frames
from .motion_plans import KINDS
from .rest_pose import GENDERS, intended_joints

__all__ = [
    "GENDERS", "KINDS", "NOTICE", "NUM_BETAS", "NUM_VERTICES", "build_arrays", "build_dmpl",
    "dmpl_path", "intended_joints", "make_motion", "model_path", "num_frames", "write_all",
    "write_archive", "write_body_model", "write_demo_archive", "write_dmpl",
    "write_long_archive",
]
