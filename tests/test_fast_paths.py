"""The conversion's fast paths against the slow obvious ones they replace (issue 21).

The corpus is a pure function of the config and the input bytes, so every fast path that
feeds it must give the reference's bits (or, where it only decides, the reference's
decision): a whole corpus made with the reference code swapped back in is compared byte
for byte, and each fast piece is compared with its reference on inputs built to reach
its edge cases.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from mocap_pipeline import placement, resample, view_offsets
from mocap_pipeline.cameras import load_rig
from mocap_pipeline.config import PlacementConfig, load_config
from mocap_pipeline.convert import ViewConverter
from mocap_pipeline.corpus_folder import write_shard_file
from mocap_pipeline.placement import Projection, joints_visible, yaw_matrix
from mocap_pipeline.projection import project_view
from mocap_pipeline.runner import run
from mocap_pipeline.sources.amass import list_archive
from mocap_pipeline.synthetic import write_archive
from mocap_pipeline.view_offsets import (
    DOES_NOT_FIT,
    FITS,
    UNDECIDED,
    ViewBounds,
    depth_feasible,
    half_planes,
    inradius_bounds,
    polygon,
)
from tests.test_placement import walk

H36M = load_rig("h36m")
MPI_TEST = load_rig("mpi_inf_3dhp")
VIEW = dict(method="view", min_root_depth_m=3.0, max_root_depth_m=10.0)


# ------------------------------------------------------------------ the whole corpus


def _old_pick_target(coarse_turned, box, camera, rng, search):
    """``placement._pick_target`` as it was: every candidate through ``Camera.visible``."""
    settings = search.settings
    targets = rng.uniform(box[0], box[1], size=(search.candidates, 2))
    moved = coarse_turned[None] + np.pad(targets, ((0, 0), (0, 1)))[:, None]
    ok = camera.visible(camera.world_to_camera(moved), settings.margin_px,
                        settings.near_m).all(axis=1)
    return targets[int(np.argmax(ok))] if ok.any() else None


def _old_check(placed_m, camera, margin_px, near_m):
    """The old exact check; the view is projected again, by ``project_view``, later."""
    if not joints_visible(placed_m, camera, margin_px, near_m):
        return None
    return Projection(np.zeros(0, np.float32), np.zeros(0, np.float32))


def _old_clip(self, motion, joints, p, span, view, projected):
    """``ViewConverter._clip`` as it was: the placed joints projected by project_view."""
    j3d, j2d = project_view(joints, p)
    return ViewConverter._fast_clip(self, motion, joints, p, span, view,
                                    Projection(j3d.astype(np.float32),
                                               j2d.astype(np.float32)))


def _old_fitting(points, camera, yaws, search, room_m=0.0):
    fits = np.zeros(len(yaws), dtype=bool)
    fits[placement._fitting_yaws_reference(points, camera, yaws, search, room_m=room_m)] = True
    return fits


@pytest.fixture
def reference_code(monkeypatch):
    """Swap the slow obvious implementations back in, for the length of one test."""
    monkeypatch.setattr(resample, "slerp_axis_angle", resample.slerp_axis_angle_reference)
    monkeypatch.setattr(placement, "_view_clips", placement._view_clips_reference)
    monkeypatch.setattr(placement, "_fitting", _old_fitting)
    monkeypatch.setattr(placement, "_pick_target", _old_pick_target)
    monkeypatch.setattr(placement, "_checked_projection", _old_check)
    monkeypatch.setattr(view_offsets, "_clip", view_offsets._clip_reference)
    monkeypatch.setattr(view_offsets, "column_min", lambda values: values.min(axis=0))
    monkeypatch.setattr(placement, "sample", view_offsets.sample_reference)
    monkeypatch.setattr(ViewConverter, "_fast_clip", ViewConverter._clip, raising=False)
    monkeypatch.setattr(ViewConverter, "_clip", _old_clip)


CORPUS = """
input: amass
body_models: models
output: {name}
regressor: {joints}
joint_set: {joints}
fps: {fps}
splits: amass
rig: {rig}
views_per_sequence: 2
placement: {placement}
shard_frames: 1500
seed: 3
"""


@pytest.fixture(scope="module")
def small_archive(tmp_path_factory, model_dir) -> Path:
    """Four sequences of 7 s (60, 100 and 120 Hz walks, runs, turns) and the models."""
    root = tmp_path_factory.mktemp("fast")
    write_archive(root / "amass", 4, 7.0, seed=11)
    (root / "models").symlink_to(model_dir, target_is_directory=True)
    return root


def _config(root: Path, name: str, **fields):
    values = {"joints": "h36m17", "fps": 50.0, "rig": "h36m", **fields}
    (root / f"{name}.yaml").write_text(CORPUS.format(name=name, **values))
    return load_config(root / f"{name}.yaml")


def _run_shards(cfg) -> dict[str, bytes]:
    result = run(cfg, workers=1, progress=False, overwrite=True, force=True)
    assert result.manifest["totals"]["clips"] > 0
    return {p.name: p.read_bytes() for p in sorted(Path(cfg.output).glob("shard-*"))}


def _converted_shard(converter, root: Path, path: Path) -> bytes:
    """Every input of the archive through one converter, as one shard's bytes."""
    clips = []
    for rel in sorted(list_archive(root)):
        clips.extend(converter.convert(root, rel)[0])
    assert clips
    write_shard_file(path, clips, "parquet", converter.joint_set, {"task": "t"})
    return path.read_bytes()


