"""The synthetic AMASS archive: deterministic bytes, real layouts, plausible motions."""

from __future__ import annotations

import hashlib
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from mocap_pipeline import synthetic

# Rough SMPL rest joints (metres, model frame: y up, +z forward, +x left); only the topology
# and rough lengths matter for these checks.
REST = np.array([
    [0.00, -0.22, 0.03], [0.06, -0.31, 0.02], [-0.06, -0.31, 0.02], [0.00, -0.11, 0.00],
    [0.10, -0.69, 0.02], [-0.10, -0.69, 0.02], [0.00, 0.03, 0.03], [0.09, -1.09, -0.02],
    [-0.09, -1.09, -0.02], [0.00, 0.09, 0.03], [0.12, -1.15, 0.10], [-0.12, -1.15, 0.10],
    [0.00, 0.29, 0.00], [0.08, 0.19, 0.00], [-0.08, 0.19, 0.00], [0.00, 0.36, 0.05],
    [0.17, 0.23, -0.02], [-0.17, 0.23, -0.02], [0.43, 0.21, -0.04], [-0.43, 0.21, -0.04],
    [0.68, 0.22, -0.04], [-0.68, 0.22, -0.04],
])
PARENTS = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19]
FEET = [7, 8, 10, 11]  # ankles and feet
UPRIGHT_COS = math.cos(math.radians(30.0))

SMPLH_KEYS = {"poses", "trans", "betas", "mocap_framerate", "gender"}
SMPLX_KEYS = {"gender", "surface_model_type", "mocap_frame_rate", "mocap_time_length", "trans",
              "betas", "num_betas"}
SPLIT = {"root_orient": 3, "pose_body": 63, "pose_jaw": 3, "pose_eye": 6, "pose_hand": 90}


def rodrigues(aa: np.ndarray) -> np.ndarray:
    """Axis-angle (..., 3) rad -> rotation matrices (..., 3, 3)."""
    angle = np.linalg.norm(aa, axis=-1, keepdims=True)
    k = aa / np.maximum(angle, 1e-12)
    zero = np.zeros(aa.shape[:-1])
    kx = np.stack([zero, -k[..., 2], k[..., 1], k[..., 2], zero, -k[..., 0],
                   -k[..., 1], k[..., 0], zero], -1).reshape(aa.shape[:-1] + (3, 3))
    s, c = np.sin(angle)[..., None], np.cos(angle)[..., None]
    return np.eye(3) + s * kx + (1 - c) * kx @ kx


def forward_kinematics(poses: np.ndarray, trans: np.ndarray) -> np.ndarray:
    """World joints (T, 22, 3) m of the rough body; SMPL convention: pelvis = J0 + trans."""
    rot = rodrigues(poses[:, : 3 * len(REST)].reshape(len(poses), -1, 3))
    glob = [rot[:, 0]]
    pos = [REST[0] + trans]
    for j in range(1, len(REST)):
        p = PARENTS[j]
        pos.append(pos[p] + glob[p] @ (REST[j] - REST[p]))
        glob.append(glob[p] @ rot[:, j])
    return np.stack(pos, axis=1)


def forward_axis(poses: np.ndarray) -> np.ndarray:
    """Unit floor directions (T, 2) the body faces (model +z in the world)."""
    fwd = rodrigues(poses[:, :3])[:, :2, 2]
    return fwd / np.linalg.norm(fwd, axis=1, keepdims=True)


def file_hashes(root: Path) -> dict[str, str]:
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def demo(tmp_path_factory) -> Path:
    return synthetic.write_demo_archive(tmp_path_factory.mktemp("demo"))


