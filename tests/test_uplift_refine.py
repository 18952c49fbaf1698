"""The refinement stage (``uplift.refine``): its geometry and gate against hand-written
loops, mirrored rows, the fitted root depth, and ``uplift refine`` / ``evaluate`` /
``predict`` on a small Human3.6M corpus.

Tolerances: float32 arithmetic on metre-sized values (rounding 1e-7 relative) through a
few dozen operations; 1e-5 m (0.01 mm) is far above that and far below any wrong input
(a wrong camera, depth, key-frame or joint moves a joint by centimetres).
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
import torch

from mocap_pipeline.cameras import mirror_points
from mocap_pipeline.errors import ConfigError
from tests.helpers import TINY, tiny_config
from uplift.model import ModelConfig
from uplift.refine import RefineConfig, Refiner, fit_root_depth

pytestmark = pytest.mark.usefixtures("one_torch_thread")

ROOT = 1  # not joint 0, so a wrong root index shows


def cameras(b: int) -> np.ndarray:
    """(b, 6) fx, fy, cx, cy, width, height px: unequal focal lengths, off-centre
    principal points."""
    rng = np.random.default_rng(3)
    return np.stack([rng.uniform(900, 1200, b), rng.uniform(900, 1200, b),
                     rng.uniform(480, 520, b), rng.uniform(470, 530, b),
                     np.full(b, 1000.0), np.full(b, 1002.0)], 1)


def poses(b: int, j: int, depth_m: float = 4.5) -> np.ndarray:
    """(b, j, 3) camera-frame poses, metres, about `depth_m` away."""
    rng = np.random.default_rng(4)
    return rng.normal(0, 0.3, (b, j, 3)) + [0.2, -0.1, depth_m]


def hand_pixels(p: np.ndarray, cam: np.ndarray) -> np.ndarray:
    """Pinhole pixels of one pose (J, 3), joint by joint."""
    return np.array([[cam[0] * x / z + cam[2], cam[1] * y / z + cam[3]] for x, y, z in p])


def hand_normalised(px: np.ndarray, w: float, h: float) -> np.ndarray:
    return np.array([[u / w * 2 - 1, v / w * 2 - h / w] for u, v in px])


def hand_centre_2d(window: np.ndarray, mask: list[bool]) -> np.ndarray:
    """The centre's 2D: its own at a key-frame, else linear between the nearest key-frames
    either side, else the one side's."""
    c = len(mask) // 2
    left = max((k for k in range(c + 1) if mask[k]), default=None)
    right = min((k for k in range(c, len(mask)) if mask[k]), default=None)
    if left is None or right is None or left == right:
        return window[left if right is None else right]
    w = (c - left) / (right - left)
    return (1 - w) * window[left] + w * window[right]


def hand_refine(refiner: Refiner, pred: np.ndarray, window: np.ndarray, mask: list[bool],
                cam: np.ndarray, root_depth: float) -> np.ndarray:
    """The refinement of one centre, joint by joint, with the FC in numpy."""
    rel = pred - pred[ROOT]
    w, h = cam[4], cam[5]
    xy_n = hand_centre_2d(window, mask)
    px = [((x + 1) * w / 2, (y + h / w) * w / 2) for x, y in xy_n]
    lifted = []
    for (u, v), (_, _, z) in zip(px, rel, strict=True):
        depth = root_depth + z
        lifted.append([(u - cam[2]) * depth / cam[0], (v - cam[3]) * depth / cam[1], depth])
    lifted = np.array(lifted) - lifted[ROOT]
    fc = [m for m in refiner.fc if isinstance(m, torch.nn.Linear)]
    w1, b1 = fc[0].weight.detach().double().numpy(), fc[0].bias.detach().double().numpy()
    w2, b2 = fc[1].weight.detach().double().numpy(), fc[1].bias.detach().double().numpy()
    x = np.concatenate([np.concatenate([a, b]) for a, b in zip(rel, lifted, strict=True)])
    hidden = np.maximum(w1 @ x + b1, 0.0)
    gate = 1 / (1 + np.exp(-(w2 @ hidden + b2)))
    out = []
    for j in range(len(rel)):
        gx, gy = gate[2 * j], gate[2 * j + 1]
        out.append([gx * rel[j, 0] + (1 - gx) * lifted[j, 0],
                    gy * rel[j, 1] + (1 - gy) * lifted[j, 1], rel[j, 2]])
    return np.array(out)


