"""The logical shard schema, shared by Parquet and HDF5, in one layout per corpus kind.

A shard holds clips of one corpus kind (``kinds``) that share one joint set. Its
``Layout`` names its schema version, per-clip columns and per-frame arrays:

- ``views`` (``VIEW_LAYOUT``, version ``SCHEMA_VERSION`` "1.0"): ``records.Clip``, one
  placed view of one clip (below);
- ``world`` (``WORLD_LAYOUT``, version ``WORLD_SCHEMA_VERSION`` "1.1"):
  ``records.WorldClip``, one whole resampled sequence in the source's world frame: the
  id columns (clip_id .. joint_set of the list below) and joints_3d_world (T, J, 3)
  float32 metres, present for every clip; no camera, placement, camera-frame or 2D
  columns. The metadata says ``corpus_kind: world``.

Version 1.1 adds the world layout. A view shard is still written as 1.0, its layout and
bytes unchanged (its metadata has no ``corpus_kind``), and a world shard as 1.1, so a
reader that knows only 1.0 refuses a world shard by its version instead of failing on
its columns. A view shard's clip (``views``):

- strings: clip_id, relpath, subset, subject, sequence, split, gender, model_type,
  joint_set, camera_name, camera_distortion_model;
- numbers: fps (float64, Hz), num_frames (int64), camera_width / camera_height (int32, px),
  camera_fx / fy / cx / cy (float64, px), placement_yaw_rad (float64, rad),
  placement_frame_start / placement_frame_stop (int64), placement_attempts (int32);
- fixed-size float64 vectors: camera_k (3), camera_p (2), camera_R (9, world-to-camera,
  row-major), camera_t (3, m), placement_offset_m (3, m);
- per-frame float32 arrays: joints_3d_camera (T, J, 3) metres, joints_2d (T, J, 2) pixels
  and, when any clip of the shard has them, joints_3d_world (T, J, 3) metres (absent for
  the other clips: null in Parquet, ``/clips/has_world`` false in HDF5).

The camera dict round-trips through the camera_* columns and the placement dict through
the placement_* columns; ``placement["camera_name"]`` is not stored twice: it must equal
``camera["name"]``.

File-level metadata (``make_meta``): schema_version, joint_set, joint_names, num_joints,
package_version, extra (a JSON object from the caller, e.g. a config sha256) and
content_sha256 (``content_digest``: sha256 of everything above and every value, so the
validator can detect corruption that decodes silently).

``ShardData`` is the columnar form both formats read into and write from; ``clips_to_data``
and ``data_to_clips`` convert between it and Clips; ``clip_to_row`` and ``row_to_clip`` do
one clip.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pyarrow as pa

from .. import __version__
from ..errors import BadInput
from ..kinds import VIEWS
from ..kinds import WORLD as WORLD_KIND
from ..records import Clip, WorldClip

# the layouts (``shards.layout``), re-exported: the shard modules import them from here
from .layout import CLIP_COLUMNS as CLIP_COLUMNS
from .layout import COLUMNS_BY_NAME as COLUMNS_BY_NAME
from .layout import FRAME_ARRAYS as FRAME_ARRAYS
from .layout import ID_COLUMNS as ID_COLUMNS
from .layout import KIND_KEY as KIND_KEY
from .layout import LAYOUTS as LAYOUTS
from .layout import META_KEY as META_KEY
from .layout import SCHEMA_VERSION as SCHEMA_VERSION
from .layout import STRING as STRING
from .layout import VIEW_LAYOUT as VIEW_LAYOUT
from .layout import WORLD as WORLD
from .layout import WORLD_LAYOUT as WORLD_LAYOUT
from .layout import WORLD_SCHEMA_VERSION as WORLD_SCHEMA_VERSION
from .layout import Column as Column
from .layout import Layout as Layout
from .layout import layout_of as layout_of

_CAMERA_KEYS = ("name", "width", "height", "fx", "fy", "cx", "cy", "k", "p", "R", "t",
                "distortion_model")
_PLACEMENT_KEYS = ("camera_name", "yaw_rad", "offset_m", "frame_start", "frame_stop",
                   "attempts")
_META_KEYS = ("schema_version", "joint_set", "joint_names", "num_joints", "package_version",
              "extra")


@dataclass
class ShardData:
    """Columnar content of one shard, the same for both file formats.

    meta: file-level metadata (``make_meta`` keys, plus content_sha256 once written/read).
    columns: CLIP_COLUMNS name -> (n,) array, or (n, size) float64 for vectors; strings are
        object arrays of str.
    frames: FRAME_ARRAYS name -> (N, J, C) float32, the clips' frames concatenated.
    offsets: same names -> (n + 1,) int64; clip i is ``frames[name][offsets[i]:offsets[i+1]]``.
    has_world: (n,) bool, which clips have joints_3d_world (the others get 0 frames in its
        offsets), or None when the shard stores no world joints.
    """

    meta: dict[str, Any]
    columns: dict[str, np.ndarray]
    frames: dict[str, np.ndarray]
    offsets: dict[str, np.ndarray]
    has_world: np.ndarray | None = None

    @property
    def layout(self) -> Layout:
        return layout_of(self.meta)

    @property
    def num_clips(self) -> int:
        return int(len(self.columns["clip_id"]))

    @property
    def num_frames(self) -> int:
        return int(len(self.frames[self.layout.primary]))


# --------------------------------------------------------------------------- metadata


def make_meta(joint_set: str, joint_names: Sequence[str],
              extra: Mapping[str, Any] | None = None, kind: str = VIEWS) -> dict[str, Any]:
    """File-level metadata of a shard (without content_sha256, which the writer adds).

    extra must be JSON-serialisable (no NaN); it is stored as JSON and comes back as its
    JSON round trip (tuples become lists). kind: the corpus kind; a world shard's
    metadata says so (``corpus_kind``) and carries the world layout's version.
    """
    names = [str(name) for name in joint_names]
    try:
        extra_json = json.dumps(dict(extra or {}), sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as error:
        raise ValueError(f"shard metadata `extra` must be a JSON object: {error}") from None
    meta = {"schema_version": LAYOUTS[kind].schema_version, "joint_set": str(joint_set),
            "joint_names": names, "num_joints": len(names), "package_version": __version__,
            "extra": json.loads(extra_json)}
    if kind != VIEWS:  # view shards keep the metadata (and bytes) of schema 1.0
        meta[KIND_KEY] = kind
    return meta


def encode_meta(meta: Mapping[str, Any]) -> str:
    """Canonical JSON of metadata (sorted keys, no spaces): same meta -> same bytes."""
    return json.dumps(dict(meta), sort_keys=True, separators=(",", ":"), ensure_ascii=False,
                      allow_nan=False)


def meta_problems(meta: Mapping[str, Any]) -> list[str]:
    """What is wrong with file-level metadata, as ``"metadata: ..."`` lines (empty = OK)."""
    missing = [key for key in (*_META_KEYS, "content_sha256") if key not in meta]
    if missing:
        return [f"metadata: missing key(s) {missing}"]
    kind = meta.get(KIND_KEY, VIEWS)
    if kind not in LAYOUTS:
        return [f"metadata: corpus_kind {kind!r} is not one this package reads "
                f"({', '.join(LAYOUTS)})"]
    problems = []
    wanted = LAYOUTS[kind].schema_version
    if meta["schema_version"] != wanted:
        problems.append(f"metadata: schema_version {meta['schema_version']!r} is not the "
                        f"supported {wanted!r} (of {kind} shards)")
    names = meta["joint_names"]
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        problems.append("metadata: joint_names must be a list of strings")
    elif meta["num_joints"] != len(names):
        problems.append(f"metadata: num_joints {meta['num_joints']} != {len(names)} "
                        "joint_names")
    if not isinstance(meta["joint_set"], str):
        problems.append("metadata: joint_set must be a string")
    if not isinstance(meta["extra"], dict):
        problems.append("metadata: extra must be a JSON object")
    return problems


# --------------------------------------------------------------------------- one clip


def clip_to_row(clip: Clip) -> dict[str, Any]:
    """Per-clip values of CLIP_COLUMNS as plain Python values (vectors as lists)."""
    camera, placement = _checked_dicts(clip)
    return {
        "clip_id": clip.clip_id, "relpath": clip.relpath, "subset": clip.subset,
        "subject": clip.subject, "sequence": clip.sequence, "split": clip.split,
        "gender": clip.gender, "model_type": clip.model_type, "fps": clip.fps,
        "num_frames": clip.num_frames, "joint_set": clip.joint_set,
        "camera_name": camera["name"], "camera_width": camera["width"],
        "camera_height": camera["height"], "camera_fx": camera["fx"],
        "camera_fy": camera["fy"], "camera_cx": camera["cx"], "camera_cy": camera["cy"],
        "camera_k": list(camera["k"]), "camera_p": list(camera["p"]),
        "camera_R": np.asarray(camera["R"], dtype=np.float64).reshape(-1).tolist(),
        "camera_t": list(camera["t"]), "camera_distortion_model": camera["distortion_model"],
        "placement_yaw_rad": placement["yaw_rad"],
        "placement_offset_m": list(placement["offset_m"]),
        "placement_frame_start": placement["frame_start"],
        "placement_frame_stop": placement["frame_stop"],
        "placement_attempts": placement["attempts"],
    }


def _checked_dicts(clip: Clip) -> tuple[Mapping[str, Any], Mapping[str, Any]]:
    """The clip's camera and placement dicts, after checking they hold exactly their keys."""
    for what, data, keys in (("camera", clip.camera, _CAMERA_KEYS),
                             ("placement", clip.placement, _PLACEMENT_KEYS)):
        if not isinstance(data, Mapping) or set(data) != set(keys):
            got = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(f"clip {clip.clip_id!r}: {what} must hold exactly the keys "
                             f"{', '.join(keys)}; got {got}")
    if clip.placement["camera_name"] != clip.camera["name"]:
        # Stored once (camera_name); a mismatch would not survive the round trip.
        raise ValueError(f"clip {clip.clip_id!r}: placement camera_name "
                         f"{clip.placement['camera_name']!r} != camera name "
                         f"{clip.camera['name']!r}")
    return clip.camera, clip.placement