def test_a_corpus_is_byte_for_byte_the_reference_codes(small_archive, request):
    """The shipped view rule: a whole run (plan, shards) through the fast code and
    through the reference code (``reference_code``) gives the same shard files."""
    fast = _run_shards(_config(small_archive, "fast", placement=str(VIEW)))
    request.getfixturevalue("reference_code")  # the reference from here to the test's end
    slow = _run_shards(_config(small_archive, "slow", placement=str(VIEW)))
    assert fast.keys() == slow.keys() and len(fast) >= 2
    for shard, data in fast.items():
        assert data == slow[shard], shard


@pytest.mark.parametrize("rule", [
    dict(placement="{method: region}"),
    dict(placement=str(dict(VIEW, margin_px=40.0)), rig="mpi_inf_3dhp",
         joints="mpi_inf_3dhp17", fps=25.0)],
    ids=["region", "view-3dhp-opencv"])
def test_shards_are_byte_for_byte_the_reference_codes(small_archive, rule, request,
                                                      tmp_path):
    """The region rule, and the view rule through lenses of the OpenCV model at 25 Hz:
    the archive's clips through one converter with the fast code, then with the
    reference code, written as shards, are the same bytes."""
    converter = ViewConverter(_config(small_archive, "shard", **rule))
    fast = _converted_shard(converter, small_archive / "amass", tmp_path / "fast.parquet")
    request.getfixturevalue("reference_code")
    slow = _converted_shard(converter, small_archive / "amass", tmp_path / "slow.parquet")
    assert fast == slow


# ------------------------------------------------------------------ fit decisions


def _reference_decision(normals, b) -> bool:
    return bool(depth_feasible(b)) and len(polygon(normals, b)) >= 3


def _camera_normals(camera, margin_px=12.0) -> tuple[np.ndarray, np.ndarray]:
    """A camera's normals and the b of a turned walk, the fit test's rows."""
    joints = walk(2.0, 30, heading_rad=0.4, start=(1.0, 3.0))
    turns = np.stack([yaw_matrix(y) for y in np.linspace(-math.pi, math.pi, 12)])
    return half_planes(joints, turns, 0, camera, ViewBounds(margin_px, 0.5, 3.0, 10.0))


@pytest.mark.parametrize("camera", [H36M["S1/54138969"], H36M["S9/60457274"],
                                    MPI_TEST["TS5-6/outdoor"]], ids=["h36m", "h36m-S9",
                                                                     "3dhp"])
def test_inradius_decisions_are_the_polygons(camera):
    """Decided answers equal the polygon's, over b moved so the polygon runs from clearly
    empty through a sliver to wide; few are left undecided."""
    normals, b = _camera_normals(camera)
    rng = np.random.default_rng(0)
    shifts = np.concatenate([rng.uniform(-3.0, 3.0, size=(400, 7)),
                             rng.normal(0, 1e-5, size=(200, 7))])
    many = (b[rng.integers(len(b), size=len(shifts))] + shifts)
    decided = inradius_bounds(normals).decisions(many)
    reference = np.array([_reference_decision(normals, row) for row in many])
    assert set(np.unique(decided)) <= {FITS, DOES_NOT_FIT, UNDECIDED}
    assert np.array_equal(decided[decided != UNDECIDED] == FITS, reference[decided != UNDECIDED])
    assert (decided == FITS).sum() > 50 and (decided == DOES_NOT_FIT).sum() > 50
    # few are left undecided (where they are: test_inradius_decisions_at_the_edge)
    assert (decided == UNDECIDED).mean() < 0.05