def windows(gt: np.ndarray, cam: np.ndarray, masks: list[list[bool]], rng) -> np.ndarray:
    """(B, M, J, 2) inputs: the true 2D at the centre token, other 2D at other tokens
    (moved a little: interpolation weights show), zero at non-key-frames."""
    b, j, _ = gt.shape
    m = len(masks[0])
    out = np.zeros((b, m, j, 2))
    for r in range(b):
        true = hand_normalised(hand_pixels(gt[r], cam[r]), cam[r, 4], cam[r, 5])
        for k in range(m):
            if masks[r][k]:
                out[r, k] = true + (0 if k == m // 2 else rng.normal(0, 0.02, true.shape))
    return out


MASKS = [[True, False, True, False, True],     # the centre a key-frame
         [True, False, False, True, False],    # between tokens 0 and 3
         [False, False, False, False, True],   # one side only
         [False, True, False, False, False],   # the other side only
         [True, False, False, False, False]]   # the first token only (index 0)


@torch.no_grad()
def test_the_refinement_equals_a_hand_written_loop():
    """Centre 2D from the key-frames, back-projection at the predicted depths, the gate of
    the FC, the blend of x and y: each row against ``hand_refine``; and with the true 2D
    and depths the lifted pose is the true pose (a round trip through the projection)."""
    rng = np.random.default_rng(0)
    b, j = len(MASKS), 5
    gt, cam = poses(b, j), cameras(b)
    torch.manual_seed(0)
    refiner = Refiner(RefineConfig(j, ROOT, fc_size=16, drop_rate=0.5)).eval()
    pose_2d = windows(gt, cam, MASKS, rng)
    pred = gt - gt[:, ROOT:ROOT + 1] + rng.normal(0, 0.05, gt.shape) + [0.0, 0.0, 0.01]
    out = refiner.refine(torch.tensor(pred, dtype=torch.float32),
                         torch.tensor(pose_2d, dtype=torch.float32), torch.tensor(MASKS),
                         torch.tensor(cam, dtype=torch.float32),
                         torch.tensor(gt[:, ROOT, 2], dtype=torch.float32))
    for r in range(b):
        want = hand_refine(refiner, pred[r], pose_2d[r], MASKS[r], cam[r], gt[r, ROOT, 2])
        np.testing.assert_allclose(out[r].double().numpy(), want, atol=1e-5)
    # a window without key-frames (no 2D to lift) keeps the prediction, root-relative
    kept = refiner.refine(torch.tensor(pred[:1], dtype=torch.float32),
                          torch.zeros(1, 5, j, 2), torch.zeros(1, 5, dtype=torch.bool),
                          torch.tensor(cam[:1], dtype=torch.float32), torch.tensor([4.0]))
    np.testing.assert_allclose(kept[0].numpy(), pred[0] - pred[0, ROOT], atol=1e-6)
    # a gate shut (w = 0): x, y are the lifted pose's; with the true depths the true pose
    with torch.no_grad():
        refiner.fc[3].weight.zero_()
        refiner.fc[3].bias.fill_(-40.0)
    true_rel = gt - gt[:, ROOT:ROOT + 1]
    lifted = refiner.refine(torch.tensor(true_rel, dtype=torch.float32),
                            torch.tensor(pose_2d[:1], dtype=torch.float32),
                            torch.tensor(MASKS[:1]), torch.tensor(cam[:1], dtype=torch.float32),
                            torch.tensor(gt[:1, ROOT, 2], dtype=torch.float32))
    np.testing.assert_allclose(lifted[0].double().numpy(), true_rel[0], atol=1e-5)


@torch.no_grad()
def test_a_mirrored_row_lifts_to_the_mirror_image():
    """A row mirrored as training batches mirror it (2D x -> -x and left / right joints
    swapped, the camera the view's) lifts to the mirror image of the unmirrored row's
    lift: the principal point of a mirrored image is w - cx."""
    rng = np.random.default_rng(1)
    j, perm = 5, [0, 1, 3, 2, 4]
    gt, cam = poses(1, j), cameras(1)
    refiner = Refiner(RefineConfig(j, ROOT, fc_size=8)).eval()
    with torch.no_grad():  # gate shut: the output's x, y are the lifted pose's
        refiner.fc[3].weight.zero_()
        refiner.fc[3].bias.fill_(-40.0)
    p2 = torch.tensor(windows(gt, cam, MASKS[:1], rng), dtype=torch.float32)
    pred = torch.tensor(gt - gt[:, ROOT:ROOT + 1] + 0.03, dtype=torch.float32)
    args = (torch.tensor(MASKS[:1]), torch.tensor(cam, dtype=torch.float32),
            torch.tensor(gt[:, ROOT, 2], dtype=torch.float32))
    plain = refiner.refine(pred, p2, *args)
    mirrored = refiner.refine(mirror_points(pred, perm), mirror_points(p2, perm), *args,
                              mirrored=torch.tensor([True]))
    np.testing.assert_allclose(mirrored.numpy(), mirror_points(plain, perm).numpy(), atol=1e-5)
    unflagged = refiner.refine(mirror_points(pred, perm), mirror_points(p2, perm), *args)
    assert float((unflagged - mirror_points(plain, perm)).abs().max()) > 1e-3


def test_the_fitted_root_depth_is_exact_for_an_exact_pose():
    """The root depth fitted to pinhole projections of the true pose is the true one
    (to float64 rounding), also for a mirrored image's principal point; a pose 2 %
    too large gives a root about 2 % farther (the scale ambiguity of one view)."""
    gt, cam = poses(6, 12, 6.0), cameras(6)
    px = np.stack([hand_pixels(p, c) for p, c in zip(gt, cam, strict=True)])
    rel, f = torch.tensor(gt - gt[:, ROOT:ROOT + 1]), torch.tensor(cam[:, :2])
    fit = fit_root_depth(rel, torch.tensor(px), f, torch.tensor(cam[:, 2:4]))
    np.testing.assert_allclose(fit.numpy(), gt[:, ROOT, 2], rtol=1e-9)
    mirror_px = np.stack([cam[:, 4:5] - px[..., 0], px[..., 1]], -1)   # u -> w - u
    mirror_c = np.stack([cam[:, 4] - cam[:, 2], cam[:, 3]], -1)
    fit = fit_root_depth(rel * torch.tensor([-1.0, 1.0, 1.0]), torch.tensor(mirror_px), f,
                         torch.tensor(mirror_c))
    np.testing.assert_allclose(fit.numpy(), gt[:, ROOT, 2], rtol=1e-9)
    fit = fit_root_depth(1.02 * rel, torch.tensor(px), f, torch.tensor(cam[:, 2:4]))
    np.testing.assert_allclose(fit.numpy() / gt[:, ROOT, 2], 1.02, atol=0.01)


# ------------------------------------------------------------------ the commands


@pytest.fixture(scope="module")
def base_run(h36m_prepared, tmp_path_factory):
    """A tiny model trained a few steps on the Human3.6M corpus (its weights are poor:
    the refinement has much to gain)."""
    from uplift.train import train

    out = tmp_path_factory.mktemp("refine") / "base"
    cfg = tiny_config(epochs=1, steps_per_epoch=6, batch_size=32, lr=3e-3,
                      val_split="test", model=ModelConfig(**{**TINY, "d_temp": 32}))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        train(h36m_prepared[1], out, cfg)
    return out


def _read(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def test_refine_trains_with_the_model_frozen_and_evaluate_scores_with_and_without(
        h36m_prepared, base_run, tmp_path, capsys):
    """``uplift refine`` keeps the model's weights, saves the refiner; ``evaluate``
    scores it refined (lower MPJPE than without) and says what it read; ``--no-refine``
    gives the base model's scores; ``predict`` on the corpus gives the refined centres a
    hand-built window, the corpus's camera columns and its 3D's root depth give."""
    from mocap_pipeline.shards import read_shard_data
    from tests.test_uplift_eval import hand_predict, hand_window
    from uplift.checkpoint import load_checkpoint
    from uplift.cli import main
    from uplift.evaluate import corpus_sequences, evaluate_sequences
    from uplift.refine import job_refinement, load_refiner

    root, corpus = h36m_prepared
    ref = tmp_path / "ref"
    assert main(["refine", "--checkpoint", str(base_run), "--corpus", str(corpus), "--out",
                 str(ref), "--epochs", "1", "--steps-per-epoch", "25", "--batch-size", "64",
                 "--lr", "2e-3", "--device", "cpu", "--no-progress"]) == 0
    err = capsys.readouterr().err
    assert "--set refine=true" in err and "trained with the model frozen" in err
    saved, base = _read(ref / "checkpoint.pt"), _read(base_run / "checkpoint.pt")
    assert saved["train_config"]["refine"] is True and "refine" in saved
    assert all(torch.equal(saved["model"][k], v) for k, v in base["model"].items())
    # the epoch rows count what the run trains: 6J-fc-2J with biases (J 17)
    fc, joints = saved["train_config"]["refine_fc_size"], 17
    row = json.loads((ref / "history.json").read_text())[-1]
    assert row["refiner_parameters"] == (6 * joints + 1) * fc + (fc + 1) * 2 * joints
    assert row["parameters"] == sum(v.numel() for v in base["model"].values())

    reports = {}
    for name, extra in (("refined", []), ("plain", ["--no-refine"])):
        assert main(["evaluate", "--checkpoint", str(ref), "--corpus", str(corpus),
                     "--device", "cpu", "--out", str(tmp_path / name), *extra]) == 0
        reports[name] = json.loads((tmp_path / f"{name}.json").read_text())
    out = capsys.readouterr().out
    assert "Refinement: the 3D pose refinement of Cai et al." in out
    said = reports["refined"]["refinement"]
    assert "camera intrinsics" in said and "ground-truth root depth" in said
    assert reports["plain"]["refinement"].startswith("not applied (--no-refine)")
    seqs, joints = corpus_sequences(corpus, "test")
    alone = evaluate_sequences(load_checkpoint(base_run / "checkpoint.pt"), seqs,
                               model_spec(ref), [2, 4], joints, batch_size=256)
    # the command's batches (--batch-size 256): the same float32 sums, the same bits
    assert alone["results"] == reports["plain"]["results"]
    for r, p in zip(reports["refined"]["results"], reports["plain"]["results"], strict=True):
        assert r["all_frames"]["mpjpe_mm"] < 0.9 * p["all_frames"]["mpjpe_mm"]
    # and it learnt: an untrained refiner's blend of prediction and lift scores worse
    torch.manual_seed(0)
    fresh = Refiner(load_refiner(ref / "checkpoint.pt", 17).cfg).eval()
    untrained = evaluate_sequences(load_checkpoint(ref / "checkpoint.pt"), seqs,
                                   model_spec(ref), [2, 4], joints,
                                   post=job_refinement(fresh, model_spec(ref)))
    for r, u in zip(reports["refined"]["results"], untrained["results"], strict=True):
        assert r["all_frames"]["mpjpe_mm"] < 0.85 * u["all_frames"]["mpjpe_mm"]

    assert main(["predict", "--checkpoint", str(ref), "--input", str(corpus), "--output",
                 str(tmp_path / "p.npz"), "--device", "cpu", "--in-stride", "4"]) == 0
    with np.load(tmp_path / "p.npz", allow_pickle=True) as z:
        positions, meta = z["positions_3d"].item(), z["metadata"].item()
    assert "ground-truth root depth" in meta["refinement"]
    model, refiner = load_checkpoint(ref / "checkpoint.pt"), load_refiner(ref / "checkpoint.pt",
                                                                          17)
    cols = read_shard_data(next(corpus.glob("**/*.parquet")),
                           only=("clip_id", "camera_fx", "camera_fy", "camera_cx",
                                 "camera_cy", "camera_width", "camera_height")).columns
    cam_of = {str(c): [cols[k][i] for k in ("camera_fx", "camera_fy", "camera_cx",
                                              "camera_cy", "camera_width", "camera_height")]
              for i, c in enumerate(cols["clip_id"])}
    spec = model_spec(ref)
    for seq in (seqs[0], seqs[-1]):
        got = positions[seq.subject][seq.sequence][
            [s.name for s in seqs if (s.subject, s.sequence) == (seq.subject, seq.sequence)]
            .index(seq.name)]
        for t in (0, 6, 12):  # centres: multiples of s_out
            x, m = hand_window(seq, t, spec, 4, "global")
            centre = hand_predict(model, seq, t, spec, 4, joints.flip_perm)
            want = refiner.refine(torch.tensor(centre[None], dtype=torch.float32),
                                  torch.from_numpy(x)[None], torch.from_numpy(m)[None],
                                  torch.tensor([cam_of[seq.name]], dtype=torch.float32),
                                  torch.tensor([seq.pose_3d[t, joints.root, 2]]))[0]
            np.testing.assert_allclose(got[t], want.detach().numpy(), atol=1e-5)


def model_spec(run):
    from mocap_pipeline.loader import WindowSpec

    cfg = _read(run / "checkpoint.pt")["train_config"]
    return WindowSpec(cfg["frames"], cfg["out_stride"], tuple(cfg["in_strides"]))


def test_refinement_keys_and_checkpoints_are_checked(h36m_prepared, base_run, tmp_path,
                                                     capsys):
    """A refinement without a trained model, with an EMA, a bad key value, a checkpoint
    whose refiner is damaged: one line naming the key."""
    from uplift.cli import main
    from uplift.recipe import TrainConfig
    from uplift.refine import refiner_of
    from uplift.train import train

    corpus = h36m_prepared[1]
    with pytest.raises(ConfigError, match="trains the refinement of a trained model"):
        train(corpus, tmp_path / "x", tiny_config(refine=True, val_split="test"))
    for key, value, says in (("ema", 0.9, "keeps no EMA"),
                             ("refine_drop_rate", 1.0, "outside the allowed range \\[0, 1\\)"),
                             ("refine_fc_size", 10**6, "outside the allowed range"),
                             ("refine_root_depth", "guess", "one of gt, fit")):
        with pytest.raises(ConfigError, match=f"{key}: .*{says}"):
            TrainConfig(refine=True, **{key: value}).check()
    good = {"refine_config": asdict_cfg(), "refine": Refiner(RefineConfig(**asdict_cfg()))
            .state_dict()}
    assert refiner_of(good, "f.pt", 17) is not None
    for change, says in (({"refine_config": {**asdict_cfg(), "fc_size": 9}}, "key refine:"),
                         ({"refine_config": {**asdict_cfg(), "colour": 1}},
                          "key refine_config: not a mapping of num_joints, root, fc_size"),
                         ({"refine_config": {"root": 0, "fc_size": 8}},
                          "key refine_config: not a mapping of"),
                         ({"refine_config": ["num_joints", "root"]},
                          "key refine_config: not a mapping of"),
                         ({"refine_config": {**asdict_cfg(), "num_joints": 16}},
                          "16 joints, the model 17"),
                         # a declared width is refused before anything is allocated
                         ({"refine_config": {**asdict_cfg(), "fc_size": 10**9}},
                          "refine_config.fc_size: 1000000000 is outside")):
        with pytest.raises(ConfigError, match=f"f.pt: .*{says}"):
            refiner_of({**good, **change}, "f.pt", 17)
    nan = {k: v.clone() for k, v in good["refine"].items()}
    nan["fc.0.bias"][0] = float("nan")
    with pytest.raises(ConfigError, match="NaN"):
        refiner_of({**good, "refine": nan}, "f.pt", 17)
    with pytest.raises(SystemExit):
        main(["refine", "--help"])
    assert "reads the camera intrinsics of each view and, with refine_root_depth gt" in \
        " ".join(capsys.readouterr().out.split())


def asdict_cfg() -> dict:
    return {"num_joints": 17, "root": 0, "fc_size": 8, "drop_rate": 0.5, "root_depth": "gt"}
