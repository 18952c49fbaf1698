"""Placement of sequences in camera views, splitting, and projection of placed views."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap_pipeline.cameras import load_rig
from mocap_pipeline.config import PlacementConfig
from mocap_pipeline.placement import (
    Placement,
    apply_placement,
    joints_visible,
    place_sequence,
)
from mocap_pipeline.projection import project_view
from tests.test_cameras import stick_figure

H36M = load_rig("h36m")
MPI_TEST = load_rig("mpi_inf_3dhp")
MARGIN_PX, NEAR_M = 10.0, 0.5


def walk(length_m: float, frames: int, heading_rad: float = 0.0, start=(0.0, 0.0)) -> np.ndarray:
    """(frames, 17, 3) stick figure walking straight, feet at z = 0, world metres."""
    along = np.linspace(0.0, length_m, frames)
    path = np.stack([start[0] + along * np.cos(heading_rad),
                     start[1] + along * np.sin(heading_rad), np.zeros(frames)], axis=-1)
    sway = 0.05 * np.sin(np.linspace(0, 12 * np.pi, frames))[:, None, None]
    return stick_figure()[None] + path[:, None] + sway * np.array([1.0, 0.0, 0.0])


def settings_(**changes) -> PlacementConfig:
    return PlacementConfig(**{"margin_px": MARGIN_PX, "near_m": NEAR_M, **changes})


def offscreen_fraction(joints_world_m, camera) -> float:
    """Share of joints outside the image or behind the camera: the plain pinhole-plus-lens
    formula, written out here (not the library's visibility test)."""
    cam = joints_world_m @ camera.R.T + camera.t
    uv = camera.project(np.where(cam[..., 2:] > 1e-3, cam, [0.0, 0.0, 1.0]))
    inside = ((cam[..., 2] > 1e-3) & (uv[..., 0] >= 0) & (uv[..., 0] <= camera.width)
              & (uv[..., 1] >= 0) & (uv[..., 1] <= camera.height))
    return float(1.0 - inside.mean())


def assert_on_screen(joints, rig, result, margin=MARGIN_PX, near=NEAR_M):
    for placement in result.placements:
        joints_cam, joints_2d = project_view(joints, placement)
        camera = rig.camera(placement.camera_name)
        assert placement.camera is camera
        assert joints_cam.shape == (placement.num_frames, joints.shape[1], 3)
        assert np.all(joints_cam[..., 2] > near)
        assert np.all(joints_2d >= margin)
        assert np.all(joints_2d <= np.array([camera.width, camera.height]) - margin)


def test_standing_person_gets_distinct_views():
    joints = np.repeat(stick_figure()[None], 120, axis=0) + [30.0, -7.0, 0.0]  # far away
    result = place_sequence(joints, H36M, np.random.default_rng(0), settings_(),
                            views_per_sequence=4)
    assert result.skipped_reason is None
    assert len(result.placements) == 4 and result.clips == [(0, 120)]
    assert len({p.camera_name for p in result.placements}) == 4
    for p in result.placements:
        placed = apply_placement(joints, p)
        assert H36M.region.contains(placed[:, 0]).all()
        assert p.offset_m[2] == 0.0
    assert_on_screen(joints, H36M, result)


@pytest.mark.parametrize("rig", [H36M, MPI_TEST], ids=lambda r: r.name)
def test_long_walk_is_split_into_fitting_clips(rig):
    joints = walk(20.0, 1000, heading_rad=0.4)  # 20 m at 1 m/s, 50 Hz
    result = place_sequence(joints, rig, np.random.default_rng(1),
                            settings_(min_clip_frames=50), views_per_sequence=2)
    assert result.skipped_reason is None
    assert len(result.clips) > 1
    for start, stop in result.clips:
        assert stop - start >= 50
    starts = [c[0] for c in result.clips]
    assert starts == sorted(starts)
    covered = sum(stop - start for start, stop in result.clips)
    assert covered + result.dropped_frames == len(joints)
    assert_on_screen(joints, rig, result)


def test_a_clip_that_cannot_be_placed_is_halved_and_its_unplaceable_part_dropped():
    """Region rule: a 2 s walk whose last 50 frames float 30 m up (out of every view)
    fits the region, so it is one clip; placing it fails, so it is halved: [0, 100)
    places, [100, 200) is halved again, [100, 150) places and [150, 200) (no shorter
    split allowed) is dropped: 50 frames, every frame accounted for."""
    joints = walk(1.0, 200)
    joints[150:, :, 2] += 30.0
    result = place_sequence(joints, H36M, np.random.default_rng(3),
                            settings_(min_clip_frames=50, max_retries=6))
    assert result.clips == [(0, 100), (100, 150)]
    assert result.dropped_frames == 50 and result.skipped_reason is None
    assert [(p.frame_start, p.frame_stop) for p in result.placements] == result.clips
    assert_on_screen(joints, H36M, result)


def test_walk_that_cannot_fit_is_skipped_with_a_reason():
    joints = walk(20.0, 60)  # 20 m in 60 frames and no split may go below 60
    result = place_sequence(joints, H36M, np.random.default_rng(2),
                            PlacementConfig(min_clip_frames=60, max_retries=8))
    assert result.placements == [] and result.dropped_frames == 60
    assert "h36m" in result.skipped_reason and "60 frames" in result.skipped_reason


def test_giant_is_skipped():
    joints = np.repeat(stick_figure(40.0)[None], 10, axis=0)
    result = place_sequence(joints, H36M, np.random.default_rng(3), PlacementConfig(max_retries=4))
    assert result.skipped_reason and not result.placements


def test_bad_values_are_skipped_not_raised():
    joints = np.repeat(stick_figure()[None], 10, axis=0)
    joints[3, 2, 1] = np.nan
    assert "NaN" in place_sequence(joints, H36M, np.random.default_rng(0)).skipped_reason


def test_short_sequence_is_placed_whole():
    joints = np.repeat(stick_figure()[None], 5, axis=0)
    result = place_sequence(joints, H36M, np.random.default_rng(4),
                            PlacementConfig(min_clip_frames=81))
    assert result.clips == [(0, 5)]


def test_placement_is_deterministic_and_reproducible():
    joints = walk(6.0, 300, heading_rad=1.0)
    first = place_sequence(joints, H36M, np.random.default_rng(7), views_per_sequence=3)
    again = place_sequence(joints, H36M, np.random.default_rng(7), views_per_sequence=3)
    assert [p.to_dict() for p in first.placements] == [p.to_dict() for p in again.placements]
    for p in first.placements:
        restored = Placement.from_dict(p.to_dict(), H36M)
        assert restored.camera is p.camera
        a3, a2 = project_view(joints, p)
        b3, b2 = project_view(joints, restored)
        assert a3.tobytes() == b3.tobytes() and a2.tobytes() == b2.tobytes()


def test_placement_checks_its_frames():
    joints = np.repeat(stick_figure()[None], 4, axis=0)
    placement = Placement(H36M["S1/54138969"], 0.0, [0, 0, 0], 0, 4)
    with pytest.raises(ValueError, match="beyond"):
        apply_placement(joints[:2], placement)
    with pytest.raises(KeyError, match="no camera"):
        Placement.from_dict(dict(placement.to_dict(), camera_name="S1/nope"), H36M)


def test_placement_beats_raw_projection():
    # A person standing 3 m off the world origin, as AMASS sequences often do.
    joints = walk(2.0, 100, start=(2.5, 2.0))
    camera = H36M["S9/55011271"]
    raw = offscreen_fraction(joints, camera)  # raw AMASS coordinates through the camera
    result = place_sequence(joints, H36M, np.random.default_rng(5), views_per_sequence=4)
    placed = [offscreen_fraction(apply_placement(joints, p), p.camera)
              for p in result.placements]
    assert raw > 0.5 and max(placed) == 0.0


# ----------------------------------------------------------------- properties

finite = st.floats(-50.0, 50.0, allow_nan=False)


@settings(max_examples=40, deadline=None)
@given(yaw=st.floats(-10.0, 10.0), ox=finite, oy=finite,
       seed=st.integers(0, 2**32 - 1))
def test_placement_preserves_pairwise_distances(yaw, ox, oy, seed):
    joints = np.random.default_rng(seed).normal(size=(3, 6, 3))
    placed = apply_placement(joints, Placement(H36M[0], yaw, [ox, oy, 0.0], 0, 3))

    def distances(x):
        return np.linalg.norm(x[:, :, None] - x[:, None], axis=-1)

    np.testing.assert_allclose(distances(placed), distances(joints), atol=1e-9)
    np.testing.assert_allclose(placed[..., 2], joints[..., 2], atol=1e-12)  # floor kept


@settings(max_examples=25, deadline=None)
@given(length=st.floats(0.0, 12.0), heading=st.floats(-np.pi, np.pi),
       height=st.floats(1.0, 2.1), margin=st.floats(0.0, 60.0),
       frames=st.integers(20, 200), seed=st.integers(0, 2**32 - 1),
       rig_index=st.integers(0, 1))
def test_every_returned_placement_is_visible(length, heading, height, margin, frames, seed,
                                             rig_index):
    rig = (H36M, MPI_TEST)[rig_index]
    rng = np.random.default_rng(seed)
    joints = walk(length, frames, heading) * (height / 1.75) + [*rng.normal(0, 5, 2), 0.0]
    result = place_sequence(joints, rig, rng,
                            settings_(margin_px=margin, min_clip_frames=10, max_retries=16),
                            views_per_sequence=2)
    for p in result.placements:
        assert joints_visible(apply_placement(joints, p), rig.camera(p.camera_name),
                              margin, NEAR_M)
    assert_on_screen(joints, rig, result, margin=margin)


# ----------------------------------------------------------------- the view rule

VIEW = dict(method="view", min_root_depth_m=3.0, max_root_depth_m=10.0)


def pinhole_ok(points_world_m, camera, margin, near, depth_lo, depth_hi, root=0) -> bool:
    """The plain formula, written out: every point in front of the camera by near and
    inside the pinhole image by margin; the root's depth in [depth_lo, depth_hi]."""
    cam = points_world_m @ camera.R.T + camera.t
    z = cam[..., 2]
    if not np.all(z > near):
        return False
    u = camera.fx * cam[..., 0] / z + camera.cx
    v = camera.fy * cam[..., 1] / z + camera.cy
    inside = (u >= margin) & (u <= camera.width - margin) & (v >= margin) \
        & (v <= camera.height - margin)
    return bool(inside.all() and z[..., root].min() >= depth_lo
                and z[..., root].max() <= depth_hi)


@pytest.mark.parametrize("camera", [
    H36M["S5/58860488"], MPI_TEST["TS5-6/outdoor"],
    dataclasses.replace(MPI_TEST["TS5-6/outdoor"], fy=1100.0, cy=250.0),
    dataclasses.replace(MPI_TEST["TS5-6/outdoor"], fy=1100.0, cy=830.0)],
    ids=["1000x1002", "1920x1080", "fy-not-fx-high-cy", "fy-not-fx-low-cy"])
@pytest.mark.parametrize("yaw", [0.3, 2.0])
def test_offset_polygon_is_where_the_plain_pinhole_check_holds(yaw, camera):
    """Also on a wide image (1920 x 1080) and with fy far from fx: each image bound uses
    its own side, focal length and principal point."""
    from mocap_pipeline.placement import yaw_matrix
    from mocap_pipeline.view_offsets import ViewBounds, half_planes, polygon

    joints = walk(3.0, 40, heading_rad=0.7, start=(4.0, -2.0))
    bounds = ViewBounds(MARGIN_PX, NEAR_M, 3.0, 8.0)
    normals, b = half_planes(joints, yaw_matrix(yaw)[None], 0, camera, bounds)
    poly = polygon(normals, b[0])
    assert len(poly) >= 3
    turned = joints @ yaw_matrix(yaw).T
    rng = np.random.default_rng(0)
    centre = poly.mean(0)
    offsets = centre + rng.uniform(-6.0, 6.0, size=(300, 2))
    inside = np.all(offsets @ normals.T <= b[0], axis=1)
    plain = [pinhole_ok(turned + [o[0], o[1], 0.0], camera, MARGIN_PX, NEAR_M, 3.0, 8.0)
             for o in offsets]
    assert inside.any() and not inside.all()
    np.testing.assert_array_equal(inside, plain)
    for vertex in poly:  # the vertices are on the boundary: inside up to rounding
        assert np.all(normals @ vertex <= b[0] + 1e-6)


def test_offsets_are_drawn_uniformly_from_the_polygon():
    """Samples of the quadrilateral (0, 0), (4, 0), (4, 2), (0, 4) (area 12) all lie in
    it, and their mean is its centroid (16/9, 14/9): by hand, the 4 x 2 rectangle (area 8,
    centroid (2, 1)) plus the triangle above it (area 4, centroid (4/3, 8/3)). Tolerance:
    about 4 standard errors of a mean of 4000 draws (spread about 1 m)."""
    from mocap_pipeline.view_offsets import sample

    quad = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 2.0], [0.0, 4.0]])
    rng = np.random.default_rng(0)
    points = np.array([sample(quad, rng) for _ in range(4000)])
    x, y = points[:, 0], points[:, 1]
    assert np.all((x >= -1e-12) & (x <= 4 + 1e-12) & (y >= -1e-12))
    assert np.all(y <= 4 - x / 2 + 1e-12)   # below the edge (4, 2) - (0, 4)
    np.testing.assert_allclose(points.mean(0), [16 / 9, 14 / 9], atol=0.06)
    # and the triangle over the rectangle gets its share of the area: a third
    assert np.mean(y > 2) == pytest.approx(1 / 3, abs=0.03)


