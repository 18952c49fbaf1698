"""The experiments of ``uplift evaluate`` / ``predict`` against hand-written loops on small
synthetic test sets: the adaptive input stride's switch decisions, key-frames read and
scores; the s_out = s_in interpolation baseline; MPJPE per ground-truth velocity interval
with the CDF; MPI-INF-3DHP PCK / AUC per joint group and per activity; and the commands."""

from __future__ import annotations

import json
import math

import h5py
import numpy as np
import pytest
import torch

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import WindowSpec
from tests.test_uplift_eval import MPI_NAMES, Stub, hand_errors, make_seq
from uplift.adaptive import AdaptiveSetting, long_stride_velocities, switch_modes
from uplift.evaluate import JointInfo, sequence_jobs
from uplift.experiments import Experiments, evaluate_with_experiments
from uplift.speed import pose_velocity

# two threads on a shared 2-core machine are several times slower than one
pytestmark = pytest.mark.usefixtures("one_torch_thread")

PERM4 = [0, 2, 1, 3]
JOINTS4 = JointInfo(["a", "b", "c", "d"], 0, PERM4)


# ------------------------------------------------------------------ hand-written protocol


def window_by_hand(seq, t, spec, is_key):
    """The window centred on frame t, frame by frame: grid frames t + k s_out, outside the
    clip the first / last grid frame inside it; is_key(f) says whether grid frame f (a
    clip index, maybe outside) is a key-frame."""
    n, s_out, h = len(seq), spec.out_stride, (spec.tokens - 1) // 2
    inside = [t + k * s_out for k in range(-h, h + 1) if 0 <= t + k * s_out < n]
    rows, mask = [], []
    for k in range(-h, h + 1):
        f = t + k * s_out
        src = inside[0] if f < 0 else inside[-1] if f >= n else f
        rows.append(seq.pose_2d[src] if is_key(f) else np.zeros_like(seq.pose_2d[src]))
        mask.append(is_key(f))
    return np.array(rows, np.float32), np.array(mask)


def centre_by_hand(model, x, m, perm):
    """The flip-averaged centre output of one window."""
    x, m = torch.from_numpy(x)[None], torch.from_numpy(m)[None]
    with torch.no_grad():
        plain = model(x, m)[1][0].double().numpy()
        back = model(x[:, :, perm] * torch.tensor([-1.0, 1.0]), m)[1][0].double().numpy()
    return (plain + back[perm] * [-1.0, 1.0, 1.0]) / 2


def dense_by_hand(at, n):
    """Every frame from predictions at some frames {t: pose}: linear between the two
    nearest, the first / last one held outside."""
    known = sorted(at)
    out = []
    for t in range(n):
        if t <= known[0]:
            out.append(at[known[0]])
        elif t >= known[-1]:
            out.append(at[known[-1]])
        else:
            a = max(k for k in known if k <= t)
            b = min(k for k in known if k >= t)
            w = 0.0 if a == b else (t - a) / (b - a)
            out.append((1 - w) * at[a] + w * at[b])
    return np.array(out)


def fixed_key(seq, s_in):
    return lambda f: (f + seq.frame_start) % s_in == 0


def grid_predictions(model, seq, spec, is_key, perm):
    """The protocol: a centre at every multiple of s_out, linear in between."""
    at = {t: centre_by_hand(model, *window_by_hand(seq, t, spec, is_key), perm)
          for t in range(0, len(seq), spec.out_stride)}
    return dense_by_hand(at, len(seq))


def velocity_by_hand(poses, root, fps):
    v = [math.nan]
    for t in range(1, len(poses)):
        moved = [math.dist(poses[t][j] - poses[t][root], poses[t - 1][j] - poses[t - 1][root])
                 for j in range(len(poses[t]))]
        v.append(sum(moved) / len(moved) * fps)
    return v


def modes_by_hand(velocity, threshold, hold):
    """The switch as a state machine: short from a frame above the threshold on, long
    again at the hold-th frame in a row that is not."""
    short, calm, out = False, 0, []
    for v in velocity:
        if v == v and v > threshold:
            short, calm = True, 0
        elif short:
            calm += 1
            if calm == hold:
                short, calm = False, 0
        out.append(short)
    return out


