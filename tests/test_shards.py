"""Shards: Parquet and HDF5 round trips, conversion, determinism, validation, atomic writes."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import mocap_pipeline
from mocap_pipeline.cameras import load_rig
from mocap_pipeline.errors import BadInput
from mocap_pipeline.files import sha256_file
from mocap_pipeline.placement import Placement
from mocap_pipeline.records import Clip
from mocap_pipeline.shards import (
    CLIP_COLUMNS,
    META_KEY,
    SCHEMA_VERSION,
    arrow_schema,
    convert,
    parquet,
    read_shard,
    validate_shard,
    write_shard,
)

H36M = load_rig("h36m")
J = 17
JOINT_NAMES = [f"joint_{j:02d}" for j in range(J)]
JOINT_SET = "h36m17"
EXTRA = {"config_sha256": "ab" * 32, "seed": 7}
SUFFIXES = {"parquet": ".parquet", "hdf5": ".h5"}


def make_clip(rng: np.random.Generator, index: int, frames: int, camera_index: int,
              with_world: bool = False) -> Clip:
    """A clip of a body-sized point cloud 3.5-5.5 m in front of an H36M camera."""
    camera = H36M[camera_index]
    centre = np.array([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(4.0, 5.0)])
    drift = np.cumsum(rng.normal(0.0, 0.003, (frames, 1, 3)), axis=0)
    joints = (centre + rng.uniform(-0.4, 0.4, (1, J, 3)) + drift).astype(np.float32)
    assert camera.visible(joints, margin_px=5.0).all()
    start = int(rng.integers(0, 500))
    placement = Placement(camera, rng.uniform(-np.pi, np.pi),
                          [rng.uniform(-1, 1), rng.uniform(-1, 1), 0.0], start, start + frames,
                          attempts=int(rng.integers(1, 5)))
    world = camera.camera_to_world(joints).astype(np.float32) if with_world else None
    return Clip(clip_id=f"CMU/0{index}/0{index}_01_poses.npz#0.{index}",
                relpath=f"CMU/0{index}/0{index}_01_poses.npz", subset="CMU",
                subject="Sübject-é" if index == 1 else f"0{index}",
                sequence=f"0{index}_01", split="train" if index % 2 else "val",
                gender="female", model_type="smplx", fps=30.0, joint_set=JOINT_SET,
                camera=camera.to_dict(), placement=placement.to_dict(),
                joints_3d_camera=joints,
                joints_2d=camera.project(joints.astype(np.float64)).astype(np.float32),
                joints_3d_world=world)


@pytest.fixture
def clips() -> list[Clip]:
    rng = np.random.default_rng(0)
    return [make_clip(rng, i, frames, camera_index=i * 5, with_world=i == 2)
            for i, frames in enumerate([40, 17, 63, 1])]


def write(tmp_path: Path, clips: list[Clip], fmt: str, name: str = "shard") -> Path:
    path = tmp_path / f"{name}{SUFFIXES[fmt]}"
    write_shard(path, clips, joint_set=JOINT_SET, joint_names=JOINT_NAMES, extra=EXTRA)
    return path


def assert_clips_equal(got: list[Clip], expected: list[Clip]) -> None:
    assert len(got) == len(expected)
    for a, b in zip(got, expected, strict=True):
        for field in dataclasses.fields(Clip):
            x, y = getattr(a, field.name), getattr(b, field.name)
            if isinstance(y, np.ndarray) or isinstance(x, np.ndarray):
                assert x is not None and y is not None, field.name
                assert x.dtype == np.float32 and x.shape == y.shape, field.name
                assert x.tobytes() == y.tobytes(), field.name  # bit-identical
            elif field.name in ("camera", "placement"):
                assert json.dumps(x) == json.dumps(y), field.name  # values and types
            else:
                assert x == y and type(x) is type(y), field.name


def problems_of(path: Path, **kwargs) -> list[str]:
    lines = validate_shard(path, **kwargs)
    assert all(line.startswith(f"{path}: ") and "\n" not in line for line in lines), lines
    return lines


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_round_trip(tmp_path, clips, fmt):
    path = tmp_path / f"shard{SUFFIXES[fmt]}"
    info = write_shard(path, clips, joint_set=JOINT_SET, joint_names=JOINT_NAMES, extra=EXTRA)
    assert info == {"clips": 4, "frames": 121, "bytes": path.stat().st_size,
                    "sha256": sha256_file(path)}
    got, meta = read_shard(path)
    assert_clips_equal(got, clips)
    assert got[0].joints_3d_world is None and got[2].joints_3d_world is not None
    assert meta["schema_version"] == SCHEMA_VERSION and meta["joint_set"] == JOINT_SET
    assert meta["joint_names"] == JOINT_NAMES and meta["num_joints"] == J
    assert meta["package_version"] == mocap_pipeline.__version__ and meta["extra"] == EXTRA
    assert got[0].joints_2d.flags.writeable


def test_shard_without_world_joints(tmp_path, clips):
    plain = [dataclasses.replace(c, joints_3d_world=None) for c in clips]
    for fmt in SUFFIXES:
        path = write(tmp_path, plain, fmt)
        assert_clips_equal(read_shard(path)[0], plain)
        assert problems_of(path) == []
    assert "joints_3d_world" not in pq.read_schema(tmp_path / "shard.parquet").names


def test_parquet_to_hdf5_to_parquet_is_lossless(tmp_path, clips):
    original = write(tmp_path, clips, "parquet", "original")
    convert(original, tmp_path / "middle.h5")
    convert(tmp_path / "middle.h5", tmp_path / "final.parquet")
    assert_clips_equal(read_shard(tmp_path / "middle.h5")[0], clips)
    assert_clips_equal(read_shard(tmp_path / "final.parquet")[0], clips)
    assert read_shard(tmp_path / "final.parquet")[1] == read_shard(original)[1]
    assert (tmp_path / "final.parquet").read_bytes() == original.read_bytes()


def test_parquet_with_several_row_groups(tmp_path, clips, monkeypatch):
    monkeypatch.setattr(parquet, "ROW_GROUP_CLIPS", 3)
    path = write(tmp_path, clips * 2, "parquet")
    assert pq.ParquetFile(path).num_row_groups == 3
    assert_clips_equal(read_shard(path)[0], clips * 2)
    assert problems_of(path) == []


def test_same_clips_give_same_bytes(tmp_path, clips):
    first = {fmt: write(tmp_path, clips, fmt, "first") for fmt in SUFFIXES}
    second = {fmt: write(tmp_path, clips, fmt, "second") for fmt in SUFFIXES}
    for fmt in SUFFIXES:
        assert first[fmt].read_bytes() == second[fmt].read_bytes(), fmt


def stored_times(obj) -> tuple[int, int, int, int]:
    """(access, modification, change, birth) times in an HDF5 object's header; all 0 when
    the object stores none."""
    info = h5py.h5o.get_info(obj.id)
    return info.atime, info.mtime, info.ctime, info.btime


def test_hdf5_shard_stores_no_timestamps(tmp_path, clips):
    """Two writes within the same second give the same bytes whatever is stored, so the
    clock is checked directly: no object header of the shard holds a time. A dataset
    written with times shows that the check sees them."""
    path = write(tmp_path, clips, "hdf5")
    objects = []
    with h5py.File(path, "r") as file:
        file.visititems(lambda name, obj: objects.append((name, stored_times(obj))))
        objects.append(("/", stored_times(file)))
    assert len(objects) > 10
    assert [name for name, times in objects if any(times)] == []
    with h5py.File(tmp_path / "control.h5", "w") as file:
        timed = file.create_dataset("timed", data=np.zeros(3), track_times=True)
        assert any(stored_times(timed))


# --------------------------------------------------------------------------- layouts


def test_parquet_is_a_plain_table(tmp_path, clips):
    path = write(tmp_path, clips, "parquet")
    table = pq.read_table(path)
    assert table.num_rows == 4
    assert table.column_names == [c.name for c in CLIP_COLUMNS] + [
        "joints_3d_camera", "joints_2d", "joints_3d_world"]
    assert table.schema.equals(arrow_schema(J, with_world=True))
    rows = table.to_pylist()
    assert rows[1]["subject"] == "Sübject-é" and rows[1]["num_frames"] == 17
    assert rows[0]["camera_R"] == np.asarray(clips[0].camera["R"]).reshape(-1).tolist()
    assert np.array(rows[1]["joints_2d"], np.float32).tobytes() == clips[1].joints_2d.tobytes()
    assert rows[0]["joints_3d_world"] is None and len(rows[2]["joints_3d_world"]) == 63
    meta = json.loads(table.schema.metadata[META_KEY.encode()])
    assert meta["joint_names"] == JOINT_NAMES and meta["extra"] == EXTRA
    nested = table.column("joints_3d_camera").to_numpy()[0]  # the pandas conversion
    assert np.stack([np.stack(f) for f in nested]).tobytes() == clips[0].joints_3d_camera.tobytes()


def test_hdf5_layout(tmp_path, clips):
    path = write(tmp_path, clips, "hdf5")
    with h5py.File(path, "r") as file:
        assert file.attrs["schema_version"] == SCHEMA_VERSION
        assert list(file.attrs["joint_names"]) == JOINT_NAMES
        assert file["clips/offsets"][()].tolist() == [0, 40, 57, 120, 121]
        assert file["clips/camera_R"].shape == (4, 9)
        assert file["clips/subject"].asstr()[1] == "Sübject-é"
        assert file["clips/has_world"][()].tolist() == [False, False, True, False]
        frames = file["frames/joints_3d_camera"]
        assert frames.shape == (121, J, 3) and frames.dtype == np.float32
        assert frames.compression == "gzip" and frames.shuffle and frames.fletcher32
        world = file["frames/joints_3d_world"][()]
        assert np.isnan(world[:57]).all() and np.isfinite(world[57:120]).all()


# --------------------------------------------------------------------------- writer errors


def test_writer_rejects_inconsistent_clips(tmp_path, clips):
    path = tmp_path / "bad.parquet"
    with pytest.raises(ValueError, match="joint_set"):
        write_shard(path, clips, joint_set="smpl24", joint_names=JOINT_NAMES)
    with pytest.raises(ValueError, match="shape"):
        write_shard(path, clips, joint_set=JOINT_SET, joint_names=JOINT_NAMES[:-1])
    moved = dataclasses.replace(clips[0], placement={**clips[0].placement, "camera_name": "x"})
    with pytest.raises(ValueError, match="camera_name"):
        write_shard(path, [moved], joint_set=JOINT_SET, joint_names=JOINT_NAMES)
    with pytest.raises(ValueError, match="suffix"):
        write_shard(tmp_path / "bad.npz", clips, joint_set=JOINT_SET, joint_names=JOINT_NAMES)
    with pytest.raises(ValueError, match="suffix"):
        write_shard(path, clips, "hdf5", joint_set=JOINT_SET, joint_names=JOINT_NAMES)
    assert list(tmp_path.iterdir()) == []


def test_reader_rejects_foreign_parquet(tmp_path):
    path = tmp_path / "foreign.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), path)
    with pytest.raises(BadInput, match="foreign.parquet: metadata"):
        read_shard(path)
    assert "metadata" in problems_of(path)[0]


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_accepts_good_shards(tmp_path, clips, fmt):
    path = write(tmp_path, clips, fmt)
    assert problems_of(path) == []
    assert problems_of(path, margin_px=5.0, expected_sha256=sha256_file(path)) == []
    assert any(": image: " in line for line in problems_of(path, margin_px=450.0))
    assert any(": sha256: " in line for line in problems_of(path, expected_sha256="0" * 64))


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_reports_truncated_file(tmp_path, clips, fmt):
    path = write(tmp_path, clips, fmt)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    assert problems_of(path)


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_reports_flipped_byte(tmp_path, clips, fmt):
    path = write(tmp_path, clips, fmt)
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    assert problems_of(path)


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
@pytest.mark.parametrize("array", ["joints_3d_camera", "joints_2d"])
def test_validate_reports_nan(tmp_path, clips, fmt, array):
    bad = getattr(clips[2], array).copy()
    bad[5, 3, 0] = np.nan
    clips[2] = dataclasses.replace(clips[2], **{array: bad})
    lines = problems_of(write(tmp_path, clips, fmt))
    assert any(f": finite: {array}: " in line and "#2) frame 5" in line for line in lines)


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_reports_points_outside_the_image(tmp_path, clips, fmt):
    shifted = clips[1].joints_2d.copy()
    shifted[:, :, 0] += 2000.0
    clips[1] = dataclasses.replace(clips[1], joints_2d=shifted)
    lines = problems_of(write(tmp_path, clips, fmt))
    assert any(": image: joints_2d: " in line and "#1)" in line for line in lines)
    assert any(": reprojection: " in line for line in lines)


@pytest.mark.parametrize("fmt", ["parquet", "hdf5"])
def test_validate_reports_points_behind_the_camera(tmp_path, clips, fmt):
    flipped = clips[0].joints_3d_camera.copy()
    flipped[3, :, 2] *= -1
    clips[0] = dataclasses.replace(clips[0], joints_3d_camera=flipped)
    lines = problems_of(write(tmp_path, clips, fmt))
    assert any(": depth: " in line and "frame 3" in line for line in lines)


def test_validate_reports_num_frames_mismatch_hdf5(tmp_path, clips):
    path = write(tmp_path, clips, "hdf5")
    with h5py.File(path, "r+") as file:
        file["clips/num_frames"][1] = 18
    lines = problems_of(path)
    assert any(": num_frames: " in line and "#1)" in line for line in lines)
    assert any(": checksum: " in line for line in lines)  # edited after writing


def test_validate_reports_num_frames_mismatch_parquet(tmp_path, clips):
    path = write(tmp_path, clips, "parquet")
    table = pq.read_table(path)
    index = table.column_names.index("num_frames")
    frames = table.column("num_frames").to_numpy().copy()
    frames[3] = 2
    table = table.set_column(index, table.schema.field(index), pa.array(frames))
    pq.write_table(table, path)
    lines = problems_of(path)
    assert any(": num_frames: " in line and "#3)" in line for line in lines)
    with pytest.raises(BadInput, match="num_frames"):
        read_shard(path)


def test_validate_reports_bad_offsets(tmp_path, clips):
    path = write(tmp_path, clips, "hdf5")
    with h5py.File(path, "r+") as file:
        file["clips/offsets"][2] = 200
    assert any(": offsets: " in line for line in problems_of(path))


@pytest.mark.parametrize("offsets", [[0, 40, 200, 120, 121], [0, 57, 40, 120, 121],
                                     [0, 17, 40, 30, 121], [0, 40, 39, 120, 121]])
def test_validate_reports_decreasing_offsets(tmp_path, clips, offsets):
    """Offsets that start at 0 and end at the frame count but fall somewhere (a shard
    without world joints, so no other array's offsets are touched): the offsets check
    names the array and nothing is cut out of the frames."""
    clips = [dataclasses.replace(c, joints_3d_world=None) for c in clips]
    path = write(tmp_path, clips, "hdf5")
    with h5py.File(path, "r+") as file:
        file["clips/offsets"][...] = offsets
    lines = problems_of(path)
    offset_lines = [line for line in lines if ": offsets: " in line]
    assert [line.split(": offsets: ")[1].split(":")[0] for line in offset_lines] == [
        "joints_3d_camera", "joints_2d"]
    assert all("(first 0, last 121)" in line for line in offset_lines)
    assert not any(check in line for line in lines for check in (": num_frames: ",
                                                                  ": finite: ", ": image: "))


def test_validate_reports_missing_file(tmp_path):
    assert problems_of(tmp_path / "absent.h5") == [f"{tmp_path / 'absent.h5'}: open: no such file"]


# --------------------------------------------------------------------------- atomic writes


def test_failed_write_leaves_nothing(tmp_path, clips, monkeypatch):
    def half_then_fail(path, *args):
        Path(path).write_bytes(b"PAR1 partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(parquet, "write_parquet_data", half_then_fail)
    with pytest.raises(RuntimeError, match="disk full"):
        write(tmp_path, clips, "parquet")
    assert list(tmp_path.iterdir()) == []


def test_failed_write_keeps_the_previous_shard(tmp_path, clips, monkeypatch):
    path = write(tmp_path, clips, "hdf5")
    before = path.read_bytes()

    def fail(*args):
        raise KeyboardInterrupt

    monkeypatch.setattr("mocap_pipeline.shards.hdf5.write_hdf5_data", fail)
    with pytest.raises(KeyboardInterrupt):
        write(tmp_path, clips[:1], "hdf5")
    assert path.read_bytes() == before and os.listdir(tmp_path) == [path.name]


def test_successful_write_leaves_no_temporary_files(tmp_path, clips):
    for fmt in SUFFIXES:
        write(tmp_path, clips, fmt)
    assert sorted(os.listdir(tmp_path)) == ["shard.h5", "shard.parquet"]
