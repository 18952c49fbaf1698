"""Human3.6M prepared files -> corpus -> loader -> fine-tuning a pre-trained checkpoint."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import load_rig
from mocap_pipeline.cli import main
from mocap_pipeline.errors import BadInput, ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from mocap_pipeline.shards import read_shard, validate_corpus
from mocap_pipeline.sources.h36m import KEPT_JOINTS, load_positions_3d, read_npz_object
from tests.helpers import h36m_world_body

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread")


def fake_positions(subjects=("S1", "S9"), actions=("Walking", "Eating"), frames=60, seed=0):
    """{subject: {action: (T, 32, 3)}} standing people near the H36M stage centre, metres."""
    rng = np.random.default_rng(seed)
    out = {}
    for s in subjects:
        out[s] = {}
        for a in actions:
            t = np.arange(frames) / 50.0
            body = h36m_world_body(rng)
            sway = 0.1 * np.sin(2 * np.pi * 0.5 * t)[:, None, None] * [1.0, 0.0, 0.0]
            out[s][a] = (body[None] + sway).astype(np.float32)
    return out


@pytest.fixture(scope="module")
def h36m_files(tmp_path_factory):
    root = tmp_path_factory.mktemp("h36m")
    pos = fake_positions()
    np.savez(root / "data_3d_h36m.npz", positions_3d=np.array(pos, dtype=object))
    rig = load_rig("h36m")
    det = {}
    rng = np.random.default_rng(1)
    for s, acts in pos.items():
        cams = [c for c in rig.cameras if c.name.startswith(s + "/")]
        det[s] = {a: [c.project_world(p[:, KEPT_JOINTS].astype(np.float64))
                      + rng.normal(0, 3.0, (len(p), 17, 2)) for c in cams]
                  for a, p in acts.items()}
        for a in det[s]:  # detection files run a few frames longer than the mocap
            det[s][a] = [np.concatenate([v, v[-2:]]) for v in det[s][a]]
    meta = {"layout_name": "h36m", "num_joints": 17,
            "keypoints_symmetry": [[4, 5, 6, 11, 12, 13], [1, 2, 3, 14, 15, 16]]}
    np.savez(root / "data_2d_h36m_cpn_ft_h36m_dbb.npz", positions_2d=np.array(det, dtype=object),
             metadata=np.array(meta, dtype=object))
    return root


def test_prepared_files_are_read_without_unrestricted_pickle(h36m_files, tmp_path):
    pos = load_positions_3d(h36m_files / "data_3d_h36m.npz")
    assert pos["S1"]["Walking"].shape == (60, 17, 3)
    meta = read_npz_object(h36m_files / "data_2d_h36m_cpn_ft_h36m_dbb.npz", "metadata")
    assert meta["num_joints"] == 17

    class Evil:
        def __reduce__(self):
            import os

            return (os.system, ("echo pwned",))

    bad = tmp_path / "evil.npz"
    np.savez(bad, positions_3d=np.array([Evil()], dtype=object))
    with pytest.raises(BadInput, match="forbidden object"):
        load_positions_3d(bad)


@pytest.mark.parametrize("with_2d", [False, True])
def test_h36m_corpus_validates_and_loads(h36m_files, tmp_path, with_2d):
    out = tmp_path / "h36m"
    args = ["h36m", "--data-3d", str(h36m_files / "data_3d_h36m.npz"), "--output", str(out)]
    if with_2d:
        args += ["--data-2d", str(h36m_files / "data_2d_h36m_cpn_ft_h36m_dbb.npz")]
    assert main(args) == 0
    assert validate_corpus(out) == []
    corpus = Corpus(out, "test")
    assert corpus.num_clips == 2 * 4  # S9: 2 actions x 4 cameras
    sample = PoseWindows(corpus, WindowSpec(25, 1, (1,)), train=False)[30]
    assert sample["pose_3d"].shape == (25, 17, 3)
    assert torch.isfinite(sample["pose_2d"]).all()


def test_data_2d_is_stored_as_given(h36m_files, tmp_path):
    """With --data-2d each clip's joints_2d is the detection file's array for that camera
    (camera order of the published calibration), first T frames; the detections carry 3 px
    noise, so a projection of the 3D would not match."""
    out = tmp_path / "h36m"
    det_path = h36m_files / "data_2d_h36m_cpn_ft_h36m_dbb.npz"
    assert main(["h36m", "--data-3d", str(h36m_files / "data_3d_h36m.npz"), "--data-2d",
                 str(det_path), "--output", str(out)]) == 0
    detections = np.load(det_path, allow_pickle=True)["positions_2d"].item()
    published = json.loads((Path(__file__).parent / "data/h36m_cameras.json").read_text())
    camera_ids = [intr["id"] for intr in published["intrinsics"]]
    seen = 0
    for shard in sorted(out.glob("shard-*.parquet")):
        for clip in read_shard(shard)[0]:
            name, camera_id = clip.clip_id.split("#")
            subject, action = name.split("/")
            given = detections[subject][action][camera_ids.index(camera_id)]
            assert clip.joints_2d.shape == (60, 17, 2)
            np.testing.assert_allclose(clip.joints_2d, given[:60], atol=1e-3, rtol=0)
            seen += 1
    assert seen == 2 * 2 * 4  # subjects x actions x cameras


def test_finetune_from_a_pretrained_checkpoint(h36m_files, tmp_path):
    from uplift.model import ModelConfig, UpliftUpsample
    from uplift.train import TrainConfig, finetune

    out = tmp_path / "h36m"
    assert main(["h36m", "--data-3d", str(h36m_files / "data_3d_h36m.npz"), "--output",
                 str(out)]) == 0
    tiny = ModelConfig(tokens=13, d_joint=8, d_temp=32, spatial_blocks=1, temporal_blocks=1,
                       heads=2, drop_path=0.0)
    model = UpliftUpsample(tiny)
    torch.save({"model": model.state_dict(), "model_config": asdict(tiny)},
               tmp_path / "pre.pt")
    cfg = TrainConfig(frames=25, out_stride=2, in_strides=(2, 4), eval_stride=4,
                      batch_size=32, epochs=1, lr=1e-3, max_steps=5, model=tiny)
    history = finetune(tmp_path / "pre.pt", out, tmp_path / "ft", cfg)
    assert history[0]["steps"] == 5 and math.isfinite(history[0]["mpjpe_mm"])
    bad = TrainConfig(frames=41, out_stride=2, in_strides=(2,), eval_stride=2, model=tiny)
    with pytest.raises(ConfigError, match="model takes 13 tokens"):
        finetune(tmp_path / "pre.pt", out, tmp_path / "ft2", bad)


def test_2d_files_in_another_layout_or_shape_are_refused(h36m_files, tmp_path):
    from mocap_pipeline.sources.h36m import load_positions_2d

    det = {"S1": {"Walking": [np.zeros((60, 17, 2))] * 4}}
    coco = tmp_path / "coco.npz"
    np.savez(coco, positions_2d=np.array(det, dtype=object),
             metadata=np.array({"layout_name": "coco"}, dtype=object))
    with pytest.raises(BadInput, match="'coco' layout"):
        load_positions_2d(coco)
    three = tmp_path / "three.npz"
    np.savez(three, positions_2d=np.array({"S1": {"Walking": [np.zeros((60, 17, 2))] * 3}},
                                          dtype=object))
    with pytest.raises(BadInput, match="expected 4 cameras"):
        load_positions_2d(three)


def test_a_clip_leaving_the_image_is_one_problem_not_one_per_input(tmp_path):
    """Projected 2D of a subject walked 3 m off the stage leaves the image: validation
    names that (the corpus keeps margin 0) and nothing else; before, every input of the
    failed shard was also reported as holding 0 clips. An input whose manifest count is
    wrong is still reported."""
    pos = fake_positions(actions=("Walking", "Eating", "Posing"))
    pos["S1"]["Walking"] = pos["S1"]["Walking"] + np.float32([3.0, 0.0, 0.0])
    np.savez(tmp_path / "data_3d_h36m.npz", positions_3d=np.array(pos, dtype=object))
    out = tmp_path / "h36m"
    main(["h36m", "--data-3d", str(tmp_path / "data_3d_h36m.npz"), "--output", str(out)])
    problems = validate_corpus(out)
    assert problems and all(": image: joints_2d: joints outside the image" in p
                            for p in problems), problems
    manifest = json.loads((out / "manifest.json").read_text())
    eating = next(i for i in manifest["inputs"] if i["relpath"].endswith("S9/Eating"))
    eating["clips"] += 1
    (out / "manifest.json").write_text(json.dumps(manifest))
    miscounted = [p for p in validate_corpus(out) if ": inputs: " in p]
    assert len(miscounted) == 1 and "S9/Eating' lists 5 clips, shards hold 4" in \
        miscounted[0], miscounted


def test_bad_frames_are_named_as_runs():
    """The frame list of a NaN message: runs of consecutive frames joined, single frames
    alone, beyond `most` runs a count; and the message names the file, the count and the
    runs."""
    from mocap_pipeline.errors import BadInput
    from mocap_pipeline.sources.h36m import finite_frames, frame_spans

    frames = [3, 4, 5, 9, 12, 13, 20, 30]
    assert frame_spans(frames) == "3-5, 9, 12-13, 20 and 1 more runs"
    assert frame_spans(frames, most=2) == "3-5, 9 and 3 more runs"
    assert frame_spans([1, 3, 5, 7]) == "1, 3, 5, 7"     # exactly `most` runs: no count
    assert frame_spans([7]) == "7" and frame_spans([]) == ""
    poses = np.zeros((40, 17, 2))
    poses[[3, 4, 5, 9], 2, 0] = np.nan
    poses[20, 0, 1] = np.inf
    with pytest.raises(BadInput, match=r"^f\.npz: NaN or infinite values in 5 of 40 frames "
                       r"\(3-5, 9, 20\); the file is damaged"):
        finite_frames(poses, "f.npz")
    np.testing.assert_array_equal(finite_frames(poses[10:20], "f.npz"), poses[10:20])
    one = np.zeros((8, 17, 2))
    one[7, 16, 1] = np.nan
    with pytest.raises(BadInput, match=r"in 1 of 8 frames \(7\)"):
        finite_frames(one, "f.npz")