def mpjpe_by_hand(pred, seq, root=0):
    return [hand_errors(pred[t], seq.pose_3d[t].astype(np.float64), root)[0]
            for t in range(len(seq))]


# ------------------------------------------------------------------ adaptive input stride


def test_switch_decisions_equal_a_hand_written_state_machine_and_are_causal():
    v = [math.nan, 0.1, 0.6, 0.2, 0.5, 0.2, 0.7, 0.1, 0.1, 0.1, 0.9]
    assert switch_modes(np.array(v), 0.5, 3).tolist() == \
        [False, False, True, True, True, False, True, True, True, False, True]
    assert switch_modes(np.array(v), 0.5, 1).tolist() == modes_by_hand(v, 0.5, 1)
    rng = np.random.default_rng(0)
    for hold in (1, 2, 5, 40):
        for threshold in (0.2, 0.5, 0.8):
            v = rng.uniform(0, 1, 60) * (rng.uniform(size=60) < 0.7)
            v[0] = np.nan
            got = switch_modes(v, threshold, hold)
            assert got.tolist() == modes_by_hand(v.tolist(), threshold, hold), (hold,
                                                                                threshold)
            t = 30   # the decisions up to t never change with what comes after it
            later = v.copy()
            later[t + 1:] = rng.uniform(0, 2, 60 - t - 1)
            assert (switch_modes(later, threshold, hold)[:t + 1] == got[:t + 1]).all()


def runs_by_hand(modes, long_, short):
    """[start, stop, stride] of each run of one mode, frame by frame."""
    runs = []
    for f, m in enumerate(modes):
        stride = short if m else long_
        if runs and runs[-1][2] == stride:
            runs[-1][1] = f + 1
        else:
            runs.append([f, f + 1, stride])
    return runs


def test_schedule_summary_equals_hand_counts():
    """Per clip: frames, 2D poses read (global index on a stride), switches to the short
    stride and the stride timeline, counted frame by frame; hold 1 is allowed, 0 not."""
    from uplift.adaptive import ReadSchedule, schedule_summary

    rng = np.random.default_rng(4)
    clips = [rng.random(37) < 0.4, np.zeros(12, bool), np.ones(9, bool),
             np.r_[np.ones(3, bool), np.zeros(5, bool), np.ones(1, bool)]]
    starts = [3, 0, 7, 1]
    got = schedule_summary([f"c{i}" for i in range(len(clips))],
                           [ReadSchedule(m, f0, 6, 2) for m, f0 in zip(clips, starts,
                                                                      strict=True)])
    for row, modes, f0 in zip(got, clips, starts, strict=True):
        read = sum((f + f0) % 6 == 0 or (m and (f + f0) % 2 == 0)
                   for f, m in enumerate(modes))
        switches = sum(1 for f, m in enumerate(modes) if m and (f == 0 or not modes[f - 1]))
        assert (row["frames"], row["frames_read"], row["switches_to_short"]) == \
            (len(modes), read, switches), row["name"]
        assert row["runs"] == runs_by_hand(modes, 6, 2), row["name"]
    assert got[0]["switches_to_short"] >= 3
    assert [r["switches_to_short"] for r in got[1:]] == [0, 1, 2]
    AdaptiveSetting(0.5, 1, 20, 5).check()
    with pytest.raises(ConfigError, match="--adaptive-hold must be >= 1 frame, got 0"):
        AdaptiveSetting(0.5, 0, 20, 5).check()


