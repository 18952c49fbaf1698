"""`mocap-pipeline export`: the VideoPose3D layout and plain NumPy, read back the way their
consumers read them and compared with the shards read directly (pyarrow / h5py)."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import h5py
import numpy as np
import pyarrow.parquet as pq
import pytest

from mocap_pipeline.cli import main
from mocap_pipeline.sources.h36m import (
    KEPT_JOINTS,
    h36m_clips,
    load_positions_2d,
    load_positions_3d,
    read_npz_object,
)
from mocap_pipeline.targets import write_h36m_corpus

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # synthetic-corpus notice

# Human3.6M's 17 joints: left and right sides (shared/reference/FACTS.md)
H36M_LEFT, H36M_RIGHT = [4, 5, 6, 11, 12, 13], [1, 2, 3, 14, 15, 16]
# VideoPose3D's published camera 0 of S1 (common/h36m_dataset.py): quaternion (w, x, y, z),
# camera to world, and the camera centre in millimetres
S1_CAM0_ORIENTATION = [0.1407056450843811, -0.1500701755285263, -0.755240797996521,
                       0.6223280429840088]
S1_CAM0_CENTRE_MM = [1841.1070556640625, 4955.28466796875, 1563.4454345703125]
# the rows of the 32-joint layout the uplifting authors' Human3.6M loader keeps, in its order
# (goldbricklemon/uplift-upsample-3dhpe, keypoint_order.H36MOrderFull.to_17p_order)
AUTHORS_17_OF_32 = [3, 2, 1, 6, 7, 8, 0, 13, 12, 14, 15, 27, 26, 25, 17, 18, 19]


# ---------------------------------------------------------------- the shards, read directly


def shard_clips(folder: Path) -> list[dict]:
    """Every clip of a corpus as a dict of plain values and arrays, in manifest order,
    read with pyarrow or h5py alone (not through mocap_pipeline's readers)."""
    manifest = json.loads((folder / "manifest.json").read_text())
    clips = []
    for shard in manifest["shards"]:
        path = folder / shard["path"]
        clips += _parquet_clips(path) if path.suffix == ".parquet" else _hdf5_clips(path)
    return clips


def _parquet_clips(path: Path) -> list[dict]:
    rows = pq.read_table(path).to_pylist()
    for row in rows:
        for name in ("joints_3d_camera", "joints_2d", "camera_R", "camera_t", "camera_k",
                     "camera_p", "placement_offset_m"):
            row[name] = np.array(row[name], dtype=np.float64)
    return rows


def _hdf5_clips(path: Path) -> list[dict]:
    with h5py.File(path, "r") as f:
        g = f["clips"]
        offsets = g["offsets"][()]
        columns = {}
        for name, item in g.items():
            strings = h5py.check_string_dtype(item.dtype) is not None
            columns[name] = item.asstr()[()] if strings else item[()]
        frames = {n: f["frames"][n][()] for n in ("joints_3d_camera", "joints_2d")}
    rows = []
    for i in range(len(offsets) - 1):
        row = {n: v[i] for n, v in columns.items() if n not in ("offsets", "has_world")}
        for n, v in frames.items():
            row[n] = v[offsets[i]:offsets[i + 1]].astype(np.float64)
        rows.append(row)
    return rows


def rz(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def unplaced_world(row: dict) -> np.ndarray:
    """A view's joints back in its motion's source world: undo the camera, then the
    placement (X_rig = Rz(yaw) X + offset), one step at a time."""
    rotation = np.asarray(row["camera_R"], dtype=np.float64).reshape(3, 3)
    rig = np.einsum("ji,tkj->tki", rotation, row["joints_3d_camera"] - row["camera_t"])
    return np.einsum("ji,tkj->tki", rz(float(row["placement_yaw_rad"])),
                     rig - row["placement_offset_m"])


def quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """v rotated by unit quaternion q (w, x, y, z): v + 2 w (u x v) + 2 u x (u x v)."""
    w, u = q[0], np.broadcast_to(q[1:], v.shape)
    uv = np.cross(u, v)
    return v + 2 * w * uv + 2 * np.cross(u, uv)


def videopose3d_world_to_camera(x: np.ndarray, orientation, translation) -> np.ndarray:
    """VideoPose3D's world_to_camera: the inverse rotation of (X - t)."""
    q = np.asarray(orientation, dtype=np.float64)
    q_inverse = np.concatenate([q[:1], -q[1:]])
    return quat_rotate(q_inverse, x - np.asarray(translation, dtype=np.float64))


def videopose3d_project_to_2d(x: np.ndarray, intrinsic: np.ndarray) -> np.ndarray:
    """VideoPose3D's project_to_2d (common/camera.py) with its 9-vector camera: f, c, k, p
    in normalised screen units; x/z clamped to [-1, 1]; radial 1 + k1 r2 + k2 r4 + k3 r6,
    tangential p . (x, y); the result in the units of f and c."""
    f, c, k, p = intrinsic[:2], intrinsic[2:4], intrinsic[4:7], intrinsic[7:9]
    xx = np.clip(x[..., :2] / x[..., 2:], -1, 1)
    r2 = (xx ** 2).sum(-1, keepdims=True)
    radial = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3
    tan = (p * xx).sum(-1, keepdims=True)
    return f * (xx * (radial + tan) + p * r2) + c


def expected_names(rows: list[dict]) -> list[tuple[str, str]]:
    """(subject, action) of each clip by the documented rule: subject prefixed with its
    subset when there are several; the frame range appended when a sequence has several
    clips."""
    several = len({r["subset"] for r in rows}) > 1
    ranges: dict[tuple, set] = {}
    for r in rows:
        ranges.setdefault((r["subset"], r["subject"], r["sequence"]), set()).add(
            (r["placement_frame_start"], r["placement_frame_stop"]))
    names = []
    for r in rows:
        subject = f"{r['subset']}/{r['subject']}" if several else r["subject"]
        action = r["sequence"]
        if len(ranges[(r["subset"], r["subject"], r["sequence"])]) > 1:
            action += f" {r['placement_frame_start']}-{r['placement_frame_stop']}"
        names.append((subject, action))
    return names


def export(*args: str) -> int:
    return main(["export", *map(str, args)])


@pytest.fixture(params=["parquet_corpus", "hdf5_corpus"])
def corpus_folder(request) -> Path:
    """The session's corpus of each shard format."""
    return request.getfixturevalue(request.param)[0]


# ---------------------------------------------------------------- VideoPose3D layout


def test_videopose3d_export_equals_the_shards(corpus_folder, tmp_path):
    folder = corpus_folder
    assert export(folder, "--format", "videopose3d", "--output", tmp_path, "--name", "amass") == 0
    again = tmp_path.parent / f"{tmp_path.name}_again"  # the same export, the same bytes
    assert export(folder, "--format", "videopose3d", "--output", again, "--name", "amass") == 0
    for name in ("data_3d_amass.npz", "data_2d_amass_gt.npz", "cameras_amass.npz"):
        assert (again / name).read_bytes() == (tmp_path / name).read_bytes(), name
    load = lambda name, key: np.load(tmp_path / name, allow_pickle=True)[key].item()  # noqa: E731
    pos3d = load("data_3d_amass.npz", "positions_3d")
    pos2d = load("data_2d_amass_gt.npz", "positions_2d")
    meta = load("data_2d_amass_gt.npz", "metadata")
    cams = load("cameras_amass.npz", "cameras")
    rows = shard_clips(folder)
    views: dict[tuple[str, str], int] = {}
    for row, key in zip(rows, expected_names(rows), strict=True):
        subject, action = key
        view = views.setdefault(key, 0)
        views[key] += 1
        np.testing.assert_array_equal(pos2d[subject][action][view], row["joints_2d"])
        world = pos3d[subject][action]
        assert world.dtype == np.float32 and world.shape == row["joints_3d_camera"].shape
        np.testing.assert_allclose(world, unplaced_world(row), atol=2e-5)
        cam = cams[subject][action][view]
        assert cam["clip_id"] == row["clip_id"] and cam["name"] == row["camera_name"]
        assert (cam["res_w"], cam["res_h"]) == (row["camera_width"], row["camera_height"])
        # the camera frame back from the world, both ways a consumer may take
        np.testing.assert_allclose(world @ cam["R"].T + cam["t"], row["joints_3d_camera"],
                                   atol=5e-5)
        np.testing.assert_allclose(
            videopose3d_world_to_camera(world, cam["orientation"], cam["translation"]),
            row["joints_3d_camera"], atol=1e-4)
        # the normalised intrinsic, by its definition (f / w * 2, c / w * 2 - [1, h / w],
        # k, p) and in use: VideoPose3D's projection of the camera-frame joints gives
        # the pixels normalised as X / w * 2 - [1, h / w] (float32: 1e-4 is 0.05 px)
        w, h = float(row["camera_width"]), float(row["camera_height"])
        f = np.array([row["camera_fx"], row["camera_fy"]])
        c = np.array([row["camera_cx"], row["camera_cy"]])
        assert cam["intrinsic"].shape == (9,)
        np.testing.assert_allclose(cam["intrinsic"], np.concatenate(
            [f / w * 2, [c[0] / w * 2 - 1, c[1] / w * 2 - h / w], row["camera_k"],
             row["camera_p"]]), rtol=1e-6, atol=1e-7)
        assert row["camera_distortion_model"] == "h36m"  # VideoPose3D's lens model
        normalised = (row["joints_2d"] - [w / 2, h / 2]) / (w / 2)
        np.testing.assert_allclose(
            videopose3d_project_to_2d(row["joints_3d_camera"], cam["intrinsic"].astype(
                np.float64)), normalised, atol=1e-4)
    assert {(s, a) for s in pos2d for a in pos2d[s]} == set(views)
    assert sum(len(v) for s in pos2d for v in pos2d[s].values()) == len(rows)
    assert set(pos3d) == set(pos2d) == set(cams)
    assert meta["layout_name"] == "h36m" and meta["num_joints"] == 17
    assert meta["keypoints_symmetry"] == [H36M_LEFT, H36M_RIGHT]
    rates = {float(r["fps"]) for r in rows}   # one rate: a number, as VideoPose3D's
    assert len(rates) == 1 and isinstance(meta["fps"], float) and {meta["fps"]} == rates
    splits = load("cameras_amass.npz", "splits")
    assert {s: sorted(v) for s, v in splits.items()} == {
        split: sorted({n[0] for r, n in zip(rows, expected_names(rows), strict=True)
                       if r["split"] == split}) for split in {r["split"] for r in rows}}
    # our own reader (restricted unpickler) reads the export back
    ours = load_positions_3d(tmp_path / "data_3d_amass.npz")
    for subject in pos3d:
        for action in pos3d[subject]:
            np.testing.assert_array_equal(ours[subject][action], pos3d[subject][action])
    assert read_npz_object(tmp_path / "cameras_amass.npz", "cameras").keys() == cams.keys()
    index = json.loads((tmp_path / "export.json").read_text())
    assert [f["path"] for f in index["files"]] == [
        "data_3d_amass.npz", "data_2d_amass_gt.npz", "cameras_amass.npz", "README.md"]
    assert index["clips"] == len(rows)


def fake_h36m(root: Path) -> Path:
    """A prepared ``data_3d_h36m.npz`` (32 joints, world metres) of S1 and S9, 30 frames."""
    rng = np.random.default_rng(3)
    positions = {}
    for subject in ("S1", "S9"):
        body = rng.normal(0, 0.15, (32, 3)) + [0.0, 0.3, 0.0]
        body[:, 2] = np.linspace(0.1, 1.7, 32)
        walk = np.linspace(0, 0.3, 30)[:, None, None] * [1.0, 0.0, 0.0]
        positions[subject] = {"Walking 1": (body + walk).astype(np.float32)}
    path = root / "data_3d_h36m.npz"
    np.savez(path, positions_3d=np.array(positions, dtype=object))
    return path


def test_human36m_round_trip_gives_the_prepared_files_back(tmp_path):
    source = fake_h36m(tmp_path)
    write_h36m_corpus(source, tmp_path / "corpus", fmt="hdf5")
    out = tmp_path / "export"
    assert export(tmp_path / "corpus", "--format", "videopose3d", "--output", out,
                  "--name", "h36m") == 0
    original = load_positions_3d(source)
    back = load_positions_3d(out / "data_3d_h36m.npz")     # the restricted unpickler
    assert sorted(back) == ["S1", "S9"] and list(back["S1"]) == ["Walking 1"]
    for subject in back:
        np.testing.assert_allclose(back[subject]["Walking 1"], original[subject]["Walking 1"],
                                   atol=1e-5)
    views = load_positions_2d(out / "data_2d_h36m_gt.npz")   # 4 cameras, h36m layout
    clips = h36m_clips(back, views)
    rows = shard_clips(tmp_path / "corpus")
    assert [c.clip_id for c in clips] == [r["clip_id"] for r in rows]
    for clip, row in zip(clips, rows, strict=True):
        np.testing.assert_array_equal(clip.joints_2d, row["joints_2d"])
        np.testing.assert_allclose(clip.joints_3d_camera, row["joints_3d_camera"], atol=1e-4)
    cam = np.load(out / "cameras_h36m.npz", allow_pickle=True)["cameras"].item()["S1"]
    np.testing.assert_allclose(cam["Walking 1"][0]["orientation"], S1_CAM0_ORIENTATION,
                               atol=1e-6)
    np.testing.assert_allclose(cam["Walking 1"][0]["translation"] * 1000, S1_CAM0_CENTRE_MM,
                               atol=1e-2)
    assert np.load(out / "data_2d_h36m_gt.npz", allow_pickle=True)["metadata"].item()[
        "keypoints_symmetry"] == [H36M_LEFT, H36M_RIGHT]
    # the 17 kept joints of the 32 are what the corpus holds
    np.testing.assert_allclose(back["S9"]["Walking 1"],
                               np.load(source, allow_pickle=True)["positions_3d"].item()[
                                   "S9"]["Walking 1"][:, KEPT_JOINTS], atol=1e-5)
    # --h36m32: the 32-joint layout those loaders index
    assert export(tmp_path / "corpus", "--format", "videopose3d", "--output", tmp_path / "e32",
                  "--name", "h36m", "--h36m32") == 0
    full = np.load(tmp_path / "e32" / "data_3d_h36m.npz", allow_pickle=True)[
        "positions_3d"].item()
    raw = np.load(source, allow_pickle=True)["positions_3d"].item()
    for subject in raw:
        got = full[subject]["Walking 1"]
        assert got.shape == (30, 32, 3)
        np.testing.assert_allclose(got[:, AUTHORS_17_OF_32],
                                   raw[subject]["Walking 1"][:, AUTHORS_17_OF_32], atol=1e-5)
        assert np.isnan(np.delete(got, KEPT_JOINTS, axis=1)).all()
    np.testing.assert_array_equal(load_positions_3d(tmp_path / "e32" / "data_3d_h36m.npz")[
        "S1"]["Walking 1"], back["S1"]["Walking 1"])


# ---------------------------------------------------------------- plain NumPy


def h36m_projection(points: np.ndarray, f, c, k, p, model: str) -> np.ndarray:
    """The README's projection: pixels (..., 2) of camera-frame points (..., 3)."""
    x, y = points[..., 0] / points[..., 2], points[..., 1] / points[..., 2]
    r2 = x * x + y * y
    radial = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3
    if model == "h36m":
        tan = p[0] * x + p[1] * y
        xd, yd = x * (radial + tan) + p[0] * r2, y * (radial + tan) + p[1] * r2
    else:
        xd = x * radial + 2 * p[0] * x * y + p[1] * (r2 + 2 * x * x)
        yd = y * radial + p[0] * (r2 + 2 * y * y) + 2 * p[1] * x * y
    return np.stack([f[0] * xd + c[0], f[1] * yd + c[1]], -1)


def test_npz_export_equals_the_shards(corpus_folder, tmp_path):
    folder = corpus_folder
    assert export(folder, "--format", "npz", "--output", tmp_path) == 0
    rows = shard_clips(folder)
    splits = list(dict.fromkeys(r["split"] for r in rows))
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == sorted(f"{s}.npz" for s in splits)
    for split in splits:
        mine = [r for r in rows if r["split"] == split]
        d = np.load(tmp_path / f"{split}.npz")            # allow_pickle=False: no objects
        o = d["clip_offsets"]
        assert len(o) == len(mine) + 1 and o[-1] == len(d["joints_2d"])
        assert list(d["clip_id"]) == [r["clip_id"] for r in mine]
        assert list(d["joint_names"])[:2] == ["pelvis", "right_hip"]
        assert list(d["flip_left"]) == H36M_LEFT and list(d["flip_right"]) == H36M_RIGHT
        for i, r in enumerate(mine):
            np.testing.assert_array_equal(d["joints_2d"][o[i]:o[i + 1]], r["joints_2d"])
            np.testing.assert_array_equal(d["joints_3d_camera"][o[i]:o[i + 1]],
                                          r["joints_3d_camera"])
            assert tuple(d["image_size"][i]) == (r["camera_width"], r["camera_height"])
            np.testing.assert_array_equal(d["R"][i].reshape(-1), r["camera_R"])
            np.testing.assert_array_equal(d["t"][i], r["camera_t"])
            assert d["placement_yaw_rad"][i] == r["placement_yaw_rad"]
            # the cameras as written reproject the 3D onto the 2D (the README's formula)
            K = d["intrinsics"][i]
            pixels = h36m_projection(d["joints_3d_camera"][o[i]:o[i + 1]].astype(np.float64),
                                     (K[0, 0], K[1, 1]), (K[0, 2], K[1, 2]), d["radial"][i],
                                     d["tangential"][i], str(d["distortion_model"][i]))
            np.testing.assert_allclose(pixels, r["joints_2d"], atol=0.05)
    assert "joints_3d_camera" in (tmp_path / "README.md").read_text()


def test_one_split_and_overwrite_replace_only_the_earlier_export(parquet_corpus, tmp_path,
                                                                capsys):
    folder = parquet_corpus[0]
    out = tmp_path / "out"
    assert export(folder, "--format", "npz", "--output", out) == 0
    (out / "notes.txt").write_text("mine")
    before = (out / "train.npz").read_bytes()
    capsys.readouterr()
    assert export(folder, "--format", "npz", "--output", out, "--split", "val") == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(out) in err and "--overwrite" in err
    assert (out / "train.npz").read_bytes() == before
    assert export(folder, "--format", "npz", "--output", out, "--split", "val",
                  "--overwrite") == 0
    assert sorted(p.name for p in out.iterdir()) == ["README.md", "export.json", "notes.txt",
                                                    "val.npz"]
    d = np.load(out / "val.npz")
    assert set(d["clip_id"]) == {r["clip_id"] for r in shard_clips(folder) if r["split"] == "val"}


def test_a_bad_corpus_is_one_line_and_exit_2(parquet_corpus, tmp_path, capsys):
    assert export(tmp_path / "nothing", "--format", "npz", "--output", tmp_path / "o") == 2
    assert "manifest.json" in capsys.readouterr().err
    damaged = tmp_path / "damaged"
    shutil.copytree(parquet_corpus[0], damaged)
    shard = sorted(damaged.glob("shard-*.parquet"))[0]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    assert export(damaged, "--format", "videopose3d", "--output", tmp_path / "o") == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(shard) in err[0] and "sha256" in err[0]
    assert not (tmp_path / "o").exists()
    assert export(parquet_corpus[0], "--format", "npz", "--output", parquet_corpus[0]) == 2
    assert "inside it" in capsys.readouterr().err


def test_views_that_disagree_on_the_motion_or_collide_on_names_are_refused(parquet_corpus):
    from mocap_pipeline.errors import ConfigError
    from mocap_pipeline.export import group_takes, read_corpus, take_world

    arrays = read_corpus(parquet_corpus[0], "train")
    take = next(t for t in group_takes(arrays) if len(t.views) > 1)
    take_world(arrays, take)
    arrays.columns["placement_yaw_rad"][take.views[1]] += 0.01
    with pytest.raises(ConfigError, match="disagree on its world joints"):
        take_world(arrays, take)
    arrays.columns["relpath"][take.views[1]] = "elsewhere.npz"   # same names, other input
    with pytest.raises(ConfigError, match="would both be exported as"):
        group_takes(arrays)