def camera_dict(row: Mapping[str, Any]) -> dict[str, Any]:
    """The ``Camera.to_dict()`` form of a row's camera_* values (R back to 3x3 lists)."""
    return {
        "name": row["camera_name"], "width": row["camera_width"],
        "height": row["camera_height"], "fx": row["camera_fx"], "fy": row["camera_fy"],
        "cx": row["camera_cx"], "cy": row["camera_cy"], "k": list(row["camera_k"]),
        "p": list(row["camera_p"]),
        "R": [list(row["camera_R"][i:i + 3]) for i in (0, 3, 6)],
        "t": list(row["camera_t"]), "distortion_model": row["camera_distortion_model"],
    }


_ID_NAMES = tuple(column.name for column in ID_COLUMNS if column.name != "num_frames")


def world_clip_to_row(clip: WorldClip) -> dict[str, Any]:
    """Per-clip values of ``ID_COLUMNS`` of a world clip as plain Python values."""
    return {name: getattr(clip, name) for name in _ID_NAMES} | {"num_frames": clip.num_frames}


def row_to_clip(row: Mapping[str, Any], frames: Mapping[str, np.ndarray | None],
                kind: str = VIEWS) -> Clip | WorldClip:
    """Inverse of ``clip_to_row`` (``world_clip_to_row`` for kind ``world``): a row of
    plain values plus the per-frame arrays -> Clip (WorldClip)."""
    scalars = {name: row[name] for name in _ID_NAMES}
    if kind == WORLD_KIND:
        return WorldClip(**scalars, joints_3d_world=frames[WORLD])
    camera = camera_dict(row)
    placement = {
        "camera_name": row["camera_name"], "yaw_rad": row["placement_yaw_rad"],
        "offset_m": list(row["placement_offset_m"]),
        "frame_start": row["placement_frame_start"],
        "frame_stop": row["placement_frame_stop"], "attempts": row["placement_attempts"],
    }
    return Clip(**scalars, camera=camera, placement=placement,
                joints_3d_camera=frames["joints_3d_camera"], joints_2d=frames["joints_2d"],
                joints_3d_world=frames.get(WORLD))