def test_adaptive_evaluation_equals_a_hand_written_loop():
    """Long-stride estimates -> their velocity -> the switch -> the key-frames read ->
    the same protocol with those key-frames, built frame by frame; the share of 2D poses
    read counted frame by frame."""
    rng = np.random.default_rng(1)
    spec = WindowSpec(17, 2, (2, 4, 8))
    # clip starts off the strides: key-frames follow the global frame index
    seqs = [make_seq(rng, 41, 4, "Walking", subset="AMASS"),
            make_seq(rng, 36, 4, "Running", frame_start=6, subset="AMASS"),
            make_seq(rng, 30, 4, "Jumping", frame_start=2, subset="AMASS")]
    model = Stub(spec.tokens, 4)
    long_, short = 8, 4
    velocities, fixed = [], []
    for seq in seqs:
        fixed.append(grid_predictions(model, seq, spec, fixed_key(seq, long_), PERM4))
        velocities.append(velocity_by_hand(fixed[-1], 0, seq.fps))
    # a threshold inside the range of the estimates' velocities, so the clips switch
    threshold = float(np.nanquantile(np.concatenate(velocities), 0.6))
    setting = AdaptiveSetting(threshold, 3, long_, short)
    report = evaluate_with_experiments(model, seqs, spec, [4, 8], JOINTS4,
                                       Experiments(adaptive=(setting,)), batch_size=5)
    errors, read, switches = [], 0, 0
    for seq, v in zip(seqs, velocities, strict=True):
        modes = modes_by_hand(v, threshold, 3)
        switches += sum(1 for a, b in zip(modes, modes[1:], strict=False) if b and not a)

        def is_key(f, seq=seq, modes=modes):
            g = f + seq.frame_start
            mode = modes[min(max(f, 0), len(seq) - 1)]
            return g % long_ == 0 or (mode and g % short == 0)
        read += sum(is_key(f) for f in range(len(seq)))
        errors += mpjpe_by_hand(grid_predictions(model, seq, spec, is_key, PERM4), seq)
    assert switches >= 3   # the test set switches to short and back
    got = report["adaptive"]["settings"][0]
    assert got["mpjpe_mm"] == pytest.approx(np.mean(errors), rel=1e-6)
    assert got["frames_read"] == read and got["share_read_pct"] == pytest.approx(
        100 * read / sum(len(s) for s in seqs))
    counts = {r["s_in"]: r["frames_read"] for r in report["adaptive"]["fixed"]}
    assert counts == {s: sum(sum((f + q.frame_start) % s == 0 for f in range(len(q)))
                             for q in seqs) for s in (4, 8)}
    assert counts[8] < read < counts[4]
    timelines = report["adaptive"]["timelines"]
    assert [t["name"] for t in timelines] == [s.name for s in seqs]
    for timeline, v in zip(timelines, velocities, strict=True):
        assert timeline["runs"] == runs_by_hand(modes_by_hand(v, threshold, 3), long_, short)
    assert sum(b - a for a, b, s in timelines[0]["runs"] if s == short) > 0


def test_the_refinement_hook_applies_to_the_adaptive_rows_too():
    """A post hook (the refinement) changes every pass alike: with one that puts every
    joint at the root, each fixed, interpolated and adaptive row scores the zero pose (the
    adaptive rows were scored without it)."""
    rng = np.random.default_rng(4)
    spec = WindowSpec(17, 2, (2, 4))
    seqs = [make_seq(rng, 30, 4, "Walking", subset="AMASS"),
            make_seq(rng, 26, 4, "Running", frame_start=3, subset="AMASS")]
    report = evaluate_with_experiments(
        Stub(spec.tokens, 4), seqs, spec, [2, 4], JOINTS4,
        Experiments(interpolate=True, adaptive=(AdaptiveSetting(0.0, 2, 4, 2),)),
        batch_size=5, post=lambda seq, job, pred: np.zeros_like(pred))
    zero = np.mean(np.concatenate([np.linalg.norm(s.pose_3d - s.pose_3d[:, :1], axis=-1)
                                   .mean(axis=1) for s in seqs])) * 1000
    rows = report["adaptive"]["fixed"] + report["adaptive"]["settings"]
    assert [r["mpjpe_mm"] for r in rows] == pytest.approx([zero] * len(rows), rel=1e-6)


# ------------------------------------------------------------------ interpolation, speed