def load(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


# ------------------------------------------------------------------ archive


def test_demo_is_deterministic_and_idempotent(demo, tmp_path):
    first = file_hashes(demo)
    second = synthetic.write_demo_archive(tmp_path / "again")
    assert file_hashes(second) == first
    synthetic.write_demo_archive(demo)  # rewriting over a complete archive changes nothing
    assert file_hashes(demo) == first
    assert not [p for p in demo.rglob("*") if p.is_file() and not p.name.endswith(".npz")]


def test_demo_file_kinds_and_size(demo):
    names = [p.name for p in demo.rglob("*.npz")]
    assert sum(n.endswith("_poses.npz") for n in names) == 11
    assert sum(n.endswith("_stageii.npz") for n in names) == 3
    assert names.count("shape.npz") == 1
    assert sum(n.endswith("_stagei.npz") for n in names) == 1
    assert (demo / "ACCAD/Female1General_c3d/A1 - Stand_poses.npz").is_file()
    total = sum(p.stat().st_size for p in demo.rglob("*.npz"))
    assert total < 5_000_000
    methods = set()
    for path in _motion_files(demo):
        with zipfile.ZipFile(path) as zf:
            methods |= {info.compress_type for info in zf.infolist()}
    assert methods == {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED}  # np.savez and _compressed


def test_corrupt_file_fails_to_open(demo):
    with pytest.raises((zipfile.BadZipFile, ValueError, OSError, EOFError)):
        load(demo / "CMU/02/02_02_poses.npz")


def _motion_files(demo: Path) -> list[Path]:
    return [p for p in sorted(demo.rglob("*.npz"))
            if p.name.endswith(("_poses.npz", "_stageii.npz")) and p.name != "02_02_poses.npz"]


def test_smplh_files(demo):
    frames, rates, gender_kinds = 0, set(), set()
    files = [p for p in _motion_files(demo) if p.name.endswith("_poses.npz")]
    for path in files:
        d = load(path)
        assert SMPLH_KEYS <= set(d), path
        t = len(d["poses"])
        assert d["poses"].shape == (t, 156) and d["poses"].dtype == np.float64
        assert d["trans"].shape == (t, 3) and d["betas"].shape == (16,)
        assert np.abs(d["betas"]).max() < 2
        assert d["mocap_framerate"].shape == () and d["mocap_framerate"].dtype == np.float64
        assert d["gender"].shape == ()
        if "dmpls" in d:
            assert d["dmpls"].shape == (t, 8) and np.abs(d["dmpls"]).max() < 1
        frames += t
        rates.add(float(d["mocap_framerate"]))
        gender_kinds.add(d["gender"].dtype.kind)
    assert {120.0, 60.0, 100.0, 250.0, 120.00004577636719} <= rates
    assert gender_kinds == {"U", "S"}
    assert sum("dmpls" not in load(p) for p in files) == 1
    marked = [load(p) for p in files if "marker_data" in load(p)]
    assert len(marked) == 1 and marked[0]["marker_data"].shape[:1] == marked[0]["poses"].shape[:1]
    assert frames < 15_000


def test_smplx_files(demo):
    layouts = []
    for path in [p for p in _motion_files(demo) if p.name.endswith("_stageii.npz")]:
        d = load(path)
        assert SMPLX_KEYS <= set(d), path
        assert str(d["surface_model_type"]) == "smplx" and int(d["num_betas"]) == 16
        t = len(d["trans"])
        has_split = set(SPLIT) <= set(d)
        if "poses" in d:
            assert d["poses"].shape == (t, 165)
        if has_split:
            packed = np.concatenate([d[k] for k in SPLIT], axis=1)
            assert packed.shape == (t, 165)
            if "poses" in d:
                np.testing.assert_array_equal(packed, d["poses"])
        fps = float(d["mocap_frame_rate"])
        assert float(d["mocap_time_length"]) == pytest.approx((t - 1) / fps)
        layouts.append(("poses" in d, has_split))
    assert sorted(layouts) == [(False, True), (True, False), (True, True)]


def test_shape_only_files(demo):
    shape = load(next(demo.rglob("shape.npz")))
    assert set(shape) == {"betas", "gender"} and shape["betas"].shape == (16,)
    stagei = load(next(demo.rglob("*_stagei.npz")))
    assert set(stagei) == {"betas", "gender", "surface_model_type"}


def test_all_genders_appear(demo):
    genders = set()
    for path in _motion_files(demo):
        g = load(path)["gender"].item()
        genders.add(g.decode() if isinstance(g, bytes) else g)
    assert genders == {"male", "female", "neutral"}


def test_write_archive_small(tmp_path):
    a = synthetic.write_archive(tmp_path / "a", num_sequences=10, seconds=1.0, seed=3)
    b = synthetic.write_archive(tmp_path / "b", num_sequences=10, seconds=1.0, seed=3)
    assert file_hashes(a) == file_hashes(b)
    poses = sorted(a.rglob("*_poses.npz"))
    assert len(poses) == 10 and len({p.parts[-3] for p in poses}) >= 3
    for path in poses:
        d = load(path)
        fps = float(d["mocap_framerate"])
        assert fps in (60.0, 100.0, 120.0)
        assert d["poses"].shape == (synthetic.num_frames(1.0, fps), 156)
        assert d["dmpls"].shape == (len(d["poses"]), 8)


# ------------------------------------------------------------------ motions


@pytest.mark.parametrize("model_type, k", [("smpl", 24), ("smplh", 52), ("smplx", 55)])
@pytest.mark.parametrize("kind", synthetic.KINDS)
def test_motion_shapes_and_upright(kind, model_type, k):
    fps, seconds = 30.0, 2.5
    m = synthetic.make_motion(kind, fps, seconds, seed=7, model_type=model_type)
    t = math.floor(seconds * fps) + 1
    assert m["poses"].shape == (t, 3 * k) and m["trans"].shape == (t, 3)
    assert m["poses"].dtype == np.float64 and np.isfinite(m["poses"]).all()
    assert np.linalg.norm(m["poses"].reshape(t, k, 3), axis=-1).max() <= np.pi + 1e-9
    up = rodrigues(m["poses"][:, :3])[:, 2, 1]  # world z of the model's up axis
    assert up.min() > UPRIGHT_COS
    assert np.all((m["trans"][:, 2] > 0.5) & (m["trans"][:, 2] < 1.5))  # squats reach ~0.55


def test_motion_is_deterministic_and_seeded():
    a = synthetic.make_motion("walk", 60.0, 2.0, seed=5)
    b = synthetic.make_motion("walk", 60.0, 2.0, seed=5)
    c = synthetic.make_motion("walk", 60.0, 2.0, seed=6)
    np.testing.assert_array_equal(a["poses"], b["poses"])
    assert not np.allclose(a["poses"], c["poses"])


def test_standing_start_matches_amass_numbers():
    m = synthetic.make_motion("stand", 60.0, 1.0, seed=0)
    root = rodrigues(m["poses"][0, :3])
    assert root[2, 1] > 0.99 and abs(root[2, 2]) < 0.1  # +90 deg about x, then a heading
    assert 0.88 < m["trans"][0, 2] < 1.0
    joints = forward_kinematics(m["poses"], m["trans"])
    assert 0.0 < joints[0, FEET, 2].min() < 0.15  # feet on the floor
    assert joints[0, 15, 2] > 1.4  # head well above the pelvis: really upright


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_walk_feet_stay_on_floor_and_alternate(seed):
    fps, seconds = 60.0, 4.0
    m = synthetic.make_motion("walk", fps, seconds, seed=seed)
    joints = forward_kinematics(m["poses"], m["trans"])
    lowest = joints[:, FEET, 2].min(axis=1)
    assert np.abs(lowest - lowest[0]).max() < 0.15
    fwd = forward_axis(m["poses"])
    lead = np.einsum("ti,ti->t", joints[:, 7, :2] - joints[:, 8, :2], fwd)
    steady = lead[int(fps):]  # after the start from standing
    assert steady.max() > 0.2 and steady.min() < -0.2
    assert np.count_nonzero(np.diff(np.sign(steady))) >= 4
    speed = np.linalg.norm(joints[-1, 0, :2] - joints[int(fps), 0, :2]) / (seconds - 1.0)
    assert 0.9 < speed < 1.6
    # the body walks the way it faces
    travel = joints[-1, 0, :2] - joints[int(fps), 0, :2]
    assert np.dot(travel / np.linalg.norm(travel), fwd.mean(axis=0)) > 0.9


def test_turn_changes_heading():
    m = synthetic.make_motion("turn", 60.0, 4.0, seed=3)
    fwd = forward_axis(m["poses"])
    angle = math.degrees(math.acos(np.clip(np.dot(fwd[0], fwd[-1]), -1, 1)))
    assert angle > 80
    joints = forward_kinematics(m["poses"], m["trans"])
    lowest = joints[:, FEET, 2].min(axis=1)
    assert np.abs(lowest - lowest[0]).max() < 0.15


@pytest.mark.parametrize("seed", [0, 1])
def test_squat_lowers_pelvis_with_feet_planted(seed):
    m = synthetic.make_motion("squat", 60.0, 3.0, seed=seed)
    joints = forward_kinematics(m["poses"], m["trans"])
    drop = joints[0, 0, 2] - joints[:, 0, 2].min()
    assert drop > 0.2
    assert 0.25 < m["trans"][0, 2] - m["trans"][:, 2].min() < 0.45
    ankles = joints[:, 7:9]
    assert np.abs(ankles - ankles[0]).max() < 0.12  # the feet do not slide
    assert np.abs(joints[:, FEET, 2].min(axis=1) - joints[0, FEET, 2].min()).max() < 0.1


def test_jump_leaves_the_floor():
    m = synthetic.make_motion("jump", 60.0, 3.0, seed=4)
    joints = forward_kinematics(m["poses"], m["trans"])
    pelvis = joints[:, 0, 2]
    assert pelvis.max() > pelvis[0] + 0.15
    assert pelvis.min() < pelvis[0] - 0.1  # the counter-movement crouch
    lowest = joints[:, FEET, 2].min(axis=1)
    assert lowest.max() > lowest[0] + 0.1  # both feet in the air at the apex
    assert abs(lowest[-1] - lowest[0]) < 0.05  # back on the floor


def test_arm_swing_moves_the_arms_not_the_body():
    m = synthetic.make_motion("arm_swing", 60.0, 3.0, seed=2)
    joints = forward_kinematics(m["poses"], m["trans"])
    wrists = joints[:, 20:22, 2] - joints[:, 0:1, 2]
    assert np.ptp(wrists, axis=0).min() > 0.4  # each wrist rises and falls
    assert np.ptp(joints[:, 0, :2], axis=0).max() < 0.05


def test_bad_arguments():
    with pytest.raises(ValueError, match="kind"):
        synthetic.make_motion("moonwalk", 60.0, 1.0, 0)
    with pytest.raises(ValueError, match="model_type"):
        synthetic.make_motion("walk", 60.0, 1.0, 0, model_type="mano")


# ------------------------------------------------------------------ long locomotion


def floor_speed(m, fps):
    """(T - 1,) pelvis floor speed, m/s."""
    return np.linalg.norm(np.diff(m["trans"][:, :2], axis=0), axis=1) * fps


def test_circle_walks_round_a_circle():
    fps = 30.0
    m = synthetic.make_motion("circle", fps, 30.0, seed=4)
    xy = m["trans"][int(2 * fps):, :2]                     # under way after the start
    # least-squares circle: x^2 + y^2 = 2 a x + 2 b y + c
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    (cx, cy, c), *_ = np.linalg.lstsq(a, (xy ** 2).sum(1), rcond=None)
    radius = np.sqrt(c + cx ** 2 + cy ** 2)
    distance = np.linalg.norm(xy - [cx, cy], axis=1)
    assert 1.3 < radius < 3.3 and np.abs(distance - radius).max() < 0.25
    angle = np.unwrap(np.arctan2(xy[:, 1] - cy, xy[:, 0] - cx))
    assert abs(angle[-1] - angle[0]) > 4 * np.pi            # more than two rounds


def test_wander_turns_stops_and_stays_in_the_studio():
    fps = 30.0
    m = synthetic.make_motion("wander", fps, 60.0, seed=2)
    xy = m["trans"][:, :2]
    assert np.abs(xy - xy[0]).max() < 4.5                  # a 6 m studio, give or take
    speed = floor_speed(m, fps)
    still = speed < 0.1
    runs = np.diff(np.flatnonzero(np.diff(np.concatenate([[0], still, [0]]))))[::2]
    assert runs.max() >= 1.0 * fps                         # standing for a second or more
    assert np.percentile(speed, 75) > 0.9                  # mostly walking
    heading = np.unwrap(np.arctan2(*forward_axis(m["poses"]).T[::-1]))
    assert np.abs(np.diff(heading[::int(fps)])).max() > np.radians(40)   # real turns
    joints = forward_kinematics(m["poses"], m["trans"])
    lowest = joints[:, FEET, 2].min(axis=1)
    assert np.abs(lowest - lowest[0]).max() < 0.15         # feet stay on the floor


def test_long_archive_holds_20_to_60_s_of_each_kind(tmp_path):
    root = synthetic.write_long_archive(tmp_path / "long")
    files = sorted(root.rglob("*.npz"))
    kinds = set()
    for path in files:
        d = load(path)
        seconds = (len(d["poses"]) - 1) / float(d["mocap_framerate"])
        assert 20.0 <= seconds <= 60.0, path
        travel = np.linalg.norm(np.ptp(d["trans"][:, :2], axis=0))
        kinds.add("straight" if travel > 20 else "confined")
    assert len(files) == 8 and kinds == {"straight", "confined"}
