"""Camera model, projection oracles, frames, normalisation, rigs and calibration files."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from mocap_pipeline.cameras import (
    Camera,
    Region,
    derive_region,
    load_rig,
    mirror_points,
    normalize_pixels,
    project_batch,
    project_torch,
    stack_cameras,
    world_to_camera_batch,
)
from mocap_pipeline.convert import load_pipeline_rig
from mocap_pipeline.errors import BadInput, ConfigError
from mocap_pipeline.sources.mpi_inf_3dhp import Y_UP_TO_Z_UP, read_3dhp_calibration, training_rig

# The published Human3.6M calibration, kept as test data in the repository.
H36M_JSON = Path(__file__).resolve().parent / "data" / "h36m_cameras.json"
H36M = load_rig("h36m")
MPI_TEST = load_rig("mpi_inf_3dhp")


def stick_figure(height_m: float = 1.75) -> np.ndarray:
    """(17, 3) standing person in Human3.6M joint order, feet at z = 0, facing -y, metres."""
    joints = np.array([
        [0.0, 0.0, 0.95], [-0.1, 0.0, 0.93], [-0.1, 0.0, 0.5], [-0.1, 0.0, 0.08],
        [0.1, 0.0, 0.93], [0.1, 0.0, 0.5], [0.1, 0.0, 0.08], [0.0, 0.0, 1.2],
        [0.0, 0.0, 1.45], [0.0, -0.05, 1.55], [0.0, 0.0, 1.75], [0.18, 0.0, 1.42],
        [0.22, 0.0, 1.15], [0.24, 0.0, 0.9], [-0.18, 0.0, 1.42], [-0.22, 0.0, 1.15],
        [-0.24, 0.0, 0.9]])
    joints[:, 2] -= joints[:, 2].min() - 0.0  # feet (ankles) touch the floor
    return joints * (height_m / joints[:, 2].max())


def points_in_view(camera: Camera, count: int, seed: int = 0) -> np.ndarray:
    """(count, 3) world points 2 to 8 m in front of the camera, inside its field of view."""
    rng = np.random.default_rng(seed)
    depth = rng.uniform(2.0, 8.0, count)
    u = rng.uniform(0, camera.width, count)
    v = rng.uniform(0, camera.height, count)
    cam = np.stack([(u - camera.cx) / camera.fx * depth, (v - camera.cy) / camera.fy * depth,
                    depth], axis=-1)
    return camera.camera_to_world(cam)


def without_distortion(camera: Camera) -> Camera:
    return dataclasses.replace(camera, k=np.zeros(3), p=np.zeros(2))


def intrinsic_matrix(camera: Camera) -> np.ndarray:
    return np.array([[camera.fx, 0, camera.cx], [0, camera.fy, camera.cy], [0, 0, 1.0]])


# ----------------------------------------------------------------- projection oracles


@pytest.mark.parametrize("index", [0, 5, 14, 27])
def test_pinhole_matches_opencv(index):
    camera = without_distortion(H36M[index])
    world = points_in_view(camera, 200, seed=index)
    rvec, _ = cv2.Rodrigues(camera.R)
    expected, _ = cv2.projectPoints(world.reshape(-1, 1, 3), rvec, camera.t,
                                    intrinsic_matrix(camera), np.zeros(5))
    np.testing.assert_allclose(camera.project(camera.world_to_camera(world)),
                               expected.reshape(-1, 2), atol=1e-6, rtol=0)
    np.testing.assert_allclose(camera.project_linear(camera.world_to_camera(world)),
                               expected.reshape(-1, 2), atol=1e-6, rtol=0)


def test_opencv_model_matches_opencv():
    camera = MPI_TEST["TS5-6/outdoor"]
    world = points_in_view(camera, 200, seed=3)
    rvec, _ = cv2.Rodrigues(camera.R)
    k1, k2, k3 = camera.k
    p1, p2 = camera.p
    expected, _ = cv2.projectPoints(world.reshape(-1, 1, 3), rvec, camera.t,
                                    intrinsic_matrix(camera), np.array([k1, k2, p1, p2, k3]))
    np.testing.assert_allclose(camera.project_world(world), expected.reshape(-1, 2),
                               atol=1e-6, rtol=0)


def h36m_formula_loop(points_camera: np.ndarray, camera: Camera) -> np.ndarray:
    """The written Human3.6M model, one point at a time in plain Python floats."""
    k1, k2, k3 = (float(v) for v in camera.k)
    p1, p2 = (float(v) for v in camera.p)
    out = []
    for X, Y, Z in points_camera.tolist():
        x, y = X / Z, Y / Z
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
        tan = p1 * x + p2 * y
        xd = x * (radial + tan) + p1 * r2
        yd = y * (radial + tan) + p2 * r2
        out.append([camera.fx * xd + camera.cx, camera.fy * yd + camera.cy])
    return np.array(out)


@pytest.mark.parametrize("index", range(0, 28, 3))
def test_h36m_distortion_matches_written_formula(index):
    camera = H36M[index]
    points = camera.world_to_camera(points_in_view(camera, 300, seed=index))
    np.testing.assert_allclose(camera.project(points), h36m_formula_loop(points, camera),
                               atol=1e-6, rtol=0)


def test_torch_matches_numpy():
    for camera in (H36M[0], H36M[13], MPI_TEST[1]):
        points = camera.world_to_camera(points_in_view(camera, 500)).reshape(5, 100, 3)
        expected = camera.project(points)
        got = camera.project_torch(torch.from_numpy(points)).numpy()
        np.testing.assert_allclose(got, expected, atol=1e-9, rtol=0)
        got32 = project_torch(torch.from_numpy(points).float(), camera)
        assert got32.dtype == torch.float32
        np.testing.assert_allclose(got32.numpy(), expected, atol=1e-2, rtol=0)


def test_batched_projection_per_item_camera():
    cameras = [H36M[0], MPI_TEST[1], H36M[6], MPI_TEST[0]]  # mixed lens models
    params = stack_cameras(cameras)
    world = np.stack([points_in_view(c, 34, seed=i).reshape(2, 17, 3)
                      for i, c in enumerate(cameras)])
    cam = world_to_camera_batch(world, params)
    expected_cam = np.stack([c.world_to_camera(w) for c, w in zip(cameras, world, strict=True)])
    np.testing.assert_allclose(cam, expected_cam, atol=1e-12)
    expected = np.stack([c.project(p) for c, p in zip(cameras, cam, strict=True)])
    np.testing.assert_allclose(project_batch(cam, params), expected, atol=1e-9, rtol=0)
    got = project_torch(torch.from_numpy(cam), params).numpy()
    np.testing.assert_allclose(got, expected, atol=1e-9, rtol=0)


def test_torch_projection_is_differentiable():
    points = torch.tensor([[0.3, -0.2, 4.0]], dtype=torch.float64, requires_grad=True)
    project_torch(points, H36M[0]).sum().backward()
    assert points.grad is not None and torch.all(torch.isfinite(points.grad))


@settings(max_examples=60, deadline=None)
@given(index=st.integers(0, 29), depth=st.floats(0.05, 100.0))
def test_optical_axis_projects_to_principal_point(index, depth):
    camera = (H36M.cameras + MPI_TEST.cameras)[index]
    world = camera.camera_to_world(np.array([0.0, 0.0, depth]))
    np.testing.assert_allclose(camera.project_world(world), [camera.cx, camera.cy],
                               atol=1e-6)


# ----------------------------------------------------------------- frames and round trips


def test_world_camera_round_trip():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(4, 7, 3)) * 3
    for camera in (H36M[3], MPI_TEST[0]):
        back = camera.camera_to_world(camera.world_to_camera(points))
        np.testing.assert_allclose(back, points, atol=1e-12)
        np.testing.assert_allclose(camera.world_to_camera(camera.centre_m), 0, atol=1e-12)


def test_normalize_round_trip_and_convention():
    camera = H36M[0]  # 1000 x 1002
    w, h = camera.width, camera.height
    np.testing.assert_allclose(camera.normalize([[0, 0], [w, h], [w / 2, h / 2]]),
                               [[-1, -h / w], [1, h / w], [0, 0]], atol=1e-12)
    pixels = np.random.default_rng(2).uniform(-100, 1100, size=(3, 5, 2))
    np.testing.assert_allclose(camera.denormalize(camera.normalize(pixels)), pixels,
                               atol=1e-9)



def test_normalize_pixels_per_camera_keeps_dtype_and_serves_torch():
    """Frames of two image sizes at once (widths (2, 1) for (2, J, 2) pixels): the
    corners and centre of each image land where the convention puts them, in float32
    for float32 pixels; a torch tensor gives the same numbers."""
    sizes = np.array([[1000.0, 1002.0], [1920.0, 1080.0]], np.float32)
    pixels = np.array([[[0, 0], [1000, 1002], [500, 501]],
                       [[0, 0], [1920, 1080], [960, 540]]], np.float32)
    got = normalize_pixels(pixels, sizes[:, :1], sizes[:, 1:])
    assert got.dtype == np.float32
    for (w, h), row in zip(sizes.tolist(), got, strict=True):
        np.testing.assert_allclose(row, [[-1, -h / w], [1, h / w], [0, 0]], atol=1e-6)
    as_torch = normalize_pixels(torch.from_numpy(pixels), torch.from_numpy(sizes[:, :1]),
                                torch.from_numpy(sizes[:, 1:]))
    assert as_torch.dtype == torch.float32
    np.testing.assert_array_equal(as_torch.numpy(), got)


def test_mirror_points_swaps_left_and_right_and_negates_x():
    left_right = [1, 0, 2]  # joints 0 and 1 a left / right pair, 2 on the midline
    pose = np.array([[[0.1, 0.2, 3.0], [-0.3, 0.4, 3.1], [0.5, -0.6, 3.2]]])
    np.testing.assert_array_equal(mirror_points(pose, left_right),
                                  [[[0.3, 0.4, 3.1], [-0.1, 0.2, 3.0], [-0.5, -0.6, 3.2]]])
    np.testing.assert_array_equal(mirror_points(pose[..., :2], left_right),
                                  [[[0.3, 0.4], [-0.1, 0.2], [-0.5, -0.6]]])
    np.testing.assert_array_equal(mirror_points(np.array([1.0, 2.0, 3.0])), [-1, 2, 3])
    tensor = torch.tensor(pose, dtype=torch.float32)
    np.testing.assert_array_equal(mirror_points(tensor, torch.tensor(left_right)).numpy(),
                                  mirror_points(pose.astype(np.float32), left_right))
    np.testing.assert_array_equal(mirror_points(mirror_points(pose, left_right), left_right),
                                  pose)

def quaternion_rotate(q_wxyz, v):
    """v' = q v q* by Hamilton products (independent of the matrix formula)."""
    def mul(a, b):
        aw, ax, ay, az = a
        bw, bx, by, bz = b
        return (aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw)
    n = math.sqrt(sum(c * c for c in q_wxyz))
    q = [c / n for c in q_wxyz]
    conj = (q[0], -q[1], -q[2], -q[3])
    return np.array(mul(mul(q, (0.0, *v)), conj)[1:])


