"""The two view rules of fresh views (``loader.views``): the authors' rule equals the
outputs of their own code (``tests/data/authors_views``), the batched torch path
(``view_batch``) equals the per-window NumPy reference (``view_rules``) in float64 and
float32, the in_view rule's views keep every joint in the image by the pipeline's own
visibility test, and the tally of drawn views counts what it is given."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import Region, Rig, load_rig
from mocap_pipeline.cameras.depth import rig_depth_range
from mocap_pipeline.loader.view_batch import Draws, RigTensors, authors_batch
from mocap_pipeline.loader.view_rules import ViewRule, authors_window
from mocap_pipeline.loader.view_tensors import LENS_POLY
from mocap_pipeline.loader.views import DEPTH_EDGES_M, FreshViews, ViewTally
from mocap_pipeline.placement import Placement, apply_placement
from mocap_pipeline.projection import project_view
from mocap_pipeline.regressors import load_joint_set
from tests.test_placement import walk

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread")

FIXTURE = Path(__file__).parent / "data" / "authors_views" / "authors_views.npz"
H36M = load_rig("h36m")
PERM = load_joint_set("h36m17").flip_permutation()
#: their outputs are float32 (TensorFlow); coordinates reach 8 m, where a float32 step is
#: 9.5e-7 m, and their rotation by quaternion takes about 10 rounded steps: 1e-5 is about
#: ten float32 steps (measured: 1.8e-6 m in 3D, 3.3e-6 in normalised 2D)
AUTHORS_TOL = 1e-5


class FixedDraws:
    """Draws with given values (B, S) in [0, 1): the rule's streams chosen by the test."""

    def __init__(self, values: np.ndarray) -> None:
        self.values = np.asarray(values, dtype=np.float64)
        self.index = np.arange(len(self.values))

    def uniform(self, rows: np.ndarray, first: int, count: int) -> np.ndarray:
        return self.values[rows][:, first:first + count]


@pytest.fixture(scope="module")
def theirs():
    """The fixture in our joint order, with each window's camera as a row of our rig."""
    data = dict(np.load(FIXTURE))
    ours = data["authors17_to_h36m17"]
    names = [f"{s}/{c}" for s, c in zip(data["camera_subject"], data["camera_id"],
                                        strict=True)]
    data["rig_camera"] = np.array([H36M.names.index(names[i]) for i in data["camera_index"]])
    for key in ("world", "camera_3d", "keypoints_2d", "world_flipped", "camera_3d_flipped",
                "keypoints_2d_flipped"):
        data[key] = data[key][:, :, ours].astype(np.float64)
    return data


def draws_of_camera(cameras: np.ndarray) -> np.ndarray:
    """(B, 1) uniform draws that pick rig cameras ``cameras`` (the middle of their bin)."""
    return ((np.asarray(cameras) + 0.5) / len(H36M.cameras))[:, None]


def test_authors_reference_equals_their_projection(theirs):
    """Every window of their generator, through the camera they drew: the same camera-frame
    joints and normalised 2D, clamped x/z before the lens, joints behind the camera and off
    the image kept (windows 7-11); its mirror is the world mirrored, same camera."""
    u = draws_of_camera(theirs["rig_camera"])
    for w in range(len(theirs["world"])):
        view = authors_window(theirs["world"][w], H36M, u[w])
        assert view.camera == theirs["rig_camera"][w]
        np.testing.assert_allclose(view.joints_3d_camera, theirs["camera_3d"][w],
                                   atol=AUTHORS_TOL)
        np.testing.assert_allclose(view.pose_2d, theirs["keypoints_2d"][w], atol=AUTHORS_TOL)
        mirrored = authors_window(theirs["world"][w], H36M, u[w], PERM)
        np.testing.assert_allclose(mirrored.joints_3d_camera, theirs["camera_3d_flipped"][w],
                                   atol=AUTHORS_TOL)
        np.testing.assert_allclose(mirrored.pose_2d, theirs["keypoints_2d_flipped"][w],
                                   atol=AUTHORS_TOL)
    assert (theirs["camera_3d"][11][..., 2] < 0).all()    # behind the camera: kept as theirs
    assert (abs(theirs["keypoints_2d"][8]) > 1).any()     # off the image: kept


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_authors_batch_equals_their_projection(theirs, dtype):
    """The batched path, plain and mirrored windows in one batch (the mirrored ones given
    with joints swapped, as the loader gathers them), float64 and float32."""
    world = np.concatenate([theirs["world"], theirs["world"][:, :, PERM]])
    mirrored = np.r_[np.zeros(12, bool), np.ones(12, bool)]
    planes = torch.as_tensor(world.transpose(3, 0, 1, 2).copy(), dtype=dtype)
    rig = RigTensors.of(H36M, 10.0, "cpu").cast(dtype)
    draws = FixedDraws(draws_of_camera(np.r_[theirs["rig_camera"], theirs["rig_camera"]]))
    views = authors_batch(planes, planes[..., 0].contiguous(), rig, draws,
                          torch.as_tensor(mirrored))
    want_3d = np.concatenate([theirs["camera_3d"], theirs["camera_3d_flipped"]])
    want_2d = np.concatenate([theirs["keypoints_2d"], theirs["keypoints_2d_flipped"]])
    assert views.camera.tolist() == 2 * theirs["rig_camera"].tolist()
    np.testing.assert_allclose(views.joints_3d_camera().double(), want_3d, atol=AUTHORS_TOL)
    np.testing.assert_allclose(views.pose_2d().double(), want_2d, atol=AUTHORS_TOL)


