"""The evaluation protocol against hand-written loops on small synthetic test sets:
centres at multiples of s_out, key-frames on the global frame index, the authors' window
edges, flip averaging, linear interpolation with the tail held, action-wise averaging,
key-frame-only scores, MPI-INF-3DHP 25 -> 50 Hz upsampling and both AUC threshold sets."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from mocap_pipeline.loader import WindowSpec
from uplift.evaluate import (
    EvalSequence,
    JointInfo,
    ValidationSet,
    action_of,
    evaluate_sequences,
)
from uplift.metrics import p_mpjpe
from uplift.model import ModelConfig
from uplift.report import markdown_report, write_report

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread")




class Stub(torch.nn.Module):
    """A "model" whose centre output is a known function of the inputs: which grid
    tokens are key-frames, where they sit and their 2D values; not mirror-symmetric, so
    flip averaging changes it."""

    def __init__(self, tokens: int, joints: int) -> None:
        super().__init__()
        self.cfg = ModelConfig(tokens=tokens, num_joints=joints)
        self.unused = torch.nn.Parameter(torch.zeros(()))

    def forward(self, pose_2d, mask):
        b, m, j, _ = pose_2d.shape
        w = mask.to(pose_2d.dtype) * torch.arange(1, m + 1, dtype=pose_2d.dtype)
        x = (w[:, :, None] * pose_2d[..., 0]).sum(1) / m + 0.05
        y = (mask.to(pose_2d.dtype)[:, :, None] * pose_2d[..., 1]).sum(1) / m
        z = 0.02 * mask.sum(1, keepdim=True).to(pose_2d.dtype) + \
            0.3 * torch.arange(j, dtype=pose_2d.dtype) / j
        return torch.zeros(b, m, j, 3), torch.stack([x, y, z.expand(b, j)], -1)


def hand_window(seq: EvalSequence, t: int, spec: WindowSpec, s_in: int, align: str):
    """The window centred on frame t, built frame by frame: grid frames t + k s_out,
    outside the clip the first / last grid frame inside it, key-frames by the global
    frame index (or the distance from the centre)."""
    n, s_out, h = len(seq), spec.out_stride, (spec.tokens - 1) // 2
    inside = [t + k * s_out for k in range(-h, h + 1) if 0 <= t + k * s_out < n]
    rows, mask = [], []
    for k in range(-h, h + 1):
        f = t + k * s_out
        src = inside[0] if f < 0 else inside[-1] if f >= n else f
        key = (f + seq.frame_start) % s_in == 0 if align == "global" else (f - t) % s_in == 0
        rows.append(seq.pose_2d[src] if key else np.zeros_like(seq.pose_2d[src]))
        mask.append(key)
    return np.array(rows, np.float32), np.array(mask)


def hand_predict(model, seq, t, spec, s_in, perm, align="global", flip=True):
    x, m = hand_window(seq, t, spec, s_in, align)
    x, m = torch.from_numpy(x)[None], torch.from_numpy(m)[None]
    with torch.no_grad():
        plain = model(x, m)[1][0].double().numpy()
        mirrored_in = x[:, :, perm] * torch.tensor([-1.0, 1.0])
        back = model(mirrored_in, m)[1][0].double().numpy()[perm] * [-1.0, 1.0, 1.0]
    return (plain + back) / 2 if flip else plain


def hand_full_rate(model, seq, spec, s_in, perm, flip=True):
    """Predictions at every frame: centres at multiples of s_out, linear in between, the
    last centre's prediction held after it."""
    n, s = len(seq), spec.out_stride
    at = {t: hand_predict(model, seq, t, spec, s_in, perm, flip=flip) for t in range(0, n, s)}
    out = []
    for t in range(n):
        a = t - t % s
        if t == a:
            out.append(at[a])
        elif a + s < n:
            w = (t - a) / s
            out.append((1 - w) * at[a] + w * at[a + s])
        else:
            out.append(at[a])
    return np.array(out)