def test_h36m_rig_matches_published_json():
    data = json.loads(H36M_JSON.read_text())
    assert len(H36M) == 28
    for subject, extrinsics in data["extrinsics"].items():
        for intr, ext in zip(data["intrinsics"], extrinsics, strict=True):
            camera = H36M[f"{subject}/{intr['id']}"]
            assert (camera.width, camera.height) == (intr["res_w"], intr["res_h"])
            assert [camera.fx, camera.fy] == intr["focal_length"]
            assert [camera.cx, camera.cy] == intr["center"]
            assert camera.k.tolist() == intr["radial_distortion"]
            assert camera.p.tolist() == intr["tangential_distortion"]
            np.testing.assert_allclose(camera.centre_m, np.array(ext["translation"]) / 1000,
                                       atol=1e-9)
            # Columns of R^T are the camera axes in the world: q rotates camera -> world.
            for axis in range(3):
                np.testing.assert_allclose(camera.R[axis],
                                           quaternion_rotate(ext["orientation"],
                                                             np.eye(3)[axis]), atol=1e-7)


def test_h36m_cameras_are_upright_and_face_the_stage():
    for camera in H36M:
        assert 1.3 < camera.centre_m[2] < 1.8  # z-up world, metres
        assert camera.R[1] @ [0, 0, 1] < -0.9  # image y (down) points down in the world
        to_stage = -camera.centre_m / np.linalg.norm(camera.centre_m)
        assert camera.axis_world @ to_stage > 0.95