def test_authors_cameras_are_drawn_uniformly_per_window_and_pass():
    """Draws of 5,600 windows hit each of the 28 cameras 200 times on average: every count
    within 5 standard deviations (sqrt(200 * 27 / 28) = 13.9); another pass, other cameras
    (4 % of windows keep theirs by chance, 1/28 = 3.6 %)."""
    views = FreshViews(H36M, ViewRule("authors"), 0)
    world = np.tile(walk(0.5, 3)[None], (5600, 1, 1, 1))
    first = views.draw(world, seed=1, epoch=0, index=np.arange(5600)).camera.numpy()
    counts = np.bincount(first, minlength=28)
    assert abs(counts - 200).max() < 5 * 13.9, counts
    again = views.draw(world, seed=1, epoch=1, index=np.arange(5600)).camera.numpy()
    assert 0.02 < (first == again).mean() < 0.06


# ------------------------------------------------------------------ in_view


def windows(count: int = 24, frames: int = 41, seed: int = 0) -> np.ndarray:
    """(count, frames, 17, 3) world windows: straight walks of 0 to 12 m in any direction
    from anywhere within 4 m of the origin (the long ones cannot stay 3-7 m from a camera:
    the fallback)."""
    rng = np.random.default_rng(seed)
    out = [walk(rng.uniform(0, 12), frames, rng.uniform(-math.pi, math.pi),
                tuple(rng.uniform(-4, 4, 2))) for _ in range(count)]
    return np.stack(out)


def rule(floor: str, **changes) -> ViewRule:
    return ViewRule("in_view", floor, root_depth_m=rig_depth_range(H36M),
                    **{"attempts": 6, **changes})


@pytest.mark.parametrize("floor", ["region", "view"])
def test_in_view_batch_equals_the_per_window_reference(floor):
    """float64: the same cameras, placed flags (fallbacks among them) and, to rounding,
    yaws, offsets, camera-frame joints and 2D; float32: the same decisions here, joints
    within 1e-5 m (float32 steps at 10 m are 1e-6; a dozen rounded steps) and 2D within
    1e-5 or 2e-5 of its value (fallback joints far off the image, where the lens
    polynomial's cubic term multiplies the rounding of x/z)."""
    world = windows()
    idx = np.arange(100, 100 + len(world))
    exact = FreshViews(H36M, rule(floor), 0, dtype=torch.float64)
    ref = exact.draw_reference(world, 4, 2, idx)
    fast = exact.draw(world, 4, 2, idx)
    placed = np.array([r.placed for r in ref])
    assert 0 < placed.sum() < len(world) - 3          # both kinds, several fallbacks
    assert fast.placed.numpy().tolist() == placed.tolist()
    assert fast.camera.numpy().tolist() == [r.camera for r in ref]
    np.testing.assert_allclose(fast.yaw_rad.numpy(), [r.yaw_rad for r in ref], atol=1e-12)
    np.testing.assert_allclose(fast.offset_m.numpy(), [r.offset_m for r in ref], atol=1e-9)
    want_3d = np.stack([r.joints_3d_camera for r in ref])
    want_2d = np.stack([r.pose_2d for r in ref])
    np.testing.assert_allclose(fast.joints_3d_camera().numpy(), want_3d, atol=1e-9)
    np.testing.assert_allclose(fast.pose_2d().numpy(), want_2d, atol=1e-9)
    single = FreshViews(H36M, rule(floor), 0, dtype=torch.float32).draw(world, 4, 2, idx)
    assert single.camera.tolist() == fast.camera.tolist()
    assert single.placed.tolist() == fast.placed.tolist()
    np.testing.assert_allclose(single.joints_3d_camera().numpy(), want_3d, atol=1e-5)
    np.testing.assert_allclose(single.pose_2d().numpy(), want_2d, atol=1e-5, rtol=2e-5)