def two_camera_rig():
    from mocap_pipeline.cameras import Rig

    return Rig("two", [H36M["S1/54138969"], H36M["S1/55011271"]], H36M.region)


@pytest.mark.parametrize("method", ["region", "view"])
def test_the_views_of_a_clip_use_distinct_cameras_while_any_are_left(method):
    """Two views of one clip on a two-camera rig: always both cameras, whatever the seed."""
    rig = two_camera_rig()
    joints = walk(1.0, 60, heading_rad=0.3)
    extra = VIEW if method == "view" else {}
    for seed in range(8):
        result = place_sequence(joints, rig, np.random.default_rng(seed), settings_(**extra),
                                views_per_sequence=2)
        assert result.clips == [(0, 60)], seed
        assert sorted(p.camera_name for p in result.placements) == sorted(rig.names), seed
    # more views than cameras: the cameras are used again
    result = place_sequence(joints, rig, np.random.default_rng(0), settings_(**extra),
                            views_per_sequence=3)
    names = [p.camera_name for p in result.placements]
    assert len(names) == 3 and set(names) == set(rig.names)
    thirds = {place_sequence(joints, rig, np.random.default_rng(seed), settings_(**extra),
                             views_per_sequence=3).placements[2].camera_name
              for seed in range(8)}
    assert thirds == set(rig.names)   # then drawn from the whole rig again