def test_every_h36m_camera_sees_a_person_at_the_region_centre():
    person = stick_figure() + H36M.region.centre_m
    for camera in H36M:
        pixels = camera.project_world(person)
        pelvis = pixels[0]
        assert np.all(np.abs(pelvis - [camera.width / 2, camera.height / 2])
                      < 0.25 * camera.width), camera.name
        assert camera.visible(camera.world_to_camera(person), margin_px=10).all(), camera.name


def test_derived_region_is_seen_by_every_camera():
    region = H36M.region
    assert H36M.region_derived
    assert np.all(region.size_m > 1.5) and np.all(region.size_m < 6)
    assert np.linalg.norm(region.centre_m[:2]) < 0.6
    for corner in ([0, 0], [0, 1], [1, 0], [1, 1]):
        xy = [region.x_m[corner[0]], region.y_m[corner[1]]]
        pole = np.array([[*xy, 0.0], [*xy, 1.8]])
        for camera in H36M:
            assert camera.visible(camera.world_to_camera(pole)).all()


def test_visible_rejects_points_where_the_lens_folds_back():
    camera = dataclasses.replace(H36M[0], k=np.array([-0.5, 0.0, 0.0]), p=np.zeros(2))
    # Far off axis the radial term pulls the point back into the image.
    far = np.array([1.5, 0.0, 1.0])
    assert 0 < camera.project(far)[0] < camera.width
    assert camera.project_linear(far)[0] > camera.width
    assert not camera.visible(far)
    # Strong distortion: inside the pinhole image yet past the polynomial's turning point.
    strong = dataclasses.replace(camera, k=np.array([-2.0, 0.0, 0.0]))
    edge = np.array([0.42, 0.0, 1.0])
    assert 0 < strong.project_linear(edge)[0] < strong.width
    assert 0 < strong.project(edge)[0] < strong.width
    assert not strong.lens_monotonic(edge) and not strong.visible(edge)
    assert strong.visible(np.array([0.0, 0.0, 3.0]))