@pytest.mark.parametrize("camera", [H36M["S5/58860488"], MPI_TEST["TS1-4/camera8"]],
                         ids=["h36m", "3dhp"])
def test_inradius_decisions_at_the_edge(camera):
    """Polygons moved to an inradius of a few micrometres either side of zero (every side
    moved by the same distance moves the inradius by as much): clear of CLEAR_M the
    bounds decide as the polygon does, inside it they leave the decision undecided."""
    normals, b = _camera_normals(camera)
    bounds = inradius_bounds(normals)
    lengths = np.linalg.norm(normals, axis=1)
    radius = bounds.lower_m(b)
    wide = radius > 0.05
    assert wide.sum() >= 3
    np.testing.assert_allclose(bounds.upper_m(b)[wide], radius[wide], atol=1e-9)
    for target in (-1e-5, -2e-6, -5e-7, -1e-7, 1e-7, 5e-7, 2e-6, 1e-5):
        moved = b[wide] - (radius[wide] - target)[:, None] * lengths
        decided = bounds.decisions(moved)
        reference = np.array([_reference_decision(normals, row) for row in moved])
        assert np.all(reference == (target > 0))
        expected = UNDECIDED if abs(target) < view_offsets.CLEAR_M else \
            (FITS if target > 0 else DOES_NOT_FIT)
        assert np.all(decided == expected), target


def test_inradius_bounds_bracket_the_exact_inradius():
    """On a square and a triangle whose inradii are known by hand: the square of side
    2 m (r = 1) and the right triangle with legs 3 and 4 m (r = (3 + 4 - 5) / 2 = 1)."""
    square = np.array([[1.0, 0.0], [1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0],
                       [0.0, 1.0], [0.0, -1.0]])
    b_square = np.array([[1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]])
    bounds = inradius_bounds(square)
    assert bounds.lower_m(b_square)[0] == pytest.approx(1.0, abs=1e-9)
    assert bounds.upper_m(b_square)[0] == pytest.approx(1.0, abs=1e-9)
    # x >= 0, y >= 0, 4 x + 3 y <= 12 (the hypotenuse), the rest far away
    hyp = np.array([4.0, 3.0]) / 5.0
    triangle = np.array([[-1.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], hyp,
                         [0.0, 1.0], [-0.6, 0.8]])
    b_triangle = np.array([[0.0, 0.0, 100.0, 0.0, 12.0 / 5.0, 100.0, 100.0]])
    bounds = inradius_bounds(triangle)
    assert bounds.lower_m(b_triangle)[0] == pytest.approx(1.0, abs=1e-9)
    assert bounds.upper_m(b_triangle)[0] == pytest.approx(1.0, abs=1e-9)
    # every side moved in by 1.1 m (the normals are unit): nothing is left; by 0.9 m: a
    # disc of 0.1 m is
    assert bounds.decisions(b_triangle - 1.1)[0] == DOES_NOT_FIT
    assert bounds.decisions(b_triangle - 0.9)[0] == FITS


def _blind_first(rig):
    """The rig with a first camera looking at the sky (it never fits anything), so the
    answers come from the other cameras."""
    up = dataclasses.replace(rig.cameras[0], R=np.array([[1.0, 0, 0], [0, 0, 1.0],
                                                         [0, -1.0, 0]]))
    return dataclasses.replace(rig, cameras=[up, *rig.cameras])


def _search(**changes) -> placement._Search:
    settings = PlacementConfig(margin_px=10.0, near_m=0.5, **{**VIEW, **changes})
    return placement._Search(settings, 0, 8)


@pytest.mark.parametrize("rig", [H36M, MPI_TEST, _blind_first(MPI_TEST)],
                         ids=["h36m", "3dhp", "3dhp-blind-first"])