def test_the_root_may_leave_the_region_by_the_slack_and_no_more():
    """On a 0.5 m x 0.5 m region with root_slack_m = 1 the root may use a 2.5 m square,
    centred where the trajectory's centre stands (inside the region): a straight 2.3 m walk
    (longer than the region's 0.71 m diagonal), then 60 frames standing at its end, is
    placed whole at any yaw, its path's centre (the middle of its bounding box, not the
    mean position, which is 0.6 m from it) in the region and every root position within
    1 m of the region; with 0.5 m of slack (a 1.5 m square) it no longer fits whole."""
    from mocap_pipeline.cameras import Region, Rig

    centre = H36M.region.centre_m[:2]
    small = Region(centre[0] + np.array([-0.25, 0.25]), centre[1] + np.array([-0.25, 0.25]))
    rig = Rig("small", H36M.cameras, small)
    walking = walk(2.3, 60, heading_rad=0.9)
    joints = np.concatenate([walking, np.repeat(walking[-1:], 60, axis=0)])
    for seed in range(4):
        result = place_sequence(joints, rig, np.random.default_rng(seed),
                                settings_(root_slack_m=1.0), views_per_sequence=2)
        assert result.clips == [(0, 120)] and len(result.placements) == 2, seed
        for p in result.placements:
            root = apply_placement(joints, p)[:, 0, :2]
            mid = (root.min(0) + root.max(0)) / 2
            assert small.contains(mid), (seed, mid)
            assert np.all(root >= small.lo_m - 1.0 - 1e-9) and np.all(
                root <= small.hi_m + 1.0 + 1e-9), seed
            assert not small.contains(root).all()   # it does use the slack
    tight = place_sequence(joints, rig, np.random.default_rng(0),
                           settings_(root_slack_m=0.5, min_clip_frames=30))
    assert tight.clips != [(0, 120)]