def test_visible_checks_rows_as_well_as_columns():
    """Oracle: pinhole pixels placed by hand at u = cx and v just inside or outside the image
    (or its 10 px margin); a point is visible exactly when both u and v are inside."""
    camera = without_distortion(H36M[0])
    depth = 4.0

    def at_pixel(u, v):
        return np.array([(u - camera.cx) / camera.fx * depth,
                         (v - camera.cy) / camera.fy * depth, depth])

    w, h = camera.width, camera.height
    cases = {(camera.cx, -5.0): False, (camera.cx, h + 5.0): False,
             (camera.cx, 5.0): False, (camera.cx, h - 5.0): False,  # in the image, not margin
             (camera.cx, 15.0): True, (camera.cx, h - 15.0): True,
             (-5.0, camera.cy): False, (w + 5.0, camera.cy): False}
    for (u, v), expected in cases.items():
        assert bool(camera.visible(at_pixel(u, v), margin_px=10)) is expected, (u, v)


def test_points_exactly_on_the_image_border_are_visible():
    """The border belongs to the image: 0 <= u <= W and 0 <= v <= H (margin 0, no lens).
    A 1000 x 750 pinhole camera with f = 1000 px and c = (500, 500): x/z = 0.5 lands on
    u = 1000 = W and y/z = 0.25 on v = 750 = H exactly (powers of two: no rounding);
    the same points a quarter pixel further out are not visible."""
    camera = Camera("border", 1000, 750, 1000.0, 1000.0, 500.0, 500.0, np.zeros(3),
                    np.zeros(2), np.eye(3), np.zeros(3))
    on_border = np.array([[0.5, 0.0, 1.0], [-0.5, 0.0, 1.0], [0.0, 0.25, 1.0],
                          [0.0, -0.5, 1.0], [0.5, 0.25, 1.0], [-0.5, -0.5, 1.0]])
    pixels = camera.project(on_border)
    np.testing.assert_array_equal(pixels, [[1000, 500], [0, 500], [500, 750], [500, 0],
                                           [1000, 750], [0, 0]])
    assert camera.visible(on_border).all()
    beyond = on_border * [1.0 + 2**-12, 1.0 + 2**-11, 1.0]  # 0.12 to 0.25 px out
    assert not camera.visible(beyond).any()
    # a margin moves the border inwards by exactly that many pixels
    inner = np.array([[0.5 - 2**-5, 0.0, 1.0], [0.0, 0.25 - 2**-5, 1.0],  # u 968.75, v 718.75
                      [-0.46875, 0.0, 1.0], [0.0, -0.46875, 1.0]])         # u 31.25, v 31.25
    assert camera.visible(inner, margin_px=31.25).all()
    assert not camera.visible(inner, margin_px=31.5).any()


def test_camera_dict_round_trip_through_yaml():
    for camera in (H36M[0], MPI_TEST[1]):
        data = yaml.safe_load(yaml.safe_dump(camera.to_dict()))
        again = Camera.from_dict(data)
        assert again.to_dict() == camera.to_dict()
    with pytest.raises(ValueError, match="focal"):
        Camera.from_dict({**H36M[0].to_dict(), "focal": 3})