# --------------------------------------------------------------------------- many clips


def clips_kind(clips: Sequence[Clip | WorldClip]) -> str:
    """The corpus kind of a shard's clips: views (all Clip) or world (all WorldClip)."""
    kinds = {WORLD_KIND if isinstance(clip, WorldClip) else VIEWS for clip in clips}
    if len(kinds) != 1:
        raise ValueError("a shard holds clips of one kind: views (Clip) or world (WorldClip)"
                         f", got {sorted(kinds) or 'no clip'}")
    return kinds.pop()


def clips_to_data(clips: Sequence[Clip | WorldClip], joint_set: str,
                  joint_names: Sequence[str], extra: Mapping[str, Any] | None = None
                  ) -> ShardData:
    """Columnar form of clips of one kind (checked: one joint set, J = len(joint_names),
    shapes), in that kind's layout.

    Arrays are cast to float32 (the stored type). The metadata gets its content_sha256.
    """
    if not clips:
        raise ValueError("a shard needs at least one clip")
    layout = LAYOUTS[clips_kind(clips)]
    meta = make_meta(joint_set, joint_names, extra, layout.kind)
    for clip in clips:
        _check_clip(clip, meta["joint_set"], meta["num_joints"], layout)
    to_row = world_clip_to_row if layout is WORLD_LAYOUT else clip_to_row
    rows = [to_row(clip) for clip in clips]
    columns = {column.name: column_array(column, [row[column.name] for row in rows])
               for column in layout.columns}
    data = ShardData(meta, columns, {}, {})
    for name in layout.frames:
        if name not in layout.optional:
            _add_frames(data, name, [getattr(clip, name) for clip in clips])
    if WORLD in layout.optional and any(clip.joints_3d_world is not None for clip in clips):
        data.has_world = np.array([clip.joints_3d_world is not None for clip in clips])
        _add_frames(data, WORLD, [clip.joints_3d_world for clip in clips])
    data.meta["content_sha256"] = content_digest(data)
    return data


