"""Views of one clip as one take seen by several cameras, in the clip's source world frame.

A corpus stores each view of a clip on its own: the clip's frames of the source motion
(world, z-up, metres), turned and moved onto the floor by the view's placement,
``X' = Rz(yaw) X + offset``, then seen by the view's rig camera, ``X_cam = R X' + t``.
The views of one clip (same input file, same frame range) are therefore one motion ``X``
seen by several cameras with the composed extrinsics ``R' = R Rz(yaw)``, ``t' = R offset +
t`` (``X_cam = R' X + t'``): that is the VideoPose3D layout's one world array per action
and one camera per view. Human3.6M corpora have zero placements, so ``X`` is the
dataset's own world.

Names: subject = the corpus's subject, prefixed with its subset (``CMU/01``) when the
exported clips come from more than one subset (AMASS subject folders repeat across
subsets); action = the sequence, followed by `` <start>-<stop>`` (its frame range) when
that sequence was cut into several clips, so ``action.split(' ')[0]`` is the sequence as
for Human3.6M's ``Walking 1``.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..placement import yaw_matrix
from .corpus_arrays import CorpusArrays

#: views of one take whose source-world joints disagree by more than this are not views
#: of one motion (float32 camera-frame joints agree to about 1e-6 m)
AGREEMENT_M = 1e-3


@dataclass
class Take:
    """One clip of one motion and its views.

    subject, action: the names it is exported under. split: the corpus split.
    views: (V,) clip numbers (rows of CorpusArrays) in corpus order: its cameras.
    """

    subject: str
    action: str
    split: str
    views: np.ndarray


def source_extrinsics(arrays: CorpusArrays, clip: int) -> tuple[np.ndarray, np.ndarray]:
    """(R' (3, 3), t' (3,) metres) of a view: source world -> camera frame, placement
    included (``X_cam = R' X + t'``)."""
    c = arrays.columns
    rotation = c["camera_R"][clip].reshape(3, 3)
    turn = yaw_matrix(float(c["placement_yaw_rad"][clip]))
    offset = c["placement_offset_m"][clip]
    return rotation @ turn, rotation @ offset + c["camera_t"][clip]


def source_world(arrays: CorpusArrays, clip: int) -> np.ndarray:
    """(T, J, 3) float64 metres: a view's joints in its clip's source world (z-up)."""
    rotation, translation = source_extrinsics(arrays, clip)
    camera = arrays.clip_frames("joints_3d_camera", clip).astype(np.float64)
    return (camera - translation) @ rotation  # R'^T (X_cam - t') for row vectors


def group_takes(arrays: CorpusArrays) -> list[Take]:
    """The takes of a corpus export, in corpus order (first view of each). Raises
    ConfigError when two takes would get the same names."""
    c = arrays.columns
    keys = list(zip(c["relpath"].tolist(), c["placement_frame_start"].tolist(),
                    c["placement_frame_stop"].tolist(), strict=True))
    views: dict[tuple, list[int]] = {}
    for clip, key in enumerate(keys):
        views.setdefault(key, []).append(clip)
    prefix = len(set(c["subset"].tolist())) > 1
    clips_per_sequence = Counter((c["subset"][v[0]], c["subject"][v[0]], c["sequence"][v[0]])
                                 for v in views.values())
    takes, seen = [], {}
    for (relpath, start, stop), members in views.items():
        first = members[0]
        subset, subject, sequence = c["subset"][first], c["subject"][first], c["sequence"][first]
        name = f"{subset}/{subject}" if prefix else subject
        action = sequence if clips_per_sequence[(subset, subject, sequence)] == 1 \
            else f"{sequence} {start}-{stop}"
        if (name, action) in seen:
            raise ConfigError(f"{arrays.folder}: clips of {seen[(name, action)]!r} and "
                              f"{relpath!r} would both be exported as {name}/{action}; "
                              "export the splits one at a time (--split)")
        seen[(name, action)] = relpath
        takes.append(Take(name, action, str(c["split"][first]), np.array(members)))
    return takes


def take_world(arrays: CorpusArrays, take: Take) -> np.ndarray:
    """(T, J, 3) float32 metres: the take's motion in its source world, from its first
    view; the other views must agree within ``AGREEMENT_M``."""
    world = source_world(arrays, int(take.views[0]))
    for clip in take.views[1:]:
        other = source_world(arrays, int(clip))
        gap = float(np.abs(other - world).max()) if other.shape == world.shape else np.inf
        if gap > AGREEMENT_M:
            raise ConfigError(f"{arrays.folder}: views {arrays.columns['clip_id'][take.views[0]]!r}"
                              f" and {arrays.columns['clip_id'][clip]!r} of one clip disagree "
                              f"on its world joints (by {gap:.3g} m): the corpus's placements "
                              "do not match its joints; run `mocap-pipeline validate`")
    return world.astype(np.float32)