def test_3dhp_test_rig_values():
    cam8, outdoor = MPI_TEST["TS1-4/camera8"], MPI_TEST["TS5-6/outdoor"]
    assert (cam8.width, cam8.height) == (2048, 2048)
    assert cam8.fx == pytest.approx(1500.17) and cam8.cx == pytest.approx(1017.39)
    assert (outdoor.width, outdoor.height) == (1920, 1080)
    assert outdoor.k[0] == pytest.approx(-0.276859611)
    assert outdoor.p.tolist() == pytest.approx([-0.000360494, -0.001149441])
    for camera in MPI_TEST:
        for x in MPI_TEST.region.x_m:
            for y in MPI_TEST.region.y_m:
                person = stick_figure() + [x, y, 0.0]
                assert camera.visible(camera.world_to_camera(person), 10).all()


# ----------------------------------------------------------------- rig files


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


USER_RIG = """
name: garage
region: {x_m: [-1, 1], y_m: [0.5, 1.5]}
cameras:
  - name: front
    width: 1280
    height: 720
    fx: 1000
    fy: 1000
    cx: 640
    cy: 360
    centre_m: [0, -3, 1.5]
    look_at_m: [0, 1, 1]
  - name: side
    width: 1280
    height: 720
    fx: 900
    fy: 900
    cx: 640
    cy: 360
    k: [-0.1, 0.01, 0]
    distortion_model: opencv
    R: [[0, -1, 0], [0, 0, -1], [1, 0, 0]]
    t: [1.0, 1.0, 4.0]
"""


def test_user_rig_yaml(tmp_path):
    rig = load_rig(write(tmp_path / "garage.yaml", USER_RIG))
    assert rig.name == "garage" and rig.names == ["front", "side"]
    assert rig.region.x_m.tolist() == [-1, 1] and not rig.region_derived
    front = rig["front"]
    np.testing.assert_allclose(front.centre_m, [0, -3, 1.5], atol=1e-12)
    target = front.world_to_camera([0, 1, 1])
    np.testing.assert_allclose(target[:2], 0, atol=1e-12)
    assert rig["side"].distortion_model == "opencv"
    derived = load_rig(write(tmp_path / "open.yaml", USER_RIG.replace(
        "region: {x_m: [-1, 1], y_m: [0.5, 1.5]}\n", "")))
    assert derived.region_derived and isinstance(derived.region, Region)


@pytest.mark.parametrize("change, message", [
    (("    cy: 360\n    centre_m", "    cy: 360\n    zoom: 2\n    centre_m"), r"key\(s\) zoom"),
    (("name: garage", "name: garage\nlens: wide"), r"unknown key\(s\) lens"),
    (("region: {x_m: [-1, 1],", "region: {x_m: [-1, 1], z_m: [0, 1],"),
     r"region: unknown key\(s\) z_m"),
    (("    t: [1.0, 1.0, 4.0]\n", ""), "without t"),
    (("    look_at_m: [0, 1, 1]\n", ""), "exactly one pose"),
    (("[0, -1, 0], [0, 0, -1]", "[0, -1, 0], [0, 0, 1]"), "not a rotation"),
])
def test_user_rig_errors_name_key_and_file(tmp_path, change, message):
    path = write(tmp_path / "bad.yaml", USER_RIG.replace(*change))
    with pytest.raises(ConfigError, match=message) as error:
        load_rig(path)
    assert "bad.yaml" in str(error.value)


def test_unknown_rig_name():
    with pytest.raises(ConfigError, match="h36m"):
        load_rig("no_such_rig")
    with pytest.raises(ConfigError, match="calibration"):
        load_rig("mpi_inf_3dhp_train")


# ----------------------------------------------------------------- MPI-INF-3DHP calibration

