"""The layouts of shards: the per-clip columns and per-frame arrays each corpus kind
stores, with their types and units, and the versions its shards carry (``schema``
builds and checks shards of them).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from ..kinds import VIEWS
from ..kinds import WORLD as WORLD_KIND

#: the view layout's version (every view shard written so far)
SCHEMA_VERSION = "1.0"
#: the world layout's version (1.1 adds it; view shards stay 1.0)
WORLD_SCHEMA_VERSION = "1.1"

#: Key of the JSON-encoded metadata in Parquet key-value metadata.
META_KEY = "mocap_pipeline"

STRING = "string"


@dataclass(frozen=True)
class Column:
    """One per-clip column: ``dtype`` a NumPy dtype name or ``STRING``; ``size`` 0 for a
    scalar, n for a fixed-size float vector of n values; ``unit`` for readers."""

    name: str
    dtype: str
    size: int = 0
    unit: str = ""


CLIP_COLUMNS: tuple[Column, ...] = (
    Column("clip_id", STRING),
    Column("relpath", STRING),
    Column("subset", STRING),
    Column("subject", STRING),
    Column("sequence", STRING),
    Column("split", STRING),
    Column("gender", STRING),
    Column("model_type", STRING),
    Column("fps", "float64", unit="Hz"),
    Column("num_frames", "int64"),
    Column("joint_set", STRING),
    Column("camera_name", STRING),
    Column("camera_width", "int32", unit="px"),
    Column("camera_height", "int32", unit="px"),
    Column("camera_fx", "float64", unit="px"),
    Column("camera_fy", "float64", unit="px"),
    Column("camera_cx", "float64", unit="px"),
    Column("camera_cy", "float64", unit="px"),
    Column("camera_k", "float64", 3),
    Column("camera_p", "float64", 2),
    Column("camera_R", "float64", 9),
    Column("camera_t", "float64", 3, unit="m"),
    Column("camera_distortion_model", STRING),
    Column("placement_yaw_rad", "float64", unit="rad"),
    Column("placement_offset_m", "float64", 3, unit="m"),
    Column("placement_frame_start", "int64"),
    Column("placement_frame_stop", "int64"),
    Column("placement_attempts", "int32"),
)

COLUMNS_BY_NAME = {column.name: column for column in CLIP_COLUMNS}
#: the per-clip columns a world shard keeps: the ids, rate, length and joint set
ID_COLUMNS = CLIP_COLUMNS[:11]

#: Per-frame arrays: name -> (channels C of (T, J, C), unit). The world joints are optional.
FRAME_ARRAYS: dict[str, tuple[int, str]] = {
    "joints_3d_camera": (3, "m"),
    "joints_2d": (2, "px"),
    "joints_3d_world": (3, "m"),
}
WORLD = "joints_3d_world"


@dataclass(frozen=True)
class Layout:
    """What the shards of one corpus kind store.

    kind: the corpus kind (``kinds.VIEWS`` or ``kinds.WORLD``); schema_version: the
    version its shards carry; columns: the per-clip columns, in file order; frames: the
    per-frame arrays, name -> (channels C of (T, J, C), unit), in file order; the first
    (``primary``) is present for every clip and sets the frame offsets; optional: arrays
    some clips may lack (null in Parquet, ``/clips/has_world`` false in HDF5).
    """

    kind: str
    schema_version: str
    columns: tuple[Column, ...]
    frames: dict[str, tuple[int, str]]
    optional: tuple[str, ...] = ()

    @property
    def primary(self) -> str:
        return next(iter(self.frames))


VIEW_LAYOUT = Layout(VIEWS, SCHEMA_VERSION, CLIP_COLUMNS, FRAME_ARRAYS, (WORLD,))
WORLD_LAYOUT = Layout(WORLD_KIND, WORLD_SCHEMA_VERSION, ID_COLUMNS, {WORLD: (3, "m")})
LAYOUTS = {layout.kind: layout for layout in (VIEW_LAYOUT, WORLD_LAYOUT)}
#: the metadata key naming a shard's corpus kind (absent: views, schema 1.0)
KIND_KEY = "corpus_kind"


def layout_of(meta: Mapping[str, Any]) -> Layout:
    """The layout file metadata names (``corpus_kind``; absent: views). KeyError for a
    kind this package does not know (``meta_problems`` reports it first)."""
    return LAYOUTS[meta.get(KIND_KEY, VIEWS)]