def test_view_rule_keeps_a_long_walk_in_longer_clips():
    joints = walk(26.0, 1000, heading_rad=0.4)  # 26 m at 1.3 m/s, 50 Hz
    region = place_sequence(joints, H36M, np.random.default_rng(1), settings_(),
                            views_per_sequence=2)
    view = place_sequence(joints, H36M, np.random.default_rng(1), settings_(**VIEW),
                          views_per_sequence=2)
    assert view.skipped_reason is None and view.dropped_frames == 0
    assert len(view.clips) < len(region.clips)
    assert min(b - a for a, b in view.clips) >= 81
    assert_on_screen(joints, H36M, view)
    for p in view.placements:
        depth = p.camera.world_to_camera(apply_placement(joints, p)[:, 0])[:, 2]
        assert depth.min() >= 3.0 and depth.max() <= 10.0
    placed_root = np.concatenate([apply_placement(joints, p)[:, 0] for p in view.placements])
    assert not H36M.region.contains(placed_root).all()  # it did leave the region
    again = place_sequence(joints, H36M, np.random.default_rng(1), settings_(**VIEW),
                           views_per_sequence=2)
    assert [p.to_dict() for p in again.placements] == [p.to_dict() for p in view.placements]


def test_view_rule_skips_what_cannot_fit_the_depth_range():
    joints = np.repeat(stick_figure()[None], 100, axis=0)
    # a 1.75 m person cannot fill the H36M image from within 1.2 m of the camera
    result = place_sequence(joints, H36M, np.random.default_rng(0),
                            settings_(method="view", min_root_depth_m=0.6,
                                      max_root_depth_m=1.2, max_retries=4))
    assert not result.placements and "h36m" in result.skipped_reason
    assert result.dropped_frames == 100