def hand_errors(pred, gt, root):
    """(MPJPE, N-MPJPE, P-MPJPE) of one pose in mm, by loops (P-MPJPE: metrics.p_mpjpe,
    tested against oracles in test_uplift.py)."""
    p = [np.subtract(pj, pred[root]) for pj in pred]
    g = [np.subtract(gj, gt[root]) for gj in gt]
    e = sum(math.dist(a, b) for a, b in zip(p, g, strict=True)) / len(p)
    s = sum(float(np.dot(a, b)) for a, b in zip(p, g, strict=True)) / \
        sum(float(np.dot(a, a)) for a in p)
    ne = sum(math.dist(s * a, b) for a, b in zip(p, g, strict=True)) / len(p)
    pe = float(p_mpjpe(torch.from_numpy(np.asarray(pred)[None]),
                       torch.from_numpy(np.asarray(gt, np.float64)[None])))
    return 1000 * e, 1000 * ne, 1000 * pe


def make_seq(rng, n, joints, sequence, frame_start=0, subset="Human3.6M", fps=50.0):
    return EvalSequence(pose_2d=rng.uniform(-1, 1, (n, joints, 2)).astype(np.float32),
                        pose_3d=rng.normal(0, 0.1, (n, joints, 3)).astype(np.float32),
                        name=f"{sequence}@{frame_start}", subject="S9", sequence=sequence,
                        subset=subset, frame_start=frame_start, fps=fps)


def test_action_names_follow_the_common_convention():
    assert action_of("Walking 1") == "Walking"
    assert action_of("SittingDown 2") == "SittingDown"
    assert action_of("WalkTogether") == "WalkTogether"
    assert action_of("Photo 1") == "Photo" and action_of("TakingPhoto") == "Photo"
    assert action_of("WalkingDog 1") == "WalkDog" and action_of("Directions.54138969") == \
        "Directions"


def test_h36m_protocol_equals_a_hand_written_loop():
    rng = np.random.default_rng(0)
    j, root, perm = 4, 0, [0, 2, 1, 3]
    spec = WindowSpec(13, 3, (3, 6))  # 5 tokens, s_out 3
    seqs = [make_seq(rng, 23, j, "Walking 1"), make_seq(rng, 17, j, "Walking"),
            make_seq(rng, 20, j, "Eating", frame_start=4), make_seq(rng, 11, j, "TakingPhoto 2")]
    model = Stub(spec.tokens, j)
    joints = JointInfo([f"j{i}" for i in range(j)], root, perm)
    report = evaluate_sequences(model, seqs, spec, [3, 6], joints, batch_size=7)
    assert report["protocol"] == "h36m"
    for r, s_in in zip(report["results"], (3, 6), strict=True):
        frames, keys, actions = [], [], []
        for seq in seqs:
            pred = hand_full_rate(model, seq, spec, s_in, perm)
            for t in range(len(seq)):
                frames.append(hand_errors(pred[t], seq.pose_3d[t].astype(np.float64), root))
                keys.append((t + seq.frame_start) % s_in == 0)
                actions.append(seq.sequence.split(" ")[0].replace("TakingPhoto", "Photo"))
        frames, keys, actions = np.array(frames), np.array(keys), np.array(actions)
        for block, sel in (("all_frames", np.ones(len(keys), bool)), ("key_frames", keys)):
            got = r[block]
            assert got["frames"] == int(sel.sum())
            for i, name in enumerate(("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm")):
                assert got[name] == pytest.approx(frames[sel, i].mean(), rel=1e-6), (block,
                                                                                      name)
                per = {a: frames[sel & (actions == a), i].mean() for a in set(actions[sel])}
                assert got["aw_" + name] == pytest.approx(np.mean(list(per.values())),
                                                          rel=1e-6)
                for a, v in per.items():
                    assert got["per_action"][a][name] == pytest.approx(v, rel=1e-6)
        assert set(r["all_frames"]["per_action"]) == {"Walking", "Eating", "Photo"}
        # AW differs from the frame-wise mean here (actions have different frame counts)
        assert r["all_frames"]["aw_mpjpe_mm"] != pytest.approx(r["all_frames"]["mpjpe_mm"])