def _check_clip(clip: Clip | WorldClip, joint_set: str, num_joints: int,
                layout: Layout) -> None:
    where = f"clip {clip.clip_id!r}"
    if clip.joint_set != joint_set:
        raise ValueError(f"{where}: joint_set {clip.joint_set!r} != the shard's {joint_set!r}")
    frames = clip.num_frames
    if frames < 1:
        raise ValueError(f"{where}: no frames")
    for name, (channels, _) in layout.frames.items():
        array = getattr(clip, name)
        if array is None and name in layout.optional:
            continue
        if np.shape(array) != (frames, num_joints, channels):
            raise ValueError(f"{where}: {name} has shape {np.shape(array)}, expected "
                             f"({frames}, {num_joints}, {channels}) (J = len(joint_names))")


def column_array(column: Column, values: Sequence[Any]) -> np.ndarray:
    """Values of one column for n clips -> (n,) or (n, size) array of the column's type."""
    if column.dtype == STRING:
        bad = [v for v in values if not isinstance(v, str)]
        if bad:
            raise TypeError(f"column {column.name}: expected strings, got {bad[0]!r}")
        array = np.empty(len(values), dtype=object)
        array[:] = list(values)
        return array
    array = np.asarray(values, dtype=column.dtype)
    expected = (len(values), column.size) if column.size else (len(values),)
    if array.shape != expected:
        raise ValueError(f"column {column.name}: expected shape {expected}, got {array.shape}")
    return array


def _add_frames(data: ShardData, name: str, arrays: Sequence[np.ndarray | None]) -> None:
    """Concatenate per-clip (T_i, J, C) arrays (None: 0 frames) into data.frames/offsets."""
    present = [np.asarray(a, dtype=np.float32) for a in arrays if a is not None]
    lengths = [0 if a is None else len(a) for a in arrays]
    data.frames[name] = np.ascontiguousarray(np.concatenate(present))
    data.offsets[name] = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)


def data_to_clips(data: ShardData) -> list[Clip | WorldClip]:
    """Clips (WorldClips for a world shard) of columnar data; arrays are views into
    ``data.frames``.

    Raises ValueError when a clip's num_frames disagrees with its arrays.
    """
    clips = []
    for i in range(data.num_clips):
        row = clip_row(data, i)
        frames = {name: clip_frames(data, name, i) for name in data.frames}
        for name, array in frames.items():
            if array is not None and len(array) != row["num_frames"]:
                raise ValueError(f"num_frames: clip {row['clip_id']!r} (#{i}) stores "
                                 f"num_frames {row['num_frames']} but {name} has "
                                 f"{len(array)} frames")
        clips.append(row_to_clip(row, frames, data.layout.kind))
    return clips


def clips_and_meta(data: ShardData, path: Any) -> tuple[list[Clip | WorldClip], dict]:
    """(Clips, metadata) of read shard data; BadInput naming `path` if the clips are bad."""
    try:
        return data_to_clips(data), data.meta
    except ValueError as error:
        raise BadInput(f"{path}: {error}") from None


def clip_row(data: ShardData, index: int) -> dict[str, Any]:
    """Plain Python values (``clip_to_row`` form) of clip ``index``'s columns."""
    return {column.name: _python_value(column, data.columns[column.name][index])
            for column in data.layout.columns}


def clip_frames(data: ShardData, name: str, index: int) -> np.ndarray | None:
    """Frames (T, J, C) of clip ``index`` in array ``name``; None for a clip without it."""
    if name in data.layout.optional and (data.has_world is None or not data.has_world[index]):
        return None
    offsets = data.offsets[name]
    return data.frames[name][offsets[index]:offsets[index + 1]]