def test_interpolation_baseline_and_speed_bins_equal_hand_written_loops():
    """Centres at the key-frames only (a clip without one: frame 0), linear in between;
    the velocity of the ground truth per frame, equal intervals, MPJPE per interval of
    every series, the CDF."""
    rng = np.random.default_rng(2)
    spec = WindowSpec(9, 2, (4, 8))
    seqs = [make_seq(rng, 23, 4, "Walking 1"), make_seq(rng, 18, 4, "Eating", frame_start=2),
            make_seq(rng, 5, 4, "Posing", frame_start=2)]      # no key-frame at s_in 8
    for seq in seqs:   # smooth ground truth: velocities spread over a few intervals
        steps = rng.normal(0, 0.004, seq.pose_3d.shape) * rng.uniform(0.2, 2, (len(seq), 1, 1))
        seq.pose_3d = (seq.pose_3d[:1] + np.cumsum(steps, axis=0)).astype(np.float32)
    model = Stub(spec.tokens, 4)
    report = evaluate_with_experiments(model, seqs, spec, [4, 8], JOINTS4,
                                       Experiments(interpolate=True, speed_bin_width_m_s=0.05),
                                       batch_size=4)
    series = {}
    for r, s_in in zip(report["interpolate"]["results"], (4, 8), strict=True):
        err, key, act, own = [], [], [], []
        for seq in seqs:
            keys = [t for t in range(len(seq)) if (t + seq.frame_start) % s_in == 0] or [0]
            at = {t: centre_by_hand(model, *window_by_hand(seq, t, spec,
                                                           fixed_key(seq, s_in)), PERM4)
                  for t in keys}
            err += mpjpe_by_hand(dense_by_hand(at, len(seq)), seq)
            own += mpjpe_by_hand(grid_predictions(model, seq, spec, fixed_key(seq, s_in),
                                                  PERM4), seq)
            key += [(t + seq.frame_start) % s_in == 0 for t in range(len(seq))]
            act += [seq.action] * len(seq)
        err, key, act = np.array(err), np.array(key), np.array(act)
        assert r["all_frames"]["mpjpe_mm"] == pytest.approx(err.mean(), rel=1e-6)
        assert r["key_frames"]["mpjpe_mm"] == pytest.approx(err[key].mean(), rel=1e-6)
        assert r["all_frames"]["aw_mpjpe_mm"] == pytest.approx(
            np.mean([err[act == a].mean() for a in set(act)]), rel=1e-6)
        # every key-frame is a window centre of the protocol here: same key-frame scores
        mine = next(x for x in report["results"] if x["s_in"] == s_in)
        assert r["key_frames"]["mpjpe_mm"] == pytest.approx(mine["key_frames"]["mpjpe_mm"])
        series[f"s_in {s_in}"], series[f"s_in {s_in}, interpolated"] = own, err
    assert report["interpolate"]["results"][1]["all_frames"]["mpjpe_mm"] != pytest.approx(
        next(x for x in report["results"] if x["s_in"] == 8)["all_frames"]["mpjpe_mm"])
    velocity = [v for seq in seqs for v in velocity_by_hand(seq.pose_3d.astype(np.float64),
                                                            0, seq.fps)]
    speed = report["speed"]
    width = 0.05
    index = []
    for v in velocity:
        k = None
        if v == v:
            k = 0
            while v >= (k + 1) * width:
                k += 1
        index.append(k)
    bins = max(k for k in index if k is not None) + 1
    assert bins >= 3 and speed["frames_without_velocity"] == 3
    assert speed["frames"] == [index.count(k) for k in range(bins)]
    assert speed["edges_m_s"] == pytest.approx([k * width for k in range(bins + 1)])
    known = len(velocity) - 3
    assert speed["cdf_pct"] == pytest.approx(
        [100 * sum(1 for k in index if k is not None and k <= b) / known
         for b in range(bins)])
    for label, err in series.items():
        for b in range(bins):
            picked = [e for e, k in zip(err, index, strict=True) if k == b]
            expect = sum(picked) / len(picked) if picked else math.nan
            assert speed["mpjpe_mm"][label][b] == pytest.approx(expect, rel=1e-6,
                                                                nan_ok=True), (label, b)