#: a lens whose radial derivative 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 (s = r^2) is
#: -(s - 0.15)(s - 0.30)(s - 1) / 0.045: it folds back between r^2 = 0.15 and 0.30, the
#: outer ring of the Human3.6M images (corner r^2 about 0.38), and grows again beyond
FOLDING_K = np.array([-0.495, 1.45, -1.0]) / 0.045 / [3, 5, 7]


def lens_rig(kind: str) -> Rig:
    """The Human3.6M rig with other lenses: every camera's lens as the OpenCV model
    (``opencv``), every other one (``mixed``), or the folding lens (``folding``)."""
    cams = list(H36M.cameras)
    if kind == "opencv":
        cams = [dataclasses.replace(c, distortion_model="opencv") for c in cams]
    elif kind == "mixed":
        cams = [dataclasses.replace(c, distortion_model="opencv") if i % 2 else c
                for i, c in enumerate(cams)]
    else:
        cams = [dataclasses.replace(c, k=FOLDING_K.copy()) for c in cams]
    return Rig(f"h36m-{kind}", cams, H36M.region)


@pytest.mark.parametrize("kind", ["opencv", "mixed", "folding"])
def test_in_view_batch_equals_the_reference_with_other_lenses(kind):
    """Other lens formulas in the batch (the OpenCV model, a rig mixing both, a lens that
    folds back inside the image and needs its monotonic test at every point): the same
    decisions and, to rounding, the same views as the per-window reference."""
    rig = lens_rig(kind)
    tensors = RigTensors.of(rig, 10.0, "cpu")
    if kind == "folding":
        assert tensors.lens_tests == {LENS_POLY}
    if kind == "mixed":
        assert 0 < int(tensors.opencv.sum()) < len(rig.cameras)
    world = windows(count=32, seed=3)
    idx = np.arange(7, 7 + len(world))
    exact = FreshViews(rig, rule("view"), 0, dtype=torch.float64)
    ref = exact.draw_reference(world, 5, 1, idx)
    fast = exact.draw(world, 5, 1, idx)
    placed = np.array([r.placed for r in ref])
    assert placed.sum() >= 8, placed.sum()
    assert fast.placed.numpy().tolist() == placed.tolist()
    assert fast.camera.numpy().tolist() == [r.camera for r in ref]
    np.testing.assert_allclose(fast.joints_3d_camera().numpy(),
                               np.stack([r.joints_3d_camera for r in ref]), atol=1e-9)
    np.testing.assert_allclose(fast.pose_2d().numpy(), np.stack([r.pose_2d for r in ref]),
                               atol=1e-9)


@pytest.mark.parametrize("floor", ["region", "view"])
def test_in_view_views_keep_every_joint_in_the_image(floor):
    """Placed windows, placed again by the pipeline's own ``apply_placement`` and
    ``project_view``: every joint of every frame visible (``Camera.visible``), every root
    depth in the rig's own range (floor rule region: the root path's middle in the region,
    the root within 1 m of it), the same joints and 2D; fallbacks are the windows that
    cannot fit: some joint leaves the image, some root depth the range, or (region) the
    root the region."""
    world = windows(seed=1)
    views = FreshViews(H36M, rule(floor), 0, dtype=torch.float64)
    drawn = views.draw(world, 9, 0, np.arange(len(world)))
    j3d, p2d = drawn.joints_3d_camera().numpy(), drawn.pose_2d().numpy()
    lo, hi = rig_depth_range(H36M)
    for k in range(len(world)):
        camera = H36M.cameras[int(drawn.camera[k])]
        placement = Placement(camera, float(drawn.yaw_rad[k]), drawn.offset_m[k].numpy(), 0,
                              world.shape[1])
        cam3d, px = project_view(world[k], placement)
        np.testing.assert_allclose(j3d[k], cam3d, atol=1e-9)
        np.testing.assert_allclose(p2d[k], px / camera.width * 2 - [1, camera.height /
                                                                    camera.width], atol=1e-9)
        fits = camera.visible(cam3d, 10.0, 0.5).all() and lo <= cam3d[:, 0, 2].min() \
            and cam3d[:, 0, 2].max() <= hi
        if floor == "region":
            root = apply_placement(world[k], placement)[:, 0, :2]
            middle = (root.min(0) + root.max(0)) / 2
            fits = fits and H36M.region.contains(middle) and bool(
                (root >= H36M.region.lo_m - 1.0 - 1e-9).all()
                and (root <= H36M.region.hi_m + 1.0 + 1e-9).all())
        assert fits == bool(drawn.placed[k]), k
    assert 0 < int(drawn.placed.sum()) < len(world)


