"""Check a written shard: ``validate_shard(path) -> list of problem lines`` (empty = OK).

Every line reads ``<file>: <check>: <detail>``; checks, in order:

- sha256: the file's hash equals ``expected_sha256`` (when given, e.g. from a manifest);
- open / metadata / schema: the file opens (Parquet page CRCs and HDF5 Fletcher-32
  checksums verified), its metadata is a supported schema_version with num_joints ==
  len(joint_names), and its columns / datasets, types and J match ``schema.py``;
- checksum: the stored content_sha256 matches the content (catches damage that decodes
  silently, e.g. a flipped byte in an uncompressed string or float);
- joint_set: every clip's joint_set equals the file's;
- offsets: per-frame offsets start at 0, never decrease and end at the array length;
- num_frames: each clip's num_frames equals the frames of each of its arrays;
- placement: placement_frame_stop - placement_frame_start == num_frames;
- finite: every stored float is finite (absent world joints excepted);
- depth: joints_3d_camera z > 0 (in front of the camera);
- image: joints_2d inside the image shrunk by ``margin_px`` on every side:
  margin_px <= u <= width - margin_px and margin_px <= v <= height - margin_px (points on
  the border count as inside; the same rule as ``Camera.visible``);
- camera / reprojection: the stored camera is valid and projecting joints_3d_camera
  through it (``Camera.project``, with distortion) reproduces joints_2d within
  ``REPROJECTION_TOL_PX``.

A world shard (``corpus_kind: world``) has no camera, placement or 2D: its checks stop
after ``finite`` (metadata, checksum, joint set, offsets, num_frames, finite values).

Given a corpus's ``plausible.Plausibility`` (``validate_corpus`` does), a shard whose own
checks all hold is then checked for physical plausibility (bone lengths, root speed, root
depth or height: ``plausible.py``), one ``plausible`` line per clip and broken bound.

Per-frame checks give one line per check and array, naming the first failing clip and
frame and counting the rest. The shard is read whole into memory.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..cameras import Camera
from ..errors import BadInput
from ..files import sha256_file
from .files import one_line
from .io import read_shard_data
from .plausible import Plausibility, plausibility_lines
from .schema import (
    WORLD_LAYOUT,
    ShardData,
    camera_dict,
    clip_frames,
    clip_row,
    content_digest,
    meta_problems,
)

REPROJECTION_TOL_PX = 1e-2

__all__ = ["REPROJECTION_TOL_PX", "check_data", "sha256_file", "validate_shard"]


def validate_shard(path: str | os.PathLike, margin_px: float = 0.0, *,
                   expected_sha256: str | None = None,
                   plausibility: Plausibility | None = None) -> list[str]:
    """Problems of the shard at ``path``, one line each (empty list: the shard is OK).

    Never raises for a damaged file: an unreadable one gives an ``open`` line.
    plausibility: the corpus's bounds, bones and depth range; None: no plausibility check.
    """
    if not Path(path).is_file():
        return [f"{path}: open: no such file"]
    problems = []
    if expected_sha256 is not None and (actual := sha256_file(path)) != expected_sha256:
        problems.append(f"{path}: sha256: file hash {actual} != expected {expected_sha256}")
    try:
        data = read_shard_data(path, verify=True)
    except BadInput as error:
        return problems + [one_line(error)]
    except Exception as error:  # any library error on a damaged file is a finding
        return problems + [f"{path}: open: cannot read the file "
                           f"({type(error).__name__}: {one_line(error)})"]
    lines = check_data(data, margin_px)
    if not lines and plausibility is not None:  # sound values only: no NaN, no bad offsets
        lines = plausibility_lines(data, plausibility)
    return problems + [f"{path}: {line}" for line in lines]


def check_data(data: ShardData, margin_px: float = 0.0) -> list[str]:
    """Problems of columnar shard data as ``<check>: <detail>`` lines (empty = OK)."""
    lines = meta_problems(data.meta) + _checksum_lines(data) + _joint_set_lines(data)
    offsets = _offsets_lines(data)
    if offsets:
        return lines + offsets  # without sound offsets, clips cannot be cut out
    if data.layout is WORLD_LAYOUT:  # no camera, placement or 2D to check
        return lines + _num_frames_lines(data) + _finite_lines(data)
    lines += _num_frames_lines(data) + _placement_lines(data) + _finite_lines(data)
    lines += _depth_lines(data)
    reproj = _reprojection_lines(data)
    if (data.meta.get("extra") or {}).get("joints_2d", "projected") != "projected":
        # target-dataset shards with detected or annotated 2D: such 2D is neither an exact
        # projection nor always inside the image; only the cameras themselves are checked
        return lines + [line for line in reproj if not line.startswith("reprojection")]
    return lines + _image_lines(data, margin_px) + reproj


# --------------------------------------------------------------------------- file level


def _checksum_lines(data: ShardData) -> list[str]:
    actual, stored = content_digest(data), data.meta.get("content_sha256")
    if actual == stored:
        return []
    return [f"checksum: content sha256 {actual[:16]}... != stored {str(stored)[:16]}...: "
            "the file was damaged or edited after writing"]


def _joint_set_lines(data: ShardData) -> list[str]:
    wanted = data.meta["joint_set"]
    bad = np.flatnonzero(data.columns["joint_set"] != wanted)
    if not len(bad):
        return []
    return [f"joint_set: {len(bad)} clip(s) say {data.columns['joint_set'][bad[0]]!r} "
            f"(first {_clip(data, bad[0])}), the file metadata says {wanted!r}"]


def _offsets_lines(data: ShardData) -> list[str]:
    lines, n = [], data.num_clips
    for name, offsets in data.offsets.items():
        size = len(data.frames[name])
        if len(offsets) != n + 1:
            lines.append(f"offsets: {name}: {len(offsets)} offsets for {n} clips")
        elif offsets[0] != 0 or np.any(np.diff(offsets) < 0) or offsets[-1] != size:
            lines.append(f"offsets: {name}: offsets must rise from 0 to its {size} frames "
                         f"(first {offsets[0]}, last {offsets[-1]})")
    return lines


# --------------------------------------------------------------------------- per clip


def _clip(data: ShardData, index: int) -> str:
    return f"clip {data.columns['clip_id'][index]!r} (#{index})"


def _clip_line(data: ShardData, check: str, bad: np.ndarray, what: str,
               detail: Callable[[int], str]) -> list[str]:
    """One line for per-clip failures ``bad`` (n,) bool; detail(i) explains the first."""
    failing = np.flatnonzero(bad)
    if not len(failing):
        return []
    first = int(failing[0])
    return [f"{check}: {what} in {len(failing)} of {data.num_clips} clip(s); first: "
            f"{_clip(data, first)}: {detail(first)}"]


def _num_frames_lines(data: ShardData) -> list[str]:
    lines, num_frames = [], data.columns["num_frames"]
    for name, offsets in data.offsets.items():
        lengths = np.diff(offsets)
        bad = lengths != num_frames
        if name in data.layout.optional:
            bad &= data.has_world
        lines += _clip_line(data, "num_frames", bad, f"num_frames != frames of {name}",
                            lambda i, lengths=lengths, name=name:
                            f"num_frames {num_frames[i]}, {name} has {lengths[i]}")
    return lines


def _placement_lines(data: ShardData) -> list[str]:
    columns = data.columns
    span = columns["placement_frame_stop"] - columns["placement_frame_start"]
    return _clip_line(data, "placement", span != columns["num_frames"],
                      "placement frame range != num_frames",
                      lambda i: f"frames [{columns['placement_frame_start'][i]}, "
                      f"{columns['placement_frame_stop'][i]}) for {columns['num_frames'][i]}")


def _frame_lines(data: ShardData, check: str, name: str, bad_frames: np.ndarray, what: str,
                 detail: Callable[[int], str]) -> list[str]:
    """One line for failing frames ``bad_frames`` (N,) of array ``name``; detail(frame)."""
    if not bad_frames.any():
        return []
    offsets = data.offsets[name]
    counts = np.concatenate([[0], np.cumsum(bad_frames)])
    per_clip = counts[offsets[1:]] - counts[offsets[:-1]]
    frame = int(np.argmax(bad_frames))
    clip = int(np.searchsorted(offsets, frame, side="right") - 1)
    return [f"{check}: {name}: {what} in {int(per_clip.sum())} frame(s) of "
            f"{np.count_nonzero(per_clip)} of {data.num_clips} clip(s); first: "
            f"{_clip(data, clip)} frame {frame - offsets[clip]}: {detail(frame)}"]


def _finite_lines(data: ShardData) -> list[str]:
    lines = []
    for column in data.layout.columns:
        if column.dtype == "float64":
            values = data.columns[column.name].reshape(data.num_clips, -1)
            lines += _clip_line(data, "finite", ~np.isfinite(values).all(axis=1),
                                f"non-finite {column.name}",
                                lambda i, values=values: f"{values[i].tolist()}")
    for name, values in data.frames.items():
        finite = np.isfinite(values).reshape(len(values), -1)
        lines += _frame_lines(data, "finite", name, ~finite.all(axis=1), "non-finite values",
                              lambda f, finite=finite: f"{np.count_nonzero(~finite[f])} "
                              "non-finite value(s)")
    return lines


def _depth_lines(data: ShardData) -> list[str]:
    z = data.frames["joints_3d_camera"][..., 2]
    behind = (z <= 0).any(axis=1)  # NaN compares False: reported by `finite` only
    return _frame_lines(data, "depth", "joints_3d_camera", behind, "joints with z <= 0",
                        lambda f: f"min z {np.nanmin(z[f]):.4g} m")


def _image_lines(data: ShardData, margin_px: float) -> list[str]:
    points = data.frames["joints_2d"]
    lengths = np.diff(data.offsets["joints_2d"])
    width = np.repeat(data.columns["camera_width"], lengths)[:, None]
    height = np.repeat(data.columns["camera_height"], lengths)[:, None]
    u, v = points[..., 0], points[..., 1]
    outside = ~((u >= margin_px) & (u <= width - margin_px)
                & (v >= margin_px) & (v <= height - margin_px))
    outside &= np.isfinite(points).all(axis=-1)  # non-finite: reported by `finite`

    def detail(f: int) -> str:
        j = int(np.argmax(outside[f]))
        return (f"joint {j} at ({u[f, j]:.1f}, {v[f, j]:.1f}) px, image "
                f"{width[f, 0]}x{height[f, 0]}, margin {margin_px} px")

    return _frame_lines(data, "image", "joints_2d", outside.any(axis=1),
                        "joints outside the image", detail)


def _reprojection_lines(data: ShardData) -> list[str]:
    errors = np.zeros(data.num_clips)
    bad_camera: dict[int, str] = {}
    for i in range(data.num_clips):
        points, pixels = clip_frames(data, "joints_3d_camera", i), clip_frames(data,
                                                                               "joints_2d", i)
        if len(points) != len(pixels):
            continue  # reported by `num_frames`
        try:
            camera = Camera.from_dict(camera_dict(clip_row(data, i)))
        except (TypeError, ValueError) as error:
            bad_camera[i] = one_line(error)
            continue
        errors[i] = _max_reprojection_error(camera, points, pixels)
    lines = _clip_line(data, "camera", np.isin(np.arange(data.num_clips), list(bad_camera)),
                       "invalid stored camera", lambda i: bad_camera[i])
    return lines + _clip_line(
        data, "reprojection", errors > REPROJECTION_TOL_PX,
        f"projecting joints_3d_camera misses joints_2d by more than {REPROJECTION_TOL_PX} px",
        lambda i: f"{errors[i]:.4g} px")


def _max_reprojection_error(camera: Camera, points: np.ndarray, pixels: np.ndarray) -> float:
    """Largest |project(points) - pixels| (px) over points that are finite and in front."""
    usable = np.isfinite(points).all(axis=-1) & np.isfinite(pixels).all(axis=-1)
    usable &= points[..., 2] > 0
    if not usable.any():
        return 0.0
    projected = camera.project(points[usable].astype(np.float64))
    return float(np.abs(projected - pixels[usable]).max())
