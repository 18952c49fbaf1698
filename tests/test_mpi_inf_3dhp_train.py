"""MPI-INF-3DHP training set (annot.mat, MATLAB v5, + camera.calibration) -> 25 Hz corpus;
the test corpus's per-sequence rates and 3D choice; the training cameras of the rig."""

from __future__ import annotations

import json
import sys

import h5py
import numpy as np
import pytest
from scipy.io import savemat

from mocap_pipeline.cli import main
from mocap_pipeline.config import load_config
from mocap_pipeline.convert import load_pipeline_rig
from mocap_pipeline.errors import BadInput
from mocap_pipeline.regressors import load_joint_set
from mocap_pipeline.shards import read_shard, validate_corpus
from mocap_pipeline.sources.mpi_inf_3dhp import (
    SEQUENCE_INFO,
    parse_cameras,
    read_annot_mat,
    require_scipy,
    resampled_runs,
    training_rig,
)
from tests.helpers import standing_body_mm
from tests.test_mpi_inf_3dhp import write_sequence

# The 28 joints of annot.mat as the dataset's util/mpii_get_joint_set.m lists them ('all').
PUBLISHED_28 = [
    "spine3", "spine4", "spine2", "spine", "pelvis", "neck", "head", "head_top",
    "left_clavicle", "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_clavicle", "right_shoulder", "right_elbow", "right_wrist", "right_hand",
    "left_hip", "left_knee", "left_ankle", "left_foot", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_foot", "right_toe"]
NAMES_17 = list(load_joint_set("mpi_inf_3dhp17").names)


def focal(camera: int) -> float:
    return 1400.0 + 10.0 * camera


def write_calibration(path, cameras=range(14)):
    """camera.calibration in the published text format (Skeletool V1.0, 7 lines a camera);
    camera c: focal 1400 + 10 c px, turned 25 c degrees about the vertical, 4 m away."""
    lines = ["Skeletool Camera Calibration File V1.0"]
    for c in cameras:
        a = np.radians(25.0 * c)
        rot = np.array([[np.cos(a), 0, np.sin(a)], [0, -1, 0], [np.sin(a), 0, -np.cos(a)]])
        ext = np.eye(4)
        ext[:3, :3], ext[:3, 3] = rot, [0.0, 1000.0, 4000.0]
        f = focal(c)
        lines += [f"name          {c}", "  sensor      10 10", "  size        2048 2048",
                  "  animated    0",
                  f"  intrinsic   {f} 0 1024 0 0 {f} 1024 0 0 0 1 0 0 0 0 1",
                  "  extrinsic   " + " ".join(f"{v:.7f}" for v in ext.reshape(-1)),
                  "  radial      0"]
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


def camera_data(rows, camera, seed):
    """(rows, 28, 3) camera-frame mm in front of camera `camera`, and its pinhole 2D."""
    rng = np.random.default_rng(seed * 100 + camera)
    j3d = rng.normal(0, 300, (rows, 28, 3)) + [0, 0, 4000]
    # the 17 joints a corpus keeps: a body (validate checks that bones have human lengths)
    j3d[:, [PUBLISHED_28.index(name) for name in NAMES_17]] = \
        standing_body_mm(rng, rows) + [0, 0, 4000]
    j2d = j3d[..., :2] / j3d[..., 2:] * focal(camera) + 1024
    return j3d, j2d


def write_annot(path, rows, cameras=(8, 0, 2), seed=0, column_cells=True, transposed=()):
    """annot.mat as the release has it (MATLAB v5): per-camera cell arrays of (rows, 56) /
    (rows, 84) matrices (x1 y1 x2 y2 ...), `cameras` 0-based, `frames` 0-based; cameras in
    `transposed` get their matrices stored (56, rows) as a re-saved file may. Returns
    {camera: (j3d mm, j2d px)}."""
    shape = (len(cameras), 1) if column_cells else (1, len(cameras))
    cells = {k: np.empty(shape, dtype=object) for k in ("annot2", "annot3", "univ_annot3")}
    raw = {}
    for i, c in enumerate(cameras):
        j3d, j2d = camera_data(rows, c, seed)
        raw[c] = (j3d, j2d)
        flat2, flat3 = j2d.reshape(rows, 56), j3d.reshape(rows, 84)
        where = np.unravel_index(i, shape)
        cells["annot2"][where] = flat2.T if c in transposed else flat2
        cells["annot3"][where] = flat3
        cells["univ_annot3"][where] = flat3 * 0.9
    path.parent.mkdir(parents=True, exist_ok=True)
    savemat(path, {**cells, "cameras": np.array([cameras], dtype=np.int32),
                   "frames": np.arange(rows, dtype=np.float64)[:, None]})
    return raw


def test_reader_joints_cameras_valid_frames(tmp_path):
    path = tmp_path / "annot.mat"
    raw = write_annot(path, rows=12, cameras=(8, 0, 2))
    tracks = read_annot_mat(path, [0, 8], video_frames=10)
    assert [t.camera for t in tracks] == [0, 8]
    for track in tracks:
        j3d, j2d = raw[track.camera]
        for name in NAMES_17:  # by name: the 1-based published indices, taken from 0
            out, src = NAMES_17.index(name), PUBLISHED_28.index(name)
            np.testing.assert_allclose(track.joints_3d[:10, out], j3d[:10, src] / 1000)
            np.testing.assert_allclose(track.joints_2d[:10, out], j2d[:10, src])
        # rows 10 and 11 have annotations but no video frame: invalid, and off the clock
        assert track.valid.tolist() == [True] * 10 and track.joints_3d.shape == (10, 17, 3)
    univ = read_annot_mat(path, [2], annot3="univ_annot3")[0]
    np.testing.assert_allclose(univ.joints_3d[:, NAMES_17.index("pelvis")],
                               raw[2][0][:, PUBLISHED_28.index("pelvis")] * 0.9 / 1000)


@pytest.mark.parametrize("column_cells", [True, False])
def test_reader_row_cells_and_transposed_matrices(tmp_path, column_cells):
    path = tmp_path / "annot.mat"
    raw = write_annot(path, rows=9, cameras=(0, 1), column_cells=column_cells, transposed=(1,))
    track = read_annot_mat(path, [1])[0]
    np.testing.assert_allclose(track.joints_2d[:, NAMES_17.index("head_top")],
                               raw[1][1][:, PUBLISHED_28.index("head_top")])


def test_invalid_rows_behind_camera_or_not_finite(tmp_path):
    path = tmp_path / "annot.mat"
    rows = 8
    j3d, j2d = camera_data(rows, 0, 0)
    j3d[3, PUBLISHED_28.index("left_ankle"), 2] = -50.0      # a kept joint behind the camera
    j2d[5, PUBLISHED_28.index("neck"), 0] = np.nan           # a kept joint not annotated
    j3d[6, PUBLISHED_28.index("left_toe"), 2] = -50.0        # a joint that is not kept
    cell = np.empty((1, 1), dtype=object)
    cells = {k: cell.copy() for k in ("annot2", "annot3")}
    cells["annot2"][0, 0], cells["annot3"][0, 0] = j2d.reshape(rows, 56), j3d.reshape(rows, 84)
    savemat(path, {**cells, "cameras": np.array([[0]]), "frames": np.arange(rows)[:, None]})
    valid = read_annot_mat(path, [0])[0].valid
    assert np.flatnonzero(~valid).tolist() == [3, 5]


def test_resampled_runs_follow_the_recording_clock():
    valid = np.ones(20, bool)
    valid[[7, 8, 15]] = False                       # runs [0, 7), [9, 15), [16, 20)
    runs = resampled_runs(valid, 50.0, 25.0)
    expected = []                                   # oracle: even source frames, run by run
    for a, b in ((0, 7), (9, 15), (16, 20)):
        evens = [f for f in range(a, b) if f % 2 == 0]
        expected.append((evens[0] // 2, a, b, evens))
    assert [(k0, a, b, pos.tolist()) for k0, a, b, pos in runs] == expected
    assert [len(p) for *_, p in resampled_runs(valid, 25.0, 25.0, min_frames=5)] == [7, 6]
    for k0, a, b, pos in resampled_runs(valid, 25.0, 20.0):  # 1.25 source frames a step
        assert np.allclose(pos, np.arange(k0, k0 + len(pos)) * 1.25)
        assert a <= pos.min() and pos.max() <= b - 1


def write_training_root(root, monkeypatch):
    """S1/Seq1 (25 Hz, 12 rows, F set to 10), S1/Seq2 (50 Hz, 14 rows), S2/Seq1 with a
    broken annot.mat, S2/Seq2 without its camera.calibration."""
    monkeypatch.setitem(SEQUENCE_INFO, ("S1", "Seq1"), (10, 25.0))
    raw = {}
    for seq, rows in (("Seq1", 12), ("Seq2", 14)):
        raw[seq] = write_annot(root / "S1" / seq / "annot.mat", rows, cameras=(8, 0, 2),
                               seed=len(seq) + rows)
        write_calibration(root / "S1" / seq / "camera.calibration")
    (root / "S2" / "Seq1").mkdir(parents=True)
    (root / "S2" / "Seq1" / "annot.mat").write_bytes(b"MATLAB 5.0 MAT-file, truncated")
    write_calibration(root / "S2" / "Seq1" / "camera.calibration")
    write_annot(root / "S2" / "Seq2" / "annot.mat", 4, cameras=(0, 8))
    return raw


def test_training_corpus_end_to_end(tmp_path, monkeypatch, capsys):
    root, out = tmp_path / "mpi_inf_3dhp", tmp_path / "corpus"
    raw = write_training_root(root, monkeypatch)
    assert main(["3dhp-train", "--root", str(root), "--output", str(out),
                 "--cameras", "0,8"]) == 0
    assert validate_corpus(out) == []
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["cameras"] == [0, 8] and manifest["config"]["fps"] == 25.0
    status = {i["relpath"]: (i["status"], i["reason"] or "") for i in manifest["inputs"]}
    assert status["S1/Seq1/annot.mat"][0] == status["S1/Seq2/annot.mat"][0] == "ok"
    assert "MATLAB" in status["S2/Seq1/annot.mat"][1]
    assert "camera.calibration: missing" in status["S2/Seq2/annot.mat"][1]
    assert "skipped S2/Seq2/annot.mat" in capsys.readouterr().err
    clips = {c.clip_id: c for c in read_shard(out / "shard-00000.parquet")[0]}
    assert sorted(clips) == ["S1/Seq1/camera0#0-10", "S1/Seq1/camera8#0-10",
                             "S1/Seq2/camera0#0-7", "S1/Seq2/camera8#0-7"]
    head = NAMES_17.index("head")
    for cid, clip in clips.items():
        seq, cam = cid.split("/")[1], int(cid.split("camera")[1].split("#")[0])
        assert clip.fps == 25.0 and clip.camera["fx"] == focal(cam)
        j3d, j2d = raw[seq][cam]
        step = 2 if seq == "Seq2" else 1      # 50 Hz -> 25 Hz: every other frame
        src = np.arange(clip.num_frames) * step
        np.testing.assert_allclose(clip.joints_3d_camera[:, head],
                                   j3d[src, PUBLISHED_28.index("head")] / 1000, rtol=1e-6)
        # the 2D stays paired with its camera: a plain pinhole projection of the 3D
        pinhole = clip.joints_3d_camera[..., :2] / clip.joints_3d_camera[..., 2:] * focal(cam)
        np.testing.assert_allclose(clip.joints_2d, pinhole + 1024, atol=1e-2)


def test_training_errors_are_one_line_exit_2(tmp_path, monkeypatch, capsys):
    assert main(["3dhp-train", "--root", str(tmp_path), "--output", str(tmp_path / "o")]) == 2
    assert "no S1..S8/Seq1..Seq2/annot.mat" in capsys.readouterr().err
    with pytest.raises(BadInput, match="--cameras"):
        parse_cameras("0,eight")
    path = tmp_path / "annot.mat"
    write_annot(path, 5, cameras=(0, 8))
    with pytest.raises(BadInput, match=r"no annotations for camera\(s\) \[5\]"):
        read_annot_mat(path, [5])
    savemat(path, {"annot2": np.zeros((5, 56)), "annot3": np.zeros((5, 84)),
                   "cameras": np.array([[0]]), "frames": np.arange(5)[:, None]})
    with pytest.raises(BadInput, match="annot2: expected a cell array"):
        read_annot_mat(path, [0])
    with pytest.raises(BadInput, match="missing univ_annot3"):
        read_annot_mat(path, [0], annot3="univ_annot3")
    with h5py.File(tmp_path / "v73.mat", "w", userblock_size=512) as f:
        f.create_dataset("annot2", data=np.zeros(3))
    with open(tmp_path / "v73.mat", "r+b") as f:  # MATLAB's 128-byte text header
        f.write(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(124) + b"\x00\x02IM")
    with pytest.raises(BadInput, match="v7.3"):
        read_annot_mat(tmp_path / "v73.mat", [0])
    monkeypatch.setitem(sys.modules, "scipy.io", None)   # scipy not installed
    with pytest.raises(BadInput, match=r'pip install "mocap-pipeline\[3dhp\]"'):
        require_scipy()


def test_training_rig_keeps_the_training_cameras(tmp_path, monkeypatch):
    calibration = tmp_path / "camera.calibration"
    write_calibration(calibration)
    assert training_rig(calibration).names == ["0", "1", "2", "4", "5", "6", "7", "8"]
    assert len(training_rig(calibration, cameras=None).names) == 14
    for var in ("AMASS_ROOT", "BODY_MODELS", "CORPUS_OUT"):
        monkeypatch.setenv(var, str(tmp_path / var.lower()))
    monkeypatch.setenv("MPI_INF_3DHP_CALIBRATION", str(calibration))
    cfg = load_config("pipelines/amass_3dhp.yaml")
    assert cfg.fps == 25.0 and load_pipeline_rig(cfg.rig).names == training_rig(
        calibration).names


def test_test_corpus_rates_and_3d_choice(tmp_path):
    j3d, _, _ = write_sequence(tmp_path / "ts" / "TS1" / "annot_data.mat", frames=30)
    write_sequence(tmp_path / "ts" / "TS5" / "annot_data.mat", frames=30, seed=1)
    out = tmp_path / "corpus"
    assert main(["3dhp-test", "--root", str(tmp_path / "ts"), "--output", str(out),
                 "--annot3", "univ_annot3"]) == 0
    assert validate_corpus(out) == []
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["config"]["annot3"] == "univ_annot3" and manifest["config"]["fps"] == 25
    clips = read_shard(out / "shard-00000.parquet")[0]
    assert {c.subject: c.fps for c in clips} == {"TS1": 25.0, "TS5": 50.0}
    first = clips[0]  # TS1 frames 0..9, univ_annot3 = 0.9 annot3 in the written file
    np.testing.assert_allclose(first.joints_3d_camera, j3d[:10] * 0.9, rtol=1e-6)
    manifest["config"]["fps_by_relpath"] = {}          # every clip held to 25 Hz: TS5 fails
    (out / "manifest.json").write_text(json.dumps(manifest))
    assert any(": fps: " in p for p in validate_corpus(out))