def test_region_views_keep_the_root_paths_centre_in_the_region():
    """A 0.5 m x 0.5 m region with 1 m of slack: a 2.3 m walk then 21 frames standing at
    its end (the mean root is 0.6 m from the root path's middle) is turned about that
    middle, which lands in the region, and the root stays within the slack."""
    centre = H36M.region.centre_m[:2]
    small = Region(centre[0] + np.array([-0.25, 0.25]), centre[1] + np.array([-0.25, 0.25]))
    rig = Rig("small", H36M.cameras, small)
    world = []
    for k in range(12):
        moving = walk(2.3, 20, heading_rad=0.5 * k, start=(k - 6.0, 3.0))
        world.append(np.concatenate([moving, np.repeat(moving[-1:], 21, axis=0)]))
    world = np.stack(world)
    settings = ViewRule("in_view", "region", root_slack_m=1.0, root_depth_m=(2.0, 12.0))
    drawn = FreshViews(rig, settings, 0, dtype=torch.float64).draw(world, 1, 0, np.arange(12))
    assert int(drawn.placed.sum()) >= 10
    for k in np.flatnonzero(drawn.placed.numpy()):
        placement = Placement(rig.cameras[int(drawn.camera[k])], float(drawn.yaw_rad[k]),
                              drawn.offset_m[k].numpy(), 0, 41)
        root = apply_placement(world[k], placement)[:, 0, :2]
        middle = (root.min(0) + root.max(0)) / 2
        assert small.contains(middle), (k, middle)
        assert (root >= small.lo_m - 1.0 - 1e-9).all() and (root <= small.hi_m + 1.0
                                                              + 1e-9).all()
        assert abs(root.mean(0) - middle).max() > 0.1   # the mean would be another pivot


def test_fallback_is_the_candidate_with_the_largest_worst_slack():
    """A 12 m walk fits no view 3.1-7.3 m deep: the window takes, among every candidate
    of its draws, the one whose least margin is largest, recomputed here by hand from the
    placed joints (pinhole bounds with the margin, near plane, root depth)."""
    world = walk(12.0, 41)[None]
    settings = rule("view", attempts=3)
    views = FreshViews(H36M, settings, 0, dtype=torch.float64)
    drawn = views.draw(world, 2, 5, np.array([7]))
    assert not bool(drawn.placed[0])
    u = Draws(2, 5, np.array([7])).uniform(np.array([0]), 0, settings.streams)[0]
    best, chosen = -np.inf, None
    lo, hi = settings.root_depth_m
    for a in range(3):
        block = u[a * 18:(a + 1) * 18]
        camera = H36M.cameras[int(block[0] * 28)]
        yaw = -math.pi + 2 * math.pi * block[1]
        axis = camera.axis_world[:2]
        for k in range(8):
            d, s = block[2 + 2 * k], block[3 + 2 * k]
            half_fov = math.atan2(camera.width / 2, camera.fx)
            angle = math.atan2(axis[1], axis[0]) + half_fov * (2 * s - 1)
            target = camera.centre_m[:2] + (lo + (hi - lo) * d) * np.array(
                [math.cos(angle), math.sin(angle)])
            root = world[0, :, 0, :2]
            pivot = (root.min(0) + root.max(0)) / 2
            c, sn = math.cos(yaw), math.sin(yaw)
            offset = np.append(target - np.array([[c, -sn], [sn, c]]) @ pivot, 0.0)
            cam = camera.world_to_camera(apply_placement(world[0], Placement(
                camera, yaw, offset, 0, 41)))
            x, y = cam[..., 0] / cam[..., 2], cam[..., 1] / cam[..., 2]
            pts = np.unique(np.linspace(0, 40, 8).round().astype(int))  # 8 coarse frames
            z = cam[pts, :, 2]
            # pixel bounds with the 10 px margin, as pinhole coordinates x = X / Z
            u_lo, u_hi = ((10 - camera.cx) / camera.fx,
                          (camera.width - 10 - camera.cx) / camera.fx)
            v_lo, v_hi = ((10 - camera.cy) / camera.fy,
                          (camera.height - 10 - camera.cy) / camera.fy)
            margins = [(z - 0.5).min(), ((x[pts] - u_lo) * z).min(),
                       ((u_hi - x[pts]) * z).min(), ((y[pts] - v_lo) * z).min(),
                       ((v_hi - y[pts]) * z).min(), (cam[:, 0, 2] - lo).min(),
                       (hi - cam[:, 0, 2]).min()]
            if min(margins) > best:
                best, chosen = min(margins), (H36M.cameras.index(camera), yaw, offset)
    assert int(drawn.camera[0]) == chosen[0]
    assert float(drawn.yaw_rad[0]) == pytest.approx(chosen[1], abs=1e-12)
    np.testing.assert_allclose(drawn.offset_m[0].numpy(), chosen[2], atol=1e-9)