@settings(max_examples=10, deadline=None)
@given(length=st.floats(0.0, 15.0), heading=st.floats(-np.pi, np.pi),
       margin=st.floats(0.0, 60.0), frames=st.integers(20, 300),
       seed=st.integers(0, 2**32 - 1), rig_index=st.integers(0, 1))
def test_every_view_rule_placement_is_visible(length, heading, margin, frames, seed,
                                              rig_index):
    rig = (H36M, MPI_TEST)[rig_index]
    rng = np.random.default_rng(seed)
    joints = walk(length, frames, heading) + [*rng.normal(0, 5, 2), 0.0]
    result = place_sequence(joints, rig, rng,
                            settings_(margin_px=margin, min_clip_frames=10, **VIEW),
                            views_per_sequence=2)
    for p in result.placements:
        placed = apply_placement(joints, p)
        assert joints_visible(placed, p.camera, margin, NEAR_M)
        depth = p.camera.world_to_camera(placed[:, 0])[:, 2]
        assert depth.min() >= 3.0 and depth.max() <= 10.0
    assert_on_screen(joints, rig, result, margin=margin)


@pytest.mark.parametrize("block, key", [
    ("{method: nearby}", "placement.method"),
    ("{method: view, min_root_depth_m: 5.0, max_root_depth_m: 4.0}",
     "placement.min_root_depth_m"),
    ("{max_root_depth_m: -1.0}", "placement.max_root_depth_m"),
])
def test_bad_view_settings_name_the_key(tmp_path, block, key):
    from mocap_pipeline.config import load_config
    from mocap_pipeline.errors import ConfigError

    path = tmp_path / "p.yaml"
    path.write_text(f"placement: {block}\n")
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(path)


def test_the_long_demo_config_reads_the_long_archive_with_view_placement(tmp_path):
    from mocap_pipeline.cli import demo_config_text
    from mocap_pipeline.config import load_config

    path = tmp_path / "demo_long.yaml"
    path.write_text(demo_config_text("hdf5", long=True))
    cfg = load_config(path)
    assert cfg.placement.method == "view" and cfg.format == "hdf5"
    assert Path(cfg.input) == tmp_path / "amass_long"
    assert Path(cfg.output) == tmp_path / "corpus_long"