def test_without_flip_averaging_the_plain_centre_output_is_scored():
    rng = np.random.default_rng(1)
    spec = WindowSpec(9, 2, (2, 4))
    seq = make_seq(rng, 15, 4, "Posing", frame_start=1, subset="AMASS")
    model = Stub(spec.tokens, 4)
    perm = [0, 2, 1, 3]
    joints = JointInfo(["a", "b", "c", "d"], 0, perm)
    got = evaluate_sequences(model, [seq], spec, [4], joints, flip_average=False)
    assert got["protocol"] == "frames" and "per_action" not in got["results"][0]["all_frames"]
    pred = hand_full_rate(model, seq, spec, 4, perm, flip=False)
    expect = np.mean([hand_errors(pred[t], seq.pose_3d[t].astype(np.float64), 0)[0]
                      for t in range(len(seq))])
    assert got["results"][0]["all_frames"]["mpjpe_mm"] == pytest.approx(expect, rel=1e-6)
    flipped = evaluate_sequences(model, [seq], spec, [4], joints)["results"][0]
    assert flipped["all_frames"]["mpjpe_mm"] != pytest.approx(expect, rel=1e-3)


MPI_NAMES = ["head_top", "neck", "right_shoulder", "right_elbow", "right_wrist",
             "left_shoulder", "left_elbow", "left_wrist", "right_hip", "right_knee",
             "right_ankle", "left_hip", "left_knee", "left_ankle", "pelvis", "spine", "head"]