def test_default_root_depth_range_is_the_rigs_own():
    """FreshViews.of_corpus without a range takes the rig's (Human3.6M: 3.06-7.33 m, the
    camera depths of its floor region's corners at 0.9 m), whatever the corpus's
    view-rule range; a given range replaces it."""
    manifest = {"config": {"rig": "h36m", "placement": {"method": "view",
                                                        "min_root_depth_m": 3.0,
                                                        "max_root_depth_m": 10.0}}}
    views = FreshViews.of_corpus(Path("x"), manifest, 0)
    assert views.rule.root_depth_m == pytest.approx((3.0584, 7.3340), abs=1e-4)
    assert views.rule.floor == "view"
    given = FreshViews.of_corpus(Path("x"), manifest, 0, root_depth_m=(4.0, 5.0))
    assert given.rule.root_depth_m == (4.0, 5.0)


def test_view_tally_counts_rows_unplaced_and_depths():
    """Counts against numbers computed here: shares of depths below / inside / above
    [3, 7] m, the unplaced count, percentiles to the 0.1 m bin."""
    rng = np.random.default_rng(3)
    depth = np.r_[rng.uniform(1, 12, 997), 0.0, 25.0, 7.0]
    unplaced = rng.random(1000) < 0.1
    tally = ViewTally((3.0, 7.0))
    for part in np.array_split(np.arange(1000), 3):
        tally.add(unplaced[part], depth[part])
    s = tally.summary()
    assert (s["view_rows"], s["view_unplaced"]) == (1000, int(unplaced.sum()))
    assert s["view_root_depth_below_rig_range"] == pytest.approx((depth < 3).mean())
    assert s["view_root_depth_above_rig_range"] == pytest.approx((depth > 7).mean())
    assert s["view_root_depth_in_rig_range"] == pytest.approx(((depth >= 3) &
                                                               (depth <= 7)).mean())
    for q in (5, 50, 95):
        assert abs(s[f"view_root_depth_p{q}_m"] - np.percentile(depth, q)) <= 0.1
    assert sum(tally.histogram) == 1000 and len(tally.histogram) == len(DEPTH_EDGES_M) - 1
    again = ViewTally.from_dict(tally.to_dict())
    assert again.summary() == s


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_model_tensors_are_the_same_built_by_torch_or_numpy(dtype):
    """``window_tensors`` interleaves with NumPy on the CPU and with torch elsewhere (the
    GPU): both give the same float32 tensors, new ones (the views' work buffers may be
    reused), root-relative 3D, the root, 2D at key-frames only, mirrored rows negated;
    checked against the views' own tensors here."""
    from mocap_pipeline.loader.views import window_tensors

    world = windows(8, seed=2)
    views = FreshViews(H36M, rule("view"), 0, dtype=dtype)
    mask = np.random.default_rng(0).random((8, 41)) < 0.3
    negate = np.arange(8) % 3 == 0
    j3d = views.draw(world, 1, 1, np.arange(8)).joints_3d_camera().double().numpy()
    p2d = views.draw(world, 1, 1, np.arange(8)).pose_2d().double().numpy()
    sign = np.where(negate, -1.0, 1.0)[:, None, None]
    j3d[..., 0] *= sign
    p2d[..., 0] *= sign
    built = {flag: window_tensors(views.draw(world, 1, 1, np.arange(8)), 0, mask, negate,
                                  numpy=flag) for flag in (True, False)}
    for key in ("pose_2d", "pose_3d", "root_3d"):
        assert built[True][key].dtype == torch.float32 and built[True][key].is_contiguous()
        assert torch.equal(built[True][key], built[False][key]), key
    np.testing.assert_allclose(built[True]["root_3d"], j3d[:, :, 0], atol=1e-6)
    np.testing.assert_allclose(built[True]["pose_3d"], j3d - j3d[:, :, :1], atol=1e-6)
    np.testing.assert_allclose(built[True]["pose_2d"], p2d * mask[:, :, None, None], atol=1e-6)