def test_speed_table_rows_hold_the_entry_numbers():
    """One markdown row per interval: its edges, frames, CDF and each series' MPJPE to
    0.1 mm, a dash for an empty interval (no frame: no MPJPE)."""
    from uplift.speed import speed_bins, speed_lines

    velocity = np.array([math.nan, 0.05, 0.07, 0.31, 0.36, math.nan])
    errors = {"s_in 5": np.array([9.0, 10.0, 20.0, 31.0, 41.0, 9.0])}
    lines = speed_lines(speed_bins(velocity, errors, 0.1))
    rows = [line for line in lines if line.startswith("| 0.")]
    assert rows == ["| 0.00-0.10 | 2 | 50.0 | 15.0 |", "| 0.10-0.20 | 0 | 50.0 | – |",
                    "| 0.20-0.30 | 0 | 50.0 | – |", "| 0.30-0.40 | 2 | 100.0 | 36.0 |"]
    assert any("2 first frames of clips have no velocity" in line for line in lines)


def test_velocity_of_a_known_motion():
    """One joint of four moving 0.01 m per frame away from a still root at 50 Hz:
    v = 0.01 * 50 / 4 m/s; moving the whole body (the root too) changes nothing."""
    poses = np.zeros((5, 4, 3))
    poses[:, 2, 0] = 0.01 * np.arange(5)
    v = pose_velocity(poses, 0, 50.0)
    assert math.isnan(v[0]) and v[1:] == pytest.approx([0.125] * 4)
    walked = poses + np.arange(5)[:, None, None] * [0.3, 0.0, 0.1]
    assert pose_velocity(walked, 0, 50.0)[1:] == pytest.approx([0.125] * 4)
    # the switch sees the estimates on the model's clock: 50 Hz clips at 25 Hz, same speed
    seq = make_seq(np.random.default_rng(9), 10, 4, "TS5", frame_start=1, fps=50.0)
    model_seqs, _, times = sequence_jobs([seq], WindowSpec(9, 2, (2, 4)), 4, 25.0)
    full = np.zeros((10, 4, 3))
    full[:, 2, 0] = 0.01 * np.arange(10)
    v = long_stride_velocities([full], times, model_seqs, 0)[0]
    assert times[0].tolist() == [1, 3, 5, 7, 9] and v[1:] == pytest.approx([0.125] * 4)


# ------------------------------------------------------------------ MPI-INF-3DHP breakdown

#: the dataset script's joint groups (mpii_get_pck_auc_joint_groups.m, 1-based there),
#: as 0-based indices into the test set's joint order
SCRIPT_GROUPS = {"Head": [0], "Neck": [1], "Shou": [2, 5], "Elbow": [3, 6], "Wrist": [4, 7],
                 "Hip": [8, 11], "Knee": [9, 12], "Ankle": [10, 13]}
PARTS = {"head": [0, 1], "torso": [2, 5, 8, 11], "arms": [3, 6, 4, 7],
         "legs": [9, 12, 10, 13]}
ACTIVITY_NAMES = ["Standing/Walking", "Exercising", "Sitting", "Reaching/Crouching",
                  "On The Floor", "Sports", "Miscellaneous"]