def _python_value(column: Column, value: Any) -> Any:
    """One stored value -> the plain Python type the Clip holds (str, int, float, list)."""
    if column.dtype == STRING:
        return str(value)
    if column.size:
        return [float(v) for v in value]
    return float(value) if column.dtype == "float64" else int(value)


# --------------------------------------------------------------------------- digests


def content_digest(data: ShardData) -> str:
    """sha256 (hex) of the metadata (less content_sha256) and every stored value.

    Computed on the canonical columnar form, so it is the same for both formats; strings
    are length-prefixed UTF-8, numbers little-endian in their schema types.
    """
    digest = hashlib.sha256()
    meta = {key: value for key, value in data.meta.items() if key != "content_sha256"}
    _update(digest, "meta", encode_meta(meta).encode("utf-8"))
    layout = data.layout
    for column in layout.columns:
        values = data.columns[column.name]
        if column.dtype == STRING:
            _update(digest, column.name, b"".join(_length_prefixed(str(v)) for v in values))
        else:
            _update(digest, column.name, _le_bytes(values, column.dtype))
    for name in layout.frames:
        if name in data.frames:
            _update(digest, name + ".offsets", _le_bytes(data.offsets[name], "int64"))
            _update(digest, name, _le_bytes(data.frames[name], "float32"))
    if data.has_world is not None:
        _update(digest, "has_world", np.asarray(data.has_world, dtype=np.uint8).tobytes())
    return digest.hexdigest()


def _update(digest: Any, name: str, payload: bytes | np.ndarray) -> None:
    """Feed a named, length-prefixed block so block boundaries cannot shift."""
    size = payload.nbytes if isinstance(payload, np.ndarray) else len(payload)
    digest.update(_length_prefixed(name))
    digest.update(int(size).to_bytes(8, "little"))
    digest.update(payload)


def _length_prefixed(text: str) -> bytes:
    raw = text.encode("utf-8")
    return len(raw).to_bytes(8, "little") + raw


def _le_bytes(array: np.ndarray, dtype: str) -> np.ndarray:
    """C-contiguous little-endian copy-or-view of array in dtype (hashlib reads its buffer)."""
    return np.ascontiguousarray(array, dtype=np.dtype(dtype).newbyteorder("<"))


# --------------------------------------------------------------------------- Arrow


def _arrow_type(dtype: str) -> pa.DataType:
    return {STRING: pa.string(), "float64": pa.float64(), "float32": pa.float32(),
            "int32": pa.int32(), "int64": pa.int64()}[dtype]


def _fixed_list(value_type: pa.DataType, size: int) -> pa.DataType:
    return pa.list_(pa.field("item", value_type, nullable=False), size)


def frames_arrow_type(num_joints: int, channels: int) -> pa.DataType:
    """``list<fixed_size_list<fixed_size_list<float32, C>, J>>``: one entry per frame."""
    joint = _fixed_list(pa.float32(), channels)
    return pa.list_(pa.field("item", _fixed_list(joint, num_joints), nullable=False))


def arrow_schema(num_joints: int, with_world: bool,
                 meta: Mapping[str, Any] | None = None, kind: str = VIEWS) -> pa.Schema:
    """Arrow schema of a shard of corpus kind `kind`: one row per clip, the layout's
    columns then its per-frame arrays (views: CLIP_COLUMNS, joints_3d_camera, joints_2d
    and, with ``with_world``, joints_3d_world; world: ID_COLUMNS and joints_3d_world).

    Every field is non-null except a view shard's joints_3d_world (null for clips without
    world joints). Field metadata holds the unit; ``meta`` (if given) goes JSON-encoded
    under META_KEY.
    """
    layout = LAYOUTS[kind]
    fields = []
    for column in layout.columns:
        value_type = _arrow_type(column.dtype)
        if column.size:
            value_type = _fixed_list(value_type, column.size)
        fields.append(pa.field(column.name, value_type, nullable=False,
                               metadata={"unit": column.unit} if column.unit else None))
    for name, (channels, unit) in layout.frames.items():
        if name in layout.optional and not with_world:
            continue
        fields.append(pa.field(name, frames_arrow_type(num_joints, channels),
                               nullable=name in layout.optional, metadata={"unit": unit}))
    metadata = {META_KEY: encode_meta(meta)} if meta is not None else None
    return pa.schema(fields, metadata=metadata)
