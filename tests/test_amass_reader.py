"""AMASS reader: every release quirk, every bad-input kind, and the walker's accounting."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap_pipeline.errors import BadInput
from mocap_pipeline.records import Motion, Skipped
from mocap_pipeline.sources.amass import (
    NotAMotion,
    iter_archive,
    read_motion,
    sequence_name,
)
from mocap_pipeline.sources.splits import SKIP, assign_split, load_split_table

T = 12


def smplh_arrays(t: int = T, **over) -> dict:
    rng = np.random.default_rng(0)
    d = {
        "poses": rng.normal(0, 0.2, (t, 156)),
        "trans": rng.normal(0, 0.5, (t, 3)),
        "betas": rng.normal(0, 1, 16),
        "dmpls": rng.normal(0, 0.1, (t, 8)),
        "mocap_framerate": np.array(120.0),
        "gender": np.array("male"),
    }
    d.update(over)
    return {k: v for k, v in d.items() if v is not None}


def smplx_arrays(t: int = T, packed: bool = True, split: bool = True, **over) -> dict:
    rng = np.random.default_rng(1)
    poses = rng.normal(0, 0.2, (t, 165))
    d = {"gender": np.array("neutral"), "surface_model_type": np.array("smplx"),
         "mocap_frame_rate": np.array(100.0), "mocap_time_length": np.array(t / 100.0),
         "trans": rng.normal(0, 0.5, (t, 3)), "betas": rng.normal(0, 1, 16),
         "num_betas": np.array(16)}
    if packed:
        d["poses"] = poses
    if split:
        d.update(root_orient=poses[:, :3], pose_body=poses[:, 3:66], pose_jaw=poses[:, 66:69],
                 pose_eye=poses[:, 69:75], pose_hand=poses[:, 75:])
    d.update(over)
    return {k: v for k, v in d.items() if v is not None}


def write(root: Path, rel: str, arrays: dict) -> Path:
    p = root / rel
    p.parent.mkdir(parents=True, exist_ok=True)
    np.savez(p, **arrays)
    return p


# (relative path, arrays or raw bytes, expected: ("ok", model_type, gender, fps) or
#  ("skip", substring of the reason))
GOOD = [
    ("ACCAD/Female1General_c3d/A1 - Stand_poses.npz", smplh_arrays(gender=np.array("female")),
     ("ok", "smplh", "female", 120.0)),
    ("CMU/01/01_01_poses.npz", smplh_arrays(gender=np.array(b"female")),
     ("ok", "smplh", "female", 120.0)),
    ("CMU/01/01_02_poses.npz", smplh_arrays(mocap_framerate=np.array(120.00004577636719)),
     ("ok", "smplh", "male", 120.00004577636719)),
    ("GRAB/s1/apple_poses.npz", smplh_arrays(dmpls=None), ("ok", "smplh", "male", 120.0)),
    ("SFU/0005/walk_poses.npz",
     smplh_arrays(marker_data=np.zeros((T, 5, 3)), marker_labels=np.array(["a"] * 5),
                  vids=np.arange(5)), ("ok", "smplh", "male", 120.0)),
    ("BMLrub/rub001/0001_stageii.npz", smplx_arrays(), ("ok", "smplx", "neutral", 100.0)),
    ("HDM05/bk/01_stageii.npz", smplx_arrays(packed=False), ("ok", "smplx", "neutral", 100.0)),
    ("HDM05/bk/02_stageii.npz", smplx_arrays(split=False, gender=np.array(b"male")),
     ("ok", "smplx", "male", 100.0)),
    # the case of the stored text does not matter
    ("CMU/01/01_03_poses.npz", smplh_arrays(gender=np.array("Female")),
     ("ok", "smplh", "female", 120.0)),
    ("CMU/01/01_04_poses.npz", smplh_arrays(gender=np.array(b"MALE")),
     ("ok", "smplh", "male", 120.0)),
    ("HDM05/bk/03_stageii.npz", smplx_arrays(gender=np.array(" Neutral\n")),
     ("ok", "smplx", "neutral", 100.0)),
]

BAD = [
    ("CMU/01/shape.npz", {"betas": np.zeros(16), "gender": np.array("male")}, "shape-only"),
    ("HDM05/bk/bk_stagei.npz", {"betas": np.zeros(16), "gender": np.array("male"),
                                "surface_model_type": np.array("smplx")}, "shape-only"),
    ("CMU/02/not_zip_poses.npz", b"this is not a zip file", "not a readable"),
    ("CMU/02/missing_trans_poses.npz", smplh_arrays(trans=None), "'trans'"),
    ("CMU/02/missing_gender_poses.npz", smplh_arrays(gender=None), "'gender'"),
    ("CMU/02/missing_fps_poses.npz", smplh_arrays(mocap_framerate=None), "frame rate"),
    ("CMU/02/no_poses_poses.npz", {"trans": np.zeros((T, 3))}, "'poses'"),
    ("CMU/02/wide_poses.npz", smplh_arrays(poses=np.zeros((T, 150))), "150 values"),
    ("CMU/02/flat_poses.npz", smplh_arrays(poses=np.zeros(156)), "shape"),
    ("CMU/02/trans_shape_poses.npz", smplh_arrays(trans=np.zeros((T, 2))), "'trans' has shape"),
    ("CMU/02/trans_len_poses.npz", smplh_arrays(trans=np.zeros((T + 1, 3))), "'trans' has shape"),
    ("CMU/02/dmpl_len_poses.npz", smplh_arrays(dmpls=np.zeros((T - 1, 8))), "'dmpls' has shape"),
    ("CMU/02/nan_poses.npz", smplh_arrays(poses=np.full((T, 156), np.nan)), "NaN"),
    ("CMU/02/inf_trans_poses.npz", smplh_arrays(trans=np.full((T, 3), np.inf)), "NaN/inf"),
    ("CMU/02/zero_frames_poses.npz", smplh_arrays(t=0, dmpls=np.zeros((0, 8))), "zero frames"),
    ("CMU/02/one_frame_poses.npz", smplh_arrays(t=1, dmpls=np.zeros((1, 8))), "only 1 frame"),
    ("CMU/02/fps_zero_poses.npz", smplh_arrays(mocap_framerate=np.array(0.0)), "outside"),
    ("CMU/02/fps_huge_poses.npz", smplh_arrays(mocap_framerate=np.array(1e6)), "outside"),
    ("CMU/02/fps_nan_poses.npz", smplh_arrays(mocap_framerate=np.array(np.nan)), "outside"),
    ("CMU/02/gender_poses.npz", smplh_arrays(gender=np.array("robot")), "'gender' is 'robot'"),
    ("CMU/02/betas_2d_poses.npz", smplh_arrays(betas=np.zeros((3, 16))), "'betas' has shape"),
    ("CMU/02/betas_text_poses.npz", smplh_arrays(betas=np.array(["a", "b"])), "not numeric"),
    ("CMU/02/object_poses.npz", smplh_arrays(poses=np.array([{}, None], dtype=object)),
     "pickled"),
    ("HDM05/bk/type_stageii.npz", smplx_arrays(surface_model_type=np.array("smplh")),
     "surface_model_type"),
    ("HDM05/bk/split_missing_stageii.npz", smplx_arrays(packed=False, pose_jaw=None),
     "'pose_jaw'"),
]


def truncated_bytes() -> bytes:
    import io

    buf = io.BytesIO()
    np.savez(buf, **smplh_arrays())
    raw = buf.getvalue()
    return raw[: len(raw) // 2]


BAD.append(("CMU/02/truncated_poses.npz", truncated_bytes(), "npz"))


def make_archive(root: Path) -> None:
    for rel, content, _ in GOOD + BAD:
        if isinstance(content, bytes):
            p = root / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(content)
        else:
            write(root, rel, content)


@pytest.mark.parametrize("rel,arrays,expect", GOOD, ids=[g[0] for g in GOOD])
def test_good_files(tmp_path, rel, arrays, expect):
    write(tmp_path, rel, arrays)
    m = read_motion(tmp_path / rel, root=tmp_path)
    _, model_type, gender, fps = expect
    assert (m.model_type, m.gender, m.fps) == (model_type, gender, fps)
    assert m.relpath == rel
    assert m.subset, m.subject == tuple(rel.split("/")[:2])
    assert m.poses.shape == (T, 156 if model_type == "smplh" else 165)
    assert m.poses.dtype == np.float64 and m.trans.shape == (T, 3)
    assert m.betas.shape == (16,)
    ref = arrays.get("poses")
    if ref is None:  # split keys only: packing order root, body, jaw, eye, hand
        ref = np.concatenate([arrays[k] for k in ("root_orient", "pose_body", "pose_jaw",
                                                  "pose_eye", "pose_hand")], axis=1)
    np.testing.assert_array_equal(m.poses, ref)
    if "dmpls" in arrays:
        np.testing.assert_array_equal(m.dmpls, arrays["dmpls"])
    else:
        assert m.dmpls is None


@pytest.mark.parametrize("rel,content,needle", BAD, ids=[b[0] for b in BAD])
def test_bad_files_raise_one_line_reason(tmp_path, rel, content, needle):
    make_one = {rel: content}
    for r, c in make_one.items():
        p = tmp_path / r
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(c) if isinstance(c, bytes) else np.savez(p, **c)
    with pytest.raises(BadInput) as info:
        read_motion(tmp_path / rel, root=tmp_path)
    msg = str(info.value)
    assert needle in msg, msg
    assert msg.startswith(rel) and "\n" not in msg


def test_shape_only_files_are_not_motions(tmp_path):
    p = write(tmp_path, "CMU/01/shape.npz", {"betas": np.zeros(16), "gender": np.array("male")})
    with pytest.raises(NotAMotion):
        read_motion(p, root=tmp_path)


def test_walker_accounts_for_every_file(tmp_path):
    make_archive(tmp_path)
    (tmp_path / "README.txt").write_text("not an input")
    splits = {"aliases": {"MPI_HDM05": "HDM05"}, "val": ["MPI_HDM05", "SFU"], "test": []}
    out = list(iter_archive(tmp_path, splits=splits))
    npz = sorted(p.relative_to(tmp_path).as_posix() for p in tmp_path.rglob("*.npz"))
    assert [r.relpath for r in out] == npz  # sorted, each once
    ok = [r for r in out if isinstance(r, Motion)]
    skipped = [r for r in out if isinstance(r, Skipped)]
    assert len(ok) == len(GOOD) and len(skipped) == len(BAD)
    assert len(ok) + len(skipped) == len(npz)
    assert all(s.reason and "\n" not in s.reason for s in skipped)
    by_rel = {m.relpath: m for m in ok}
    assert by_rel["HDM05/bk/01_stageii.npz"].split == "val"  # new name, aliased
    assert by_rel["SFU/0005/walk_poses.npz"].split == "val"
    assert by_rel["CMU/01/01_01_poses.npz"].split == "train"


def test_split_table_maps_release_names():
    table = {"aliases": {"MPI_HDM05": "HDM05", "Transitions_mocap": "Transitions",
                         "SSM_synced": "SSM"},
             "val": ["MPI_HDM05"], "test": ["Transitions_mocap", "SSM_synced"]}
    assert assign_split("HDM05", table) == "val"
    assert assign_split("MPI_HDM05", table) == "val"
    assert assign_split("Transitions", table) == "test"
    assert assign_split("SSM", table) == "test"
    assert assign_split("CMU", table) == "train"
    assert assign_split("CMU", None) == "train"


#: the authors' AMASS split (Uplift and Upsample code), in both releases' spellings
PAPER_TRAIN = {  # SMPL+H release name: SMPL-X release name
    "CMU": "CMU", "DanceDB": "DanceDB", "MPI_Limits": "PosePrior",
    "TotalCapture": "TotalCapture", "Eyes_Japan_Dataset": "Eyes_Japan_Dataset",
    "HUMAN4D": "HUMAN4D", "KIT": "KIT", "BMLhandball": "BMLhandball", "BMLmovi": "BMLmovi",
    "BioMotionLab_NTroje": "BMLrub", "EKUT": "EKUT", "TCD_handMocap": "TCDHands",
    "ACCAD": "ACCAD", "Transitions_mocap": "Transitions"}
PAPER_VAL = {"MPI_HDM05": "HDM05", "SFU": "SFU", "MPI_mosh": "MoSh"}
UNUSED = ["HumanEva", "SSM_synced", "SSM", "DFaust_67", "DFaust", "GRAB", "SOMA",
          "WEIZMANN", "CNRS"]


def test_uplift_paper_split_is_the_authors():
    table = load_split_table("uplift_paper")
    for names, split in ((PAPER_TRAIN, "train"), (PAPER_VAL, "val")):
        for old, new in names.items():
            assert (assign_split(old, table), assign_split(new, table)) == (split, split), old
    for name in UNUSED:
        assert assign_split(name, table) == SKIP, name
    wide = load_split_table("uplift_paper_all")  # the older table: unlisted subsets train
    assert [assign_split(n, wide) for n in UNUSED] == ["train"] * len(UNUSED)
    assert [assign_split(n, wide) for n in PAPER_VAL.values()] == ["val"] * 3


def test_unlisted_subset_is_skipped_with_its_reason(demo_archive):
    out = list(iter_archive(demo_archive, load_split_table("uplift_paper")))
    soma = [r for r in out if r.relpath.startswith("SOMA/")]
    assert soma and all(isinstance(r, Skipped) for r in soma)
    assert all(r.reason.startswith("not in the split table uplift_paper: subset 'SOMA'")
               for r in soma)
    assert any(isinstance(r, Motion) and r.split == "val" for r in out
               if r.relpath.startswith("HDM05/"))


def test_sequence_names():
    assert sequence_name("A1 - Stand_poses.npz") == "A1 - Stand"
    assert sequence_name("0001_treadmill_stageii.npz") == "0001_treadmill"
    assert sequence_name("clip.npz") == "clip"


@settings(max_examples=25, deadline=None)
@given(t=st.integers(2, 40), fps=st.floats(10, 1000), width=st.sampled_from([72, 156, 165]),
       nb=st.integers(1, 16), gender=st.sampled_from(["male", "female", "neutral"]),
       as_bytes=st.booleans(), seed=st.integers(0, 2**16))
def test_reader_round_trips_random_valid_files(tmp_path_factory, t, fps, width, nb, gender,
                                               as_bytes, seed):
    rng = np.random.default_rng(seed)
    root = tmp_path_factory.mktemp("arch")
    arrays = {"poses": rng.normal(0, 1, (t, width)), "trans": rng.normal(0, 1, (t, 3)),
              "betas": rng.normal(0, 1, nb),
              "gender": np.array(gender.encode() if as_bytes else gender)}
    arrays["mocap_frame_rate" if width == 165 else "mocap_framerate"] = np.array(fps)
    p = write(root, "S/sub/seq_poses.npz", arrays)
    m = read_motion(p, root=root)
    assert m.num_frames == t and m.fps == pytest.approx(fps) and m.gender == gender
    assert m.model_type == {72: "smpl", 156: "smplh", 165: "smplx"}[width]
    np.testing.assert_array_equal(m.poses, arrays["poses"])
    np.testing.assert_array_equal(m.betas, arrays["betas"])


def test_symlinked_files_and_folders_keep_archive_paths(tmp_path):
    store = tmp_path / "store"
    write(store, "blob/walk.npz", smplh_arrays())
    arch = tmp_path / "arch"
    (arch / "CMU" / "01").mkdir(parents=True)
    (arch / "CMU" / "01" / "walk_poses.npz").symlink_to(store / "blob" / "walk.npz")
    (arch / "SFU").symlink_to(store / "blob", target_is_directory=True)  # a linked subset
    (store / "blob" / "loop").symlink_to(store / "blob", target_is_directory=True)
    # git-annex / DataLad / DVC stores link outside the archive: read them when allowed
    out = list(iter_archive(arch, follow_symlinks_outside=True))
    rels = [m.relpath for m in out]
    assert rels == ["CMU/01/walk_poses.npz", "SFU/walk.npz"]
    assert all(isinstance(m, Motion) for m in out)
    assert out[0].subset == "CMU" and out[0].subject == "01"
    # by default such links are skipped with the reason and the setting that allows them
    out = list(iter_archive(arch))
    assert [m.relpath for m in out] == ["CMU/01/walk_poses.npz", "SFU/"]
    assert all(isinstance(m, Skipped) and "follow_symlinks_outside: true" in m.reason
               for m in out)


def test_stageii_subject_template_is_read(tmp_path):
    template = np.random.default_rng(2).normal(0, 0.3, (10475, 3))
    p = write(tmp_path, "BMLrub/rub001/0001_stageii.npz", smplx_arrays(v_template=template))
    m = read_motion(p, root=tmp_path)
    np.testing.assert_array_equal(m.v_template, template)
    p = write(tmp_path, "BMLrub/rub001/0002_stageii.npz",
              smplx_arrays(v_template=np.zeros((10, 2))))
    with pytest.raises(BadInput, match="'v_template' has shape"):
        read_motion(p, root=tmp_path)
