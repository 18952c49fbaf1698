"""MPI-INF-3DHP test-set files (MATLAB v7.3 = HDF5) -> valid-frame clips -> corpus."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from mocap_pipeline.cli import main
from mocap_pipeline.errors import BadInput
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from mocap_pipeline.shards import validate_corpus
from mocap_pipeline.sources.mpi_inf_3dhp import clips_of_test_set, read_test_sequence, valid_runs
from tests.helpers import standing_body_mm


def write_sequence(path, frames=40, matlab_order=True, invalid=(10, 13), seed=0):
    """annot_data.mat as MATLAB v7.3 writes it: (T, 1, 17, 3) stored transposed."""
    rng = np.random.default_rng(seed)
    j3d = standing_body_mm(rng, frames)[:, None] + [0, 0, 4000]   # mm, in front
    j2d = rng.uniform(100, 900, (frames, 1, 17, 2))
    valid = np.ones((frames, 1))
    valid[slice(*invalid)] = 0
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as f:
        for name, a in (("annot3", j3d), ("annot2", j2d), ("univ_annot3", j3d * 0.9),
                        ("valid_frame", valid)):
            f.create_dataset(name, data=a.T if matlab_order else a)
    return j3d[:, 0] / 1000, j2d[:, 0], valid[:, 0] > 0


@pytest.mark.parametrize("matlab_order", [True, False])
def test_axes_found_in_either_order(tmp_path, matlab_order):
    j3d, j2d, valid = write_sequence(tmp_path / "TS1" / "annot_data.mat", matlab_order=matlab_order)
    seq = read_test_sequence(tmp_path / "TS1" / "annot_data.mat")
    np.testing.assert_allclose(seq["joints_3d_camera_m"], j3d)
    np.testing.assert_allclose(seq["joints_2d_px"], j2d)
    assert (seq["valid"] == valid).all()


def test_invalid_frames_split_clips_and_cameras_follow_the_sequence(tmp_path):
    write_sequence(tmp_path / "TS1" / "annot_data.mat", invalid=(10, 13))
    write_sequence(tmp_path / "TS5" / "annot_data.mat", invalid=(0, 2), seed=1)
    clips = clips_of_test_set(tmp_path)
    spans = [(c.subject, c.placement["frame_start"], c.placement["frame_stop"]) for c in clips]
    assert spans == [("TS1", 0, 10), ("TS1", 13, 40), ("TS5", 2, 40)]
    assert clips[0].camera["width"] == 2048 and clips[-1].camera["width"] == 1920
    assert valid_runs(np.array([1, 1, 0, 1, 0, 0, 1, 1, 1], bool), min_frames=2) == [(0, 2),
                                                                                    (6, 9)]


def test_corpus_from_the_test_set(tmp_path):
    write_sequence(tmp_path / "ts" / "TS2" / "annot_data.mat")
    out = tmp_path / "corpus"
    assert main(["3dhp-test", "--root", str(tmp_path / "ts"), "--output", str(out)]) == 0
    assert validate_corpus(out) == []
    ds = PoseWindows(Corpus(out, "test"), WindowSpec(9, 1, (1,)), train=False)
    assert len(ds) == 37 and ds[0]["pose_3d"].shape == (9, 17, 3)


def test_a_sequence_without_a_valid_frame_is_a_skipped_input(tmp_path, capsys):
    """Every input is accounted for: TS3 (no valid frame) gets a skipped record naming it
    and why; the corpus of the others is valid, and reading it skips nothing else."""
    write_sequence(tmp_path / "ts" / "TS2" / "annot_data.mat")
    write_sequence(tmp_path / "ts" / "TS3" / "annot_data.mat", invalid=(0, 40), seed=2)
    out = tmp_path / "corpus"
    assert main(["3dhp-test", "--root", str(tmp_path / "ts"), "--output", str(out)]) == 0
    assert validate_corpus(out) == []
    records = {r["relpath"]: r for r in json.loads((out / "manifest.json").read_text())
               ["inputs"]}
    assert sorted(records) == ["TS2/annot_data.mat", "TS3/annot_data.mat"]
    assert records["TS2/annot_data.mat"]["status"] == "ok"
    skipped = records["TS3/annot_data.mat"]
    assert (skipped["status"], skipped["clips"], skipped["source_frames"]) == ("skipped", 0, 40)
    assert skipped["reason"] == "no clip of its 40 frames: its valid_frame marks no frame valid"
    assert "skipped TS3/annot_data.mat: no clip of its 40 frames" in capsys.readouterr().err
    assert len(PoseWindows(Corpus(out, "test"), WindowSpec(9, 1, (1,)), train=False)) == 37


def test_missing_files_and_keys_are_named(tmp_path):
    with pytest.raises(BadInput, match="no TS1..TS6/annot_data.mat"):
        clips_of_test_set(tmp_path)
    p = tmp_path / "TS3" / "annot_data.mat"
    p.parent.mkdir()
    with h5py.File(p, "w") as f:
        f.create_dataset("annot3", data=np.zeros((3, 17, 1, 5)))
    with pytest.raises(BadInput, match="missing annot2, valid_frame"):
        read_test_sequence(p)


@pytest.mark.parametrize("matlab_order", [True, False])
def test_seventeen_frames_are_not_taken_for_joints(tmp_path, matlab_order):
    j3d, _, _ = write_sequence(tmp_path / "TS1" / "annot_data.mat", frames=17,
                               matlab_order=matlab_order, invalid=(0, 0))
    seq = read_test_sequence(tmp_path / "TS1" / "annot_data.mat")
    np.testing.assert_allclose(seq["joints_3d_camera_m"], j3d)