def test_fit_tests_are_the_references(rig):
    """``_fits`` and ``_fitting`` (all (camera, yaw) pairs at once, the reference asked
    only where undecided) answer as the obvious camera-by-camera polygon test, on walks
    from too long to fit to easily fitting (closely spaced lengths around the longest
    that fits), in every direction."""
    search = _search()
    rng = np.random.default_rng(1)
    answers = []
    lengths = np.concatenate([rng.uniform(0.0, 14.0, 8), np.linspace(4.0, 9.0, 10)])
    for length, heading in zip(lengths, rng.uniform(-3, 3, len(lengths)), strict=True):
        joints = walk(length, 160, heading) + [*rng.normal(0, 3, 2), 0.0]
        for stop in (81, 120, 160):
            fast = placement._fits(joints, 0, stop, rig, search)
            assert fast == placement._fits_reference(joints, 0, stop, rig, search)
            answers.append(fast)
        points = joints[placement._fit_frames(0, 160)]
        yaws = placement._grid_yaws(joints[:, 0, :2], rig.cameras[-1], 0.7)
        expected = np.zeros(len(yaws), dtype=bool)
        expected[placement._fitting_yaws_reference(points, rig.cameras[-1], yaws,
                                                   search)] = True
        assert np.array_equal(placement._fitting(points, rig.cameras[-1], yaws, search),
                              expected)
    assert any(answers) and not all(answers)


def test_the_clip_search_is_the_references():
    """``_view_clips`` (tests asked ahead, memoised) cuts as the one-at-a-time search,
    for walks that fit whole, that need doubling and bisection, and that skip starts."""
    search = _search(min_clip_frames=40)
    for length, frames in ((3.0, 300), (30.0, 900), (80.0, 700)):
        joints = walk(length, frames, heading_rad=0.3)
        assert placement._view_clips(joints, H36M, search, 40) == \
            placement._view_clips_reference(joints, H36M, search, 40)


# ------------------------------------------------------------------ bit-for-bit pieces


def test_polygon_clipping_is_bit_for_bit_the_reference():
    rng = np.random.default_rng(2)
    for trial in range(300):
        normals, b = rng.normal(size=(7, 2)), rng.normal(size=7) * 3
        if trial % 3 == 0:  # the depth rows' layout: two equal normals, one opposite
            normals[1], normals[2] = normals[0], -normals[0]
        fast = slow = np.array([[-1e4, -1e4], [1e4, -1e4], [1e4, 1e4], [-1e4, 1e4]])
        for k, (a, limit) in enumerate(zip(normals, b, strict=True)):
            if len(slow) == 0:
                break
            if (trial + k) % 4 == 0:  # a line through a vertex: a side value exactly 0
                limit = (slow @ a)[trial % len(slow)]
            fast = view_offsets._clip(fast, a, float(limit))
            slow = view_offsets._clip_reference(slow, a, float(limit))
            assert fast.shape == slow.shape and np.array_equal(fast, slow)


def test_column_min_is_the_minimum():
    rng = np.random.default_rng(3)
    for rows in (1, 2, 3, 7, 64, 817):
        values = rng.normal(size=(rows, 5))
        assert np.array_equal(view_offsets.column_min(values), values.min(axis=0))


def test_polygon_samples_are_bit_for_bit_the_reference():
    """``sample`` draws the reference's point from the same generator state, for
    polygons of 3 to 7 vertices anywhere on the floor."""
    rng = np.random.default_rng(5)
    for _ in range(300):
        count = int(rng.integers(3, 8))
        angles = np.sort(rng.uniform(0.0, 2 * math.pi, count))
        radii = rng.uniform(0.1, 5.0, count)
        poly = np.stack([radii * np.cos(angles), radii * np.sin(angles)], axis=1) + \
            rng.normal(0.0, 3.0, 2)
        seed = int(rng.integers(2**32))
        assert _same_bits(view_offsets.sample(poly, np.random.default_rng(seed)),
                          view_offsets.sample_reference(poly, np.random.default_rng(seed)))


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and \
        np.array_equal(a.view(np.uint8), b.view(np.uint8))


@pytest.mark.parametrize("rates", [(120.0, 50.0), (100.0, 50.0), (60.0, 50.0),
                                   (59.94, 25.0), (50.0, 120.0)])
def test_slerp_is_bit_for_bit_the_reference(rates):
    """Random poses of every size of angle (0, 1e-9 rad: the Taylor branches; near pi;
    beyond pi), repeated frames (sin theta = 0) and sign flips (the short way)."""
    rng = np.random.default_rng(4)
    scale = rng.choice([0.0, 1e-9, 1e-7, 1e-3, 0.5, 3.1, 3.14159265, 6.0], size=(1, 60))
    poses = rng.normal(size=(301, 60)) * scale
    poses[10:20] = poses[9]
    poses[30:40:2] = -poses[31:41:2]
    poses[48:62, 3:9] = -0.0  # on-frame quaternions with -0 components
    pos = resample.sample_positions(len(poses), *rates)
    assert _same_bits(resample.slerp_axis_angle(poses, pos),
                      resample.slerp_axis_angle_reference(poses, pos))