@pytest.mark.parametrize("k", [(-0.2, 0.25, 0.0), (0.3, 0.0, 0.0), (-1.5, 0.0, 0.0)],
                         ids=["h36m-like", "pincushion", "folding barrel"])
def test_full_check_is_the_pipelines_visibility_test(k):
    """The batched full check of a placement (``project(check=...)``) against
    ``Camera.visible`` of every joint plus the root depth range, on 1,200 windows (a small
    figure walking towards the camera) put anywhere 0.3 to 8 m in front of a camera whose
    lens pushes edge points out (pincushion: the distorted bound decides) or folds back
    inside the image (barrel
    k1 = -1.5: the monotonic range decides); with a near plane of 2 m and roots allowed
    from 1 m, the near plane decides too. Each of those decides some windows alone."""
    import dataclasses

    from mocap_pipeline.loader.view_project import Projected, project

    camera = dataclasses.replace(H36M.cameras[0], k=np.array(k))
    rig = Rig("one", [camera], H36M.region)
    settings = ViewRule("in_view", "view", margin_px=10.0, near_m=2.0,
                        root_depth_m=(1.0, 5.0))
    rng = np.random.default_rng(4)
    body = walk(0.6, 41, heading_rad=math.pi / 2) / 2       # a 0.86 m figure, 0.3 m walk
    body = body - body[:1, :1]                               # (41, 17, 3), root at 0
    n = 1200
    where = np.stack([rng.uniform(-3, 3, n), rng.uniform(-0.5, 1.2, n),
                      rng.uniform(0.3, 8.0, n)], -1)        # root, camera frame
    cam_frame = body[None] @ np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]]).T + where[:, None,
                                                                                    None]
    world = (cam_frame - camera.t) @ camera.R                 # back to the world frame
    tensors = RigTensors.of(rig, settings.margin_px, "cpu")
    planes = torch.as_tensor(world.transpose(3, 0, 1, 2).copy())   # (3, n, 41, 17)
    A = torch.as_tensor(camera.R).expand(n, 3, 3)
    b = torch.as_tensor(camera.t).expand(n, 3)
    fits = project(planes.reshape(3, n, -1), planes[..., 0].contiguous(), A, b,
                   torch.zeros(n, dtype=torch.long), tensors,
                   Projected.empty(n, 41 * 17, 41, planes), check=settings)
    visible = camera.visible(cam_frame, 10.0, 2.0)
    depth = cam_frame[:, :, 0, 2]
    in_range = (depth.min(1) >= 1.0) & (depth.max(1) <= 5.0)
    want = visible.all((1, 2)) & in_range
    assert fits.numpy().tolist() == want.tolist()
    assert 50 < want.sum() < n - 50
    # which test alone decides, per window (the reference's pieces)
    px, lin = camera.project(cam_frame), camera.project_linear(cam_frame)

    def inside(p):
        return ((p[..., 0] >= 10) & (p[..., 0] <= camera.width - 10) & (p[..., 1] >= 10)
                & (p[..., 1] <= camera.height - 10)).all((1, 2))

    front = (cam_frame[..., 2] > 2.0).all((1, 2))
    mono = camera.lens_monotonic(cam_frame).all((1, 2))
    alone = {"near": ~front & inside(lin) & inside(px) & mono & in_range,
             "depth": front & inside(lin) & inside(px) & mono & ~in_range,
             "lens": front & inside(lin) & (~inside(px) | ~mono) & in_range}
    assert alone["near"].any() and alone["depth"].any(), {k: v.sum() for k, v in alone.items()}
    if k[0] != -0.2:
        assert alone["lens"].any()