def write_activities(path, labels):
    """An annot_data.mat holding activity_annotation as MATLAB v7.3 stores (T, 1)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "a") as f:
        f.create_dataset("activity_annotation", data=np.asarray(labels, float)[None, :])


def pck_by_hand(errors, threshold):
    return 100 * sum(1 for e in errors if e <= threshold) / len(errors)


def mpi_joints():
    perm = [MPI_NAMES.index(n.replace("left", "#").replace("right", "left")
                            .replace("#", "right")) for n in MPI_NAMES]
    return JointInfo(MPI_NAMES, 14, perm)


def test_3dhp_joint_groups_and_activities_equal_a_hand_written_loop(tmp_path):
    rng = np.random.default_rng(3)
    spec = WindowSpec(9, 2, (2, 4))
    joints = mpi_joints()
    labels = {"TS1": rng.integers(1, 4, 80), "TS3": rng.choice([2, 5, 6], 60)}
    for name, lab in labels.items():
        write_activities(tmp_path / name / "annot_data.mat", lab)
    seqs = [make_seq(rng, 24, 17, "TS1", subset="MPI-INF-3DHP", fps=25.0),
            make_seq(rng, 20, 17, "TS1", frame_start=30, subset="MPI-INF-3DHP", fps=25.0),
            make_seq(rng, 26, 17, "TS3", frame_start=12, subset="MPI-INF-3DHP", fps=25.0)]
    model = Stub(spec.tokens, 17)
    frame_err, frame_seq, frame_act, frame_mpjpe = [], [], [], []
    for seq in seqs:
        pred = grid_predictions(model, seq, spec, fixed_key(seq, 4), joints.flip_perm)
        seq.pose_3d = (pred + rng.normal(0, 0.07, pred.shape)).astype(np.float32)
        for t in range(len(seq)):
            p, g = pred[t], seq.pose_3d[t].astype(np.float64)
            frame_err.append([1000 * math.dist(p[j] - p[14], g[j] - g[14]) for j in range(17)])
            frame_seq.append(seq.sequence)
            frame_act.append(ACTIVITY_NAMES[labels[seq.sequence][seq.frame_start + t] - 1])
            frame_mpjpe.append(hand_errors(p, g, 14)[0])
    report = evaluate_with_experiments(model, seqs, spec, [4], joints,
                                       Experiments(mpi_root=tmp_path), batch_size=6)
    got = report["mpi_breakdown"]["results"][0]
    frame_err = np.array(frame_err)
    rows = {("per_sequence", s): [i for i, x in enumerate(frame_seq) if x == s]
            for s in ("TS1", "TS3")}
    rows.update({("per_activity", a): [i for i, x in enumerate(frame_act) if x == a]
                 for a in set(frame_act)})
    rows[("all",)] = list(range(len(frame_err)))
    assert set(got["per_activity"]) == set(frame_act) and len(set(frame_act)) == 5
    for where, frames in rows.items():
        entry = got
        for key in where:
            entry = entry[key]
        assert entry["frames"] == len(frames)
        assert entry["mpjpe_mm"] == pytest.approx(np.mean([frame_mpjpe[i] for i in frames]),
                                                  rel=1e-6)
        for table, groups in (("groups", SCRIPT_GROUPS), ("parts", PARTS),
                              ("total", {None: list(range(14))})):
            for group, cols in groups.items():
                errors = [frame_err[i, c] for i in frames for c in cols]
                scores = entry[table] if group is None else entry[table][group]
                assert scores["pck150_pct"] == pytest.approx(pck_by_hand(errors, 150))
                assert scores["auc_0_150_pct"] == pytest.approx(
                    np.mean([pck_by_hand(errors, t) for t in range(0, 151, 5)]))
    assert 5 < got["all"]["total"]["pck150_pct"] < 95   # the thresholds are exercised
    # the script's Total is the overall PCK / AUC of the protocol
    overall = report["results"][0]["all_frames"]
    assert got["all"]["total"]["pck150_pct"] == pytest.approx(overall["pck150_pct"])
    assert got["all"]["total"]["auc_0_150_pct"] == pytest.approx(overall["auc_0_150_pct"])


# ------------------------------------------------------------------ the commands


def test_the_commands_on_an_mpi_inf_3dhp_corpus(tmp_path, capsys, monkeypatch):
    """evaluate with every experiment on a corpus made by ``mocap-pipeline 3dhp-test``,
    predict --adaptive, their --help, and bad options as one line and exit 2; the
    experiment figures drawn once, outside the command (drawing is slow)."""
    from dataclasses import asdict

    import uplift.cli
    from mocap_pipeline.cli import main as pipeline
    from tests.test_mpi_inf_3dhp import write_sequence
    from uplift.cli import main
    from uplift.experiment_figures import write_experiment_figures
    from uplift.model import ModelConfig, UpliftUpsample
    from uplift.recipe import TrainConfig, config_to_mapping

    root = tmp_path / "3dhp"
    for name, invalid, seed in (("TS1", (10, 13), 0), ("TS5", (0, 2), 1)):
        write_sequence(root / name / "annot_data.mat", frames=40, invalid=invalid, seed=seed)
        write_activities(root / name / "annot_data.mat", [1] * 20 + [6] * 20)
    corpus = tmp_path / "corpus"
    assert pipeline(["3dhp-test", "--root", str(root), "--output", str(corpus)]) == 0
    joints = mpi_joints()
    mcfg = ModelConfig(tokens=5, num_joints=17, d_joint=8, d_temp=16, spatial_blocks=1,
                       temporal_blocks=1, heads=2)
    torch.manual_seed(0)
    torch.save({"model": UpliftUpsample(mcfg).state_dict(), "model_config": asdict(mcfg),
                "train_config": config_to_mapping(TrainConfig(frames=9, out_stride=2,
                                                              in_strides=(2, 4), model=mcfg)),
                "joints": {"names": joints.names, "root": 14, "flip_perm": joints.flip_perm}},
               tmp_path / "m.pt")
    ckpt = str(tmp_path / "m.pt")
    capsys.readouterr()
    pages = []
    monkeypatch.setattr(uplift.cli, "_evaluation_pictures", lambda *a: pages.append(a))
    assert main(["evaluate", "--checkpoint", ckpt, "--corpus", str(corpus), "--device", "cpu",
                 "--out", str(tmp_path / "rep"), "--3dhp-root", str(root), "--adaptive",
                 "--adaptive-threshold", "0.5", "5", "--adaptive-hold", "4",
                 "--upsample", "interpolate", "--speed"]) == 0
    out = capsys.readouterr().out
    for heading in ("## Interpolation baseline", "## Adaptive input stride",
                    "## MPJPE against the ground-truth pose velocity",
                    "## MPI-INF-3DHP per joint group and per activity", "| Sports |"):
        assert heading in out, heading
    report = json.loads((tmp_path / "rep.json").read_text())
    assert set(report["mpi_breakdown"]["results"][0]["per_activity"]) == {"Standing/Walking",
                                                                          "Sports"}
    assert [r["label"] for r in report["adaptive"]["settings"]] == \
        ["adaptive 4->2, 0.5 m/s, hold 4", "adaptive 4->2, 5 m/s, hold 4"]
    assert len(pages) == 1
    report["adaptive"]["timelines"] = report["adaptive"]["timelines"][:1]
    drawn = write_experiment_figures(report, tmp_path / "rep")
    assert [p.name for p, _ in drawn] == ["rep_adaptive.png", "rep_timelines.png",
                                          "rep_speed.png"]
    assert all(p.stat().st_size > 1000 for p, _ in drawn)
    assert main(["predict", "--checkpoint", ckpt, "--input", str(corpus), "--output",
                 str(tmp_path / "p.npz"), "--device", "cpu", "--adaptive",
                 "--adaptive-threshold", "0.5", "--adaptive-hold", "4"]) == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    with np.load(tmp_path / "p.npz", allow_pickle=True) as z:
        meta = z["metadata"].item()
    seqs = meta["adaptive"]["sequences"]
    assert meta["adaptive"]["long_stride"] == 4 and len(seqs) == 3
    assert summary["share_read_pct"] == pytest.approx(
        100 * sum(s["frames_read"] for s in seqs) / sum(s["frames"] for s in seqs), abs=0.01)
    for args, says in (
            (["--adaptive", "--adaptive-strides", "8", "2"], "--adaptive-strides [8] not "
             "among the model's training strides [2, 4]"),
            (["--3dhp-root", str(tmp_path)], f"{tmp_path / 'TS1' / 'annot_data.mat'}: no "
             "such file; --3dhp-root must be")):
        assert main(["evaluate", "--checkpoint", ckpt, "--corpus", str(corpus), "--device",
                     "cpu", "--out", str(tmp_path / "bad")] + args) == 2
        err = [line for line in capsys.readouterr().err.splitlines()
               if not line.startswith("uplift: evaluating")]
        assert len(err) == 1 and says in err[0], err
    for command, flags in (("evaluate", ("--adaptive-threshold", "--adaptive-hold",
                                         "--adaptive-strides", "--upsample", "--speed",
                                         "--speed-bin-width", "--3dhp-root", "--timelines")),
                           ("predict", ("--adaptive", "--adaptive-threshold"))):
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        text = capsys.readouterr().out
        assert done.value.code == 0 and all(f in text for f in flags), command