@pytest.mark.parametrize("camera", [H36M["S1/54138969"], MPI_TEST["TS1-4/camera8"],
                                    dataclasses.replace(H36M["S1/54138969"],
                                                        k=np.array([-2.0, 3.0, -4.0]))],
                         ids=["h36m", "3dhp-opencv", "folding-lens"])
def test_visible_pixels_are_visible_and_project(camera):
    """Points in front, behind, at the border and far off-axis; a lens whose polynomial
    folds back inside the image (its monotonic test then runs)."""
    rng = np.random.default_rng(5)
    points = rng.normal(size=(4000, 3)) * [3.0, 3.0, 4.0] + [0.0, 0.0, 3.0]
    for margin in (0.0, 10.0):
        ok, pixels = camera.visible_pixels(points, margin, 0.5)
        assert np.array_equal(ok, camera.visible(points, margin, 0.5))
        assert not camera.pinhole_visible(points, margin, 0.5)[~ok].all()
        assert np.all(camera.pinhole_visible(points, margin, 0.5)[ok])
        front = points[points[:, 2] > 0.5]
        assert _same_bits(camera.visible_pixels(front, margin, 0.5)[1],
                          camera.project(front))
        assert 0 < ok.mean() < 1
    if camera.k[0] == -2.0:
        assert not camera.monotonic_in_image(10.0)
    else:
        assert camera.monotonic_in_image(10.0)


@pytest.mark.parametrize("camera", [H36M["S1/54138969"],
                                    dataclasses.replace(H36M["S1/54138969"],
                                                        k=np.array([0.4, -0.6, 0.3]))],
                         ids=["h36m", "strong-lens"])
def test_region_candidates_are_the_old_choice(camera):
    """``_pick_target`` (pinhole test for all candidates, lens test in order) picks the
    old choice (every candidate through ``Camera.visible``, the first that passes), the
    random draws alike; also where the lens pushes joints out that the pinhole keeps."""
    # 4 candidates in a 10 m box: every outcome occurs (none fits, the first, a later one)
    search = placement._Search(PlacementConfig(margin_px=10.0, near_m=0.5), 0, 4)
    picked = set()
    for seed in range(60):
        rng = np.random.default_rng(seed)
        coarse = (walk(rng.uniform(0, 2), 16) @ yaw_matrix(rng.uniform(-3, 3)).T).reshape(-1, 3)
        box = (np.array([-5.0, -5.0]), np.array([5.0, 5.0]))
        fast = placement._pick_target(coarse, box, camera, np.random.default_rng(seed), search)
        slow = _old_pick_target(coarse, box, camera, np.random.default_rng(seed), search)
        assert (fast is None) == (slow is None) and (fast is None or np.array_equal(fast, slow))
        first = np.random.default_rng(seed).uniform(box[0], box[1], size=2)
        picked.add("none" if fast is None else "first" if np.array_equal(fast, first)
                   else "later")
    assert picked == {"none", "first", "later"}


def test_a_placements_projection_is_project_views():
    """The Projection placement keeps is ``project_view`` of its placement, in float32."""
    joints = walk(4.0, 200, heading_rad=1.1)
    for method in ("region", "view"):
        result = placement.place_sequence(
            joints, H36M, np.random.default_rng(6),
            PlacementConfig(margin_px=10.0, near_m=0.5, **(VIEW if method == "view" else {})),
            views_per_sequence=3)
        assert len(result.placements) == len(result.projections) >= 3
        for p, projected in zip(result.placements, result.projections, strict=True):
            j3d, j2d = project_view(joints, p)
            assert _same_bits(projected.joints_3d_camera, j3d.astype(np.float32))
            assert _same_bits(projected.joints_2d, j2d.astype(np.float32))


def test_parsed_yaml_is_a_fresh_copy_each_time(tmp_path):
    """The parse cache hands out copies: a caller that edits what it got does not change
    what the next caller reads."""
    from mocap_pipeline.strict_yaml import read_mapping

    path = tmp_path / "a.yaml"
    path.write_text("cameras: [{name: a, size: [1, 2]}]\n")
    first = read_mapping(path)
    first["cameras"][0]["size"].append(3)
    first["extra"] = 1
    assert read_mapping(path) == {"cameras": [{"name": "a", "size": [1, 2]}]}
    path.write_text("cameras: []\n")
    assert read_mapping(path) == {"cameras": []}
