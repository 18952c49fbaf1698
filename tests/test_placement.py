"""Placement of sequences in camera views, splitting, and projection of placed views."""

from __future__ import annotations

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