# Camera 0: numbers in the style of a real file; camera 1: camera 0 turned 180 degrees about
# the vertical (y) axis, so the two face each other across the stage.
CALIBRATION = """Skeletool Camera Calibration File V1.0
name          0
  sensor      10 10
  size        2048 2048
  animated    0
  intrinsic   1497.693 0 1024.704 0 0 1497.103 1051.394 0 0 0 1 0 0 0 0 1
  extrinsic   0.9650164 0.00488022 0.262144 -562.8666 -0.004488356 -0.9993728 0.0351275 1398.138 0.262151 -0.03507521 -0.9643893 3852.623 0 0 0 1
  radial      0

name\t1
\tsensor 10\t10
  size        2048   2048
  animated    0
  intrinsic   1495.217 0 1030.519 0 0 1495.52 1052.626 0 0 0 1 0 0 0 0 1   \t
  extrinsic   -0.9650164 0.00488022 -0.262144 -540.1 0.004488356 -0.9993728 -0.0351275 1402.7 -0.262151 -0.03507521 0.9643893 3870.2 0 0 0 1
  radial      0
"""  # noqa: E501


def test_3dhp_calibration_parser(tmp_path):
    path = write(tmp_path / "camera.calibration", CALIBRATION)
    cameras = read_3dhp_calibration(path)
    assert [c.name for c in cameras] == ["0", "1"]
    zero = cameras[0]
    assert (zero.width, zero.height) == (2048, 2048)
    assert (zero.fx, zero.fy, zero.cx, zero.cy) == (1497.693, 1497.103, 1024.704, 1051.394)
    np.testing.assert_allclose(zero.k, 0)
    # A point of the dataset's y-up millimetre world lands on the same pixel as the file's
    # own K [R | t] says, once moved into our z-up metre world.
    extrinsic = np.array(CALIBRATION.splitlines()[6].split()[1:], float).reshape(4, 4)
    point_yup_mm = np.array([300.0, 900.0, -200.0])
    cam_mm = extrinsic[:3, :3] @ point_yup_mm + extrinsic[:3, 3]
    expected = cam_mm[:2] / cam_mm[2] * [zero.fx, zero.fy] + [zero.cx, zero.cy]
    ours = zero.project_world(Y_UP_TO_Z_UP @ point_yup_mm / 1000)
    np.testing.assert_allclose(ours, expected, atol=1e-3)  # the file rounds R to 7 digits
    for camera in cameras:  # cameras stand about 1.5 m above the floor, z-up
        assert 1.2 < camera.centre_m[2] < 1.8
        assert camera.R[1] @ [0, 0, 1] < -0.9
    raw = read_3dhp_calibration(path, z_up=False)
    np.testing.assert_allclose(raw[0].centre_m, Y_UP_TO_Z_UP.T @ zero.centre_m, atol=1e-12)


def test_3dhp_train_rig(tmp_path):
    path = write(tmp_path / "camera.calibration", CALIBRATION)
    rig = training_rig(path)
    assert rig.names == ["0", "1"] and rig.region_derived
    assert load_pipeline_rig(str(path)).names == ["0", "1"]
    with pytest.raises(ConfigError, match="training_rig"):
        load_rig(path)
    person = stick_figure() + rig.region.centre_m
    for camera in rig:
        assert camera.visible(camera.world_to_camera(person), 10).all()


@pytest.mark.parametrize("change, message", [
    (("Skeletool Camera Calibration File V1.0", "Some Other File"), ":1: expected the header"),
    (("1497.693 0", "1497.693 zero"), ":6: `intrinsic` holds a non-number"),
    (("  size        2048   2048\n", "  size        2048\n"), ":12: `size` needs 2"),
    (("  animated    0\n  intrinsic   1495", "  animated    1\n  intrinsic   1495"),
     "animated"),
    (("  radial      0\n\nname", "  lens 3\n\nname"), ":8: unknown key 'lens'"),
    (("  extrinsic   -0.9650164", "  radial 0\n  extrinsic   -0.9650164"), "given twice"),
])
def test_3dhp_calibration_errors_name_file_and_line(tmp_path, change, message):
    path = write(tmp_path / "camera.calibration", CALIBRATION.replace(*change))
    with pytest.raises(BadInput, match=message) as error:
        read_3dhp_calibration(path)
    assert "camera.calibration" in str(error.value)


def test_3dhp_calibration_missing_extrinsic(tmp_path):
    lines = [line for line in CALIBRATION.splitlines() if "extrinsic" not in line]
    path = write(tmp_path / "camera.calibration", "\n".join(lines))
    with pytest.raises(BadInput, match=r":2: camera '0' has no `extrinsic`"):
        read_3dhp_calibration(path)


def test_derive_region_single_camera():
    camera = MPI_TEST["TS1-4/camera8"]
    region = derive_region([camera])
    assert np.all(region.size_m > 0.5)
    person = stick_figure() + region.centre_m
    assert camera.visible(camera.world_to_camera(person), 10).all()