def test_3dhp_upsampling_pck_and_both_auc_ranges_equal_a_hand_written_loop():
    rng = np.random.default_rng(2)
    names = MPI_NAMES
    perm = [names.index(n.replace("left", "#").replace("right", "left").replace("#", "right"))
            for n in names]
    joints = JointInfo(names, 14, perm)
    spec = WindowSpec(9, 2, (2, 4))
    seqs = [make_seq(rng, 21, 17, "TS1", subset="MPI-INF-3DHP"),
            make_seq(rng, 16, 17, "TS5", frame_start=3, subset="MPI-INF-3DHP")]
    model = Stub(spec.tokens, 17)
    scored = [names.index(n) for n in ("head_top", "neck", "right_shoulder", "left_shoulder",
                                       "right_elbow", "left_elbow", "right_wrist",
                                       "left_wrist", "right_hip", "left_hip", "right_knee",
                                       "left_knee", "right_ankle", "left_ankle")]
    fulls = []
    for seq in seqs:
        keep = [t for t in range(len(seq)) if (t + seq.frame_start) % 2 == 0]  # 25 Hz clock
        sub = EvalSequence(seq.pose_2d[keep], seq.pose_3d[keep],
                           frame_start=(seq.frame_start + keep[0]) // 2)
        slow = hand_full_rate(model, sub, spec, 4, perm)
        full = []
        for t in range(len(seq)):  # bilinear in time back to 50 Hz, ends held
            if t <= keep[0]:
                full.append(slow[0])
            elif t >= keep[-1]:
                full.append(slow[-1])
            else:
                i = max(i for i, k in enumerate(keep) if k <= t)
                w = (t - keep[i]) / (keep[i + 1] - keep[i])
                full.append((1 - w) * slow[i] + w * slow[i + 1])
        fulls.append(np.array(full))
        # ground truth near the prediction: errors spread over the 0-300 mm range
        seq.pose_3d = (fulls[-1] +
                       rng.normal(0, 0.07, fulls[-1].shape)).astype(np.float32)
    report = evaluate_sequences(model, seqs, spec, [4], joints)
    assert report["protocol"] == "3dhp" and report["model_fps"] == 25.0
    assert report["ground_truth"].startswith("the corpus's joints_3d_camera: annot3 ")
    univ = evaluate_sequences(model, seqs, spec, [4], joints, annot3="univ_annot3")
    assert "univ_annot3 (camera frame)" in univ["ground_truth"]
    per_seq_err, per_seq_mpjpe = {}, {}
    for seq, full in zip(seqs, fulls, strict=True):
        err, mp = [], []
        for t, p in enumerate(full):
            g = seq.pose_3d[t].astype(np.float64)
            err.append([1000 * math.dist(p[j] - p[14], g[j] - g[14]) for j in scored])
            mp.append(hand_errors(p, g, 14)[0])
        per_seq_err[seq.sequence], per_seq_mpjpe[seq.sequence] = np.array(err), mp

    def pck(e, thr):
        return 100 * np.mean(e <= thr)

    r = report["results"][0]
    everything = np.concatenate(list(per_seq_err.values()))
    a = r["all_frames"]
    assert a["pck150_pct"] == pytest.approx(pck(everything, 150), rel=1e-9)
    assert a["auc_0_150_pct"] == pytest.approx(
        np.mean([pck(everything, t) for t in range(0, 151, 5)]), rel=1e-9)
    assert a["auc_5_150_pct"] == pytest.approx(
        np.mean([pck(everything, t) for t in range(5, 151, 5)]), rel=1e-9)
    assert a["auc_0_150_pct"] < a["auc_5_150_pct"]  # 31 thresholds incl. 0 mm
    assert a["mpjpe_mm"] == pytest.approx(np.mean(sum(per_seq_mpjpe.values(), [])), rel=1e-6)
    for name, e in per_seq_err.items():
        got = r["per_sequence"][name]
        assert got["frames"] == len(e)
        assert got["pck150_pct"] == pytest.approx(pck(e, 150), rel=1e-9)
        assert got["auc_0_150_pct"] == pytest.approx(
            np.mean([pck(e, t) for t in range(0, 151, 5)]), rel=1e-9)
    assert 5 < a["pck150_pct"] < 95  # the test set exercises the thresholds
    assert "pelvis" not in r["pck_joints"] and len(r["pck_joints"]) == 14


def test_quick_scores_over_loader_batches_equal_hand_computations():
    """``evaluate`` (the quick scores of ``uplift.train``): per sample, the model's
    flip-averaged centre output against the centre frame's pose, joint by joint (MPJPE,
    N-MPJPE with the least-squares scale, P-MPJPE by Horn's closed form, PCK at 150 mm,
    AUC over 5:5:150 mm), averaged over samples across batches of unequal size."""
    from tests.test_uplift import horn_align
    from uplift.evaluate import evaluate

    rng = np.random.default_rng(8)
    m, j, perm = 5, 4, [0, 2, 1, 3]
    model = Stub(m, j)
    batches = []
    for b in (3, 1, 4):
        mask = rng.random((b, m)) < 0.6
        pose_2d = rng.normal(0, 0.3, (b, m, j, 2)) * mask[..., None, None]
        batches.append({"pose_2d": torch.tensor(pose_2d), "keyframe_mask": torch.tensor(mask),
                        "pose_3d": torch.tensor(rng.normal(0, 0.12, (b, m, j, 3)))})
    got = evaluate(model, batches, torch.tensor(perm), root=1)
    rows = {k: [] for k in ("mpjpe_mm", "n_mpjpe_mm", "p_mpjpe_mm", "pck150", "auc")}
    for batch in batches:
        mask = batch["keyframe_mask"]
        _, plain = model(batch["pose_2d"], mask)
        flip2d, flip3d = torch.tensor([-1.0, 1.0]), torch.tensor([-1.0, 1.0, 1.0])
        _, mirrored = model(batch["pose_2d"][:, :, perm] * flip2d, mask)
        pred = ((plain + mirrored[:, perm] * flip3d) / 2).double().numpy()
        for p, g in zip(pred, batch["pose_3d"][:, m // 2].numpy(), strict=True):
            p, g = p - p[1], g - g[1]
            err = [1000 * math.dist(a, b) for a, b in zip(p, g, strict=True)]
            scale = float(np.sum(p * g) / np.sum(p * p))
            rows["mpjpe_mm"].append(np.mean(err))
            rows["n_mpjpe_mm"].append(np.mean([1000 * math.dist(scale * a, b)
                                               for a, b in zip(p, g, strict=True)]))
            rows["p_mpjpe_mm"].append(np.mean([1000 * math.dist(a, b) for a, b in
                                               zip(horn_align(p, g), g, strict=True)]))
            rows["pck150"].append(np.mean([e <= 150 for e in err]))
            rows["auc"].append(np.mean([e <= t for e in err for t in range(5, 151, 5)]))
    assert set(got) == set(rows)
    for key, values in rows.items():
        assert len(values) == 8
        assert got[key] == pytest.approx(np.mean(values), rel=1e-5, abs=1e-6), key
    assert 0 < got["pck150"] < 1 and got["p_mpjpe_mm"] < got["mpjpe_mm"]


def test_validation_windows_follow_the_authors_training_validation():
    """Centres every 4th frame, the centre always a key-frame, s_in drawn per window from
    the training strides with a fixed seed: the same windows at every validation."""
    rng = np.random.default_rng(3)
    spec = WindowSpec(9, 2, (2, 4))
    seqs = [make_seq(rng, 19, 4, "Walking 1"), make_seq(rng, 10, 4, "Eating", frame_start=3)]
    joints = JointInfo(list("abcd"), 0, [0, 2, 1, 3])
    val = ValidationSet(seqs, spec, (2, 4), joints, centre_stride=4, seed=0)
    assert [j.centres.tolist() for j in val.jobs] == [[0, 4, 8, 12, 16], [0, 4, 8]]
    strides = np.concatenate([j.in_strides for j in val.jobs])
    assert set(strides.tolist()) == {2, 4}
    again = ValidationSet(seqs, spec, (2, 4), joints, centre_stride=4, seed=0)
    assert np.array_equal(strides, np.concatenate([j.in_strides for j in again.jobs]))
    model = Stub(spec.tokens, 4)
    got = val.score(model, batch_size=3)
    rows, acts = [], []
    for job in val.jobs:
        seq = seqs[job.seq]
        for t, s_in in zip(job.centres, job.in_strides, strict=True):
            x, m = hand_window(seq, int(t), spec, int(s_in), "centre")
            assert m[spec.tokens // 2]
            pred = hand_predict(model, seq, int(t), spec, int(s_in), [0, 2, 1, 3], "centre")
            rows.append(hand_errors(pred, seq.pose_3d[t].astype(np.float64), 0))
            acts.append(seq.action)
    rows, acts = np.array(rows), np.array(acts)
    assert got["mpjpe_mm"] == pytest.approx(rows[:, 0].mean(), rel=1e-6)
    assert got["aw_mpjpe_mm"] == pytest.approx(
        np.mean([rows[acts == a, 0].mean() for a in set(acts)]), rel=1e-6)


def test_report_files_have_the_papers_tables(tmp_path):
    rng = np.random.default_rng(4)
    spec = WindowSpec(9, 2, (2, 4))
    seqs = [make_seq(rng, 12, 4, a) for a in ("Directions 1", "Walking", "Smoking")]
    joints = JointInfo(list("abcd"), 0, [0, 2, 1, 3])
    report = evaluate_sequences(Stub(spec.tokens, 4), seqs, spec, [2, 4], joints)
    js, md = write_report(report, tmp_path / "rep", "stub")
    assert json.loads(js.read_text())["results"][1]["s_in"] == 4
    text = md.read_text()
    assert "| | Dir. | Disc. | Eat |" in text and "| WalkT. | Avg |" in text
    assert "| s_in | Key-frames | All frames |" in text
    row = next(line for line in text.splitlines() if line.startswith("| MPJPE (mm)"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    walk = report["results"][0]["all_frames"]["per_action"]["Walking"]["mpjpe_mm"]
    assert cells[1 + 13] == f"{walk:.1f}" and cells[2] == "–"  # Walk column, no Discussion
    assert markdown_report(report).count("s_in = 4, all frames") == 1


# ------------------------------------------------------------------ the tool on a corpus


def test_evaluate_and_predict_commands_on_a_human36m_corpus(h36m_prepared, tmp_path,
                                                              capsys):
    from uplift.cli import main
    from uplift.recipe import TrainConfig
    from uplift.train import train

    root, corpus = h36m_prepared
    cfg = TrainConfig(frames=9, out_stride=2, in_strides=(2, 4), batch_size=16,
                      steps_per_epoch=2, epochs=1, lr=1e-3, val_split="test",
                      val_centre_stride=8, device="cpu",
                      model=ModelConfig(d_joint=8, d_temp=16, spatial_blocks=1,
                                        temporal_blocks=1, heads=2, drop_path=0.0))
    history = train(corpus, tmp_path / "run", cfg)
    assert "aw_mpjpe_mm" in history[0]  # Human3.6M validation selects by AW-MPJPE
    best = torch.load(tmp_path / "run" / "best.pt", weights_only=True)
    assert best["best"]["metric"] == "aw_mpjpe_mm"
    ckpt = str(tmp_path / "run" / "best.pt")
    assert main(["evaluate", "--checkpoint", ckpt, "--corpus", str(corpus), "--device", "cpu",
                 "--out", str(tmp_path / "rep")]) == 0
    report = json.loads((tmp_path / "rep.json").read_text())
    assert report["protocol"] == "h36m" and [r["s_in"] for r in report["results"]] == [2, 4]
    r = report["results"][0]
    assert set(r["all_frames"]["per_action"]) == {"Walking", "Eating", "Directions"}
    assert r["all_frames"]["frames"] == 2 * 4 * (33 + 28 + 25)
    captured = capsys.readouterr()
    assert "| s_in | Key-frames |" in captured.out
    # Human3.6M data: no synthetic body model made it, so no notice anywhere
    assert "SYNTHETIC" not in captured.err + captured.out and "notice" not in report
    assert main(["predict", "--checkpoint", ckpt, "--input", str(root / "data_2d.npz"),
                 "--output", str(tmp_path / "p.npz"), "--device", "cpu"]) == 0
    with np.load(tmp_path / "p.npz", allow_pickle=True) as z:
        pos = z["positions_3d"].item()
        meta = z["metadata"].item()
    assert meta["s_in"] == 2 and len(pos["S9"]["Walking 1"]) == 4
    assert pos["S9"]["Walking 1"][0].shape == (33, 17, 3)
    assert main(["predict", "--checkpoint", ckpt, "--input", str(corpus), "--output",
                 str(tmp_path / "c.npz"), "--device", "cpu", "--in-stride", "2"]) == 0
    with np.load(tmp_path / "c.npz", allow_pickle=True) as z:
        cpos = z["positions_3d"].item()
    assert sorted(cpos) == ["S11", "S9"] and cpos["S11"]["Eating"][2].shape == (28, 17, 3)
    # the same 2D (the corpus stores the file's detections, same image sizes): same 3D
    np.testing.assert_allclose(cpos["S11"]["Eating"][2], pos["S11"]["Eating"][2], atol=1e-5)
    # root-relative as labelled: the root joint at zero, and the plain distance to the
    # ground truth made root-relative (no alignment of the prediction) is evaluate's MPJPE
    from uplift.evaluate import corpus_sequences

    seqs, _ = corpus_sequences(corpus, "test")
    preds = [cpos[s.subject][s.sequence].pop(0) for s in seqs]
    assert all(np.abs(p[:, 0]).max() < 1e-7 for p in preds)
    plain = np.concatenate([np.linalg.norm(p - (s.pose_3d - s.pose_3d[:, :1]), axis=-1)
                            .mean(-1) for p, s in zip(preds, seqs, strict=True)])
    assert 1000 * plain.mean() == pytest.approx(r["all_frames"]["mpjpe_mm"], abs=1e-3)
    assert main(["evaluate", "--checkpoint", ckpt, "--corpus", str(root)]) == 2


def test_unreadable_checkpoints_and_keypoint_files_are_one_line_errors(tmp_path, capsys):
    """A missing or foreign checkpoint and a keypoint file holding text are exit 2 with
    the file named, not a traceback."""
    from dataclasses import asdict

    from uplift.cli import main
    from uplift.model import UpliftUpsample
    from uplift.recipe import TrainConfig, config_to_mapping

    (tmp_path / "notes.pt").write_text("not a checkpoint")
    for name, says in (("missing.pt", "no such checkpoint file"),
                       ("notes.pt", "not a checkpoint of uplift train")):
        assert main(["evaluate", "--checkpoint", str(tmp_path / name), "--corpus",
                     str(tmp_path), "--device", "cpu"]) == 2
        err = capsys.readouterr().err
        assert f"{tmp_path / name}: {says}" in err and "Traceback" not in err
    mcfg = ModelConfig(tokens=5, d_joint=8, d_temp=16, spatial_blocks=1, temporal_blocks=1,
                       heads=2)
    cfg = TrainConfig(frames=9, out_stride=2, in_strides=(2, 4), model=mcfg)
    torch.save({"model": UpliftUpsample(mcfg).state_dict(), "model_config": asdict(mcfg),
                "train_config": config_to_mapping(cfg)}, tmp_path / "m.pt")
    texts = {"S1": {"Walking": [[[["left", "up"]] * 17] * 3]}}
    np.savez(tmp_path / "kp.npz", positions_2d=np.array(texts, dtype=object))
    assert main(["predict", "--checkpoint", str(tmp_path / "m.pt"), "--input",
                 str(tmp_path / "kp.npz"), "--output", str(tmp_path / "p.npz"),
                 "--device", "cpu"]) == 2
    err = capsys.readouterr().err
    assert "kp.npz: positions_2d S1/Walking camera 0: not an array of numbers" in err
    assert "Traceback" not in err
