"""Pictures of the training package: the baselines a run must beat, the learning curve at
the end of training (and on Ctrl-C), the evaluation tables, figure and page, and
``uplift predict --preview``."""

from __future__ import annotations

import json
import sys
import types
from html.parser import HTMLParser

import numpy as np
import pytest
import torch

from tests.helpers import chromium_or_skip, run_chromium, tiny_config
from tests.test_uplift_eval import Stub
from uplift.evaluate import EvalSequence, JointInfo, evaluate_sequences

pytestmark = pytest.mark.usefixtures("one_torch_thread")

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"






class ConstantPose(torch.nn.Module):
    """A "model" that ignores its input: every centre output is `pose` (J, 3)."""

    def __init__(self, pose: np.ndarray) -> None:
        super().__init__()
        self.pose = torch.as_tensor(pose, dtype=torch.float32)

    def forward(self, pose_2d, mask):
        b, m, j, _ = pose_2d.shape
        return torch.zeros(b, m, j, 3), self.pose.expand(b, j, 3).clone()


# ------------------------------------------------------------------ baselines


def test_pose_baselines_equal_numbers_worked_by_hand():
    from uplift.baselines import mean_root_relative_pose, pose_baselines

    # two training poses of 2 joints (root 0): root-relative (0,0,0),(1,0,0) and
    # (0,0,0),(0,0,3): mean joint 1 at (0.5, 0, 1.5)
    train = [np.array([[[0, 0, 0], [1, 0, 0]]], float), np.array([[[1, 1, 1], [1, 1, 4]]])]
    mean = mean_root_relative_pose(train, root=0)
    np.testing.assert_allclose(mean, [[0, 0, 0], [0.5, 0, 1.5]])
    # one validation pose, joint 1 at (0, 0, 1) from the root: the mean pose misses it by
    # |(0.5, 0, 0.5)| = 0.7071 m, the zero pose by 1 m; the root is never wrong
    got = pose_baselines(mean, np.array([[[5, 5, 5], [5, 5, 6]]], float), root=0)
    assert got["mean_pose_mpjpe_mm"] == pytest.approx(1000 * 0.5 ** 0.5 / 2)
    assert got["zero_pose_mpjpe_mm"] == pytest.approx(500.0)


def test_run_baselines_equal_a_loop_over_the_corpus_and_a_constant_model(tmp_path,
                                                                         parquet_corpus):
    """The baselines of a run: by a frame-by-frame loop over the corpus, and as the
    validation score of models that output the mean pose / zeros whatever the input."""
    from uplift.baselines import BASELINES_FILE, mean_root_relative_pose, run_baselines
    from uplift.evaluate import corpus_sequences
    from uplift.train import baseline_scores
    from uplift.training import setup

    corpus = parquet_corpus[0]
    cfg = tiny_config(val_centre_stride=7)
    train_seqs, joints = corpus_sequences(corpus, "train")
    total, count = np.zeros((17, 3)), 0
    for s in train_seqs:
        for pose in s.pose_3d.astype(np.float64):
            total += pose - pose[joints.root]
            count += 1
    mean = total / count
    errs_mean, errs_zero = [], []
    for s in corpus_sequences(corpus, "val")[0]:
        for t in range(0, len(s), 7):
            g = s.pose_3d[t].astype(np.float64) - s.pose_3d[t, joints.root]
            errs_mean.append(np.mean([np.linalg.norm(mean[j] - g[j]) for j in range(17)]))
            errs_zero.append(np.mean([np.linalg.norm(g[j]) for j in range(17)]))
    (tmp_path / "run").mkdir()
    t = setup(corpus, tmp_path / "run", cfg)
    got = run_baselines(t)
    assert got["mean_pose_mpjpe_mm"] == pytest.approx(1000 * np.mean(errs_mean), rel=1e-5)
    assert got["zero_pose_mpjpe_mm"] == pytest.approx(1000 * np.mean(errs_zero), rel=1e-5)
    assert baseline_scores(corpus, cfg) == pytest.approx(got, rel=1e-9)
    assert json.loads((tmp_path / "run" / BASELINES_FILE).read_text())["of"][
        "val_centre_stride"] == 7
    # validation scores of input-blind models are the baselines
    np.testing.assert_allclose(mean_root_relative_pose(
        [s.pose_3d for s in train_seqs], joints.root), mean, atol=1e-9)
    for key, pose in (("mean_pose_mpjpe_mm", mean), ("zero_pose_mpjpe_mm", np.zeros((17, 3)))):
        score = t.val.score(ConstantPose(pose), flip_average=False)["mpjpe_mm"]
        assert score == pytest.approx(got[key], rel=1e-5), key


# ------------------------------------------------------------------ the learning curve


def _labels(ax) -> dict[str, object]:
    handles, labels = ax.get_legend_handles_labels()
    return dict(zip(labels, handles, strict=True))


def test_learning_curve_at_the_end_of_training_and_on_ctrl_c(tmp_path, parquet_corpus):
    from uplift.figures import LEARNING_CURVE, learning_curve_figure
    from uplift.train import TrainingInterrupted, train

    corpus = parquet_corpus[0]
    notes: list[str] = []
    history = train(corpus, tmp_path / "run", tiny_config(), note=notes.append)
    png = tmp_path / "run" / LEARNING_CURVE
    assert png.read_bytes()[:8] == PNG_MAGIC
    assert f"learning curve: {png}" in notes
    base = json.loads((tmp_path / "run" / "baselines.json").read_text())
    fig = learning_curve_figure(history, base, best={"metric": "mpjpe_mm", "step": 4,
                                                     "value": history[0]["mpjpe_mm"]})
    lines = _labels(fig.axes[0])
    loss = next(h for k, h in lines.items() if k.startswith("training loss"))
    np.testing.assert_allclose(loss.get_xdata(), [4, 8])
    np.testing.assert_allclose(loss.get_ydata(), [1000 * r["train_loss_m"] for r in history])
    val = lines["val MPJPE (mm)"]
    np.testing.assert_allclose(val.get_ydata(), [r["mpjpe_mm"] for r in history])
    assert {"val N-MPJPE (mm)", "val P-MPJPE (mm)"} <= set(lines)
    for key, word in (("mean_pose_mpjpe_mm", "mean training pose"),
                      ("zero_pose_mpjpe_mm", "zero pose")):
        line = next(h for k, h in lines.items() if k.startswith(word))
        assert list(line.get_ydata()) == [base[key]] * 2          # a horizontal line
    assert any(k.startswith("best.pt: val MPJPE") for k in lines)

    with pytest.raises(TrainingInterrupted):  # Ctrl-C after epoch 1 of 2: one point
        train(corpus, tmp_path / "cut", tiny_config(), on_step=lambda step: step == 6)
    assert (tmp_path / "cut" / LEARNING_CURVE).read_bytes()[:8] == PNG_MAGIC


def test_without_matplotlib_no_figure_is_said_once(tmp_path, monkeypatch):
    from uplift.figures import LEARNING_CURVE, write_learning_curve

    run = types.SimpleNamespace(history=[], best=None)
    t = types.SimpleNamespace(run=run, out=tmp_path, val=None)
    said: list[str] = []
    assert write_learning_curve(t, said.append) is None        # no epoch ended yet
    assert said == [f"no epoch ended yet: no {LEARNING_CURVE}"]
    run.history = [{"steps": 4, "train_loss_m": 0.5}]
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)   # import fails
    said.clear()
    assert write_learning_curve(t, said.append) is None
    assert len(said) == 1 and "matplotlib" in said[0] and "pip install" in said[0]
    assert not (tmp_path / LEARNING_CURVE).exists()


# ------------------------------------------------------------------ evaluation


@pytest.fixture(scope="module")
def h36m_report():
    rng = np.random.default_rng(4)
    seqs = []
    for k, a in enumerate(("Directions 1", "Walking", "WalkTogether", "Walking 2")):
        n = 14 + k
        seqs.append(EvalSequence(rng.normal(0, 0.3, (n, 4, 2)).astype(np.float32),
                                 rng.normal(0, 0.3, (n, 4, 3)).astype(np.float32),
                                 name=f"S9/{a}", subject="S9", sequence=a,
                                 subset="Human3.6M", frame_start=k))
    from mocap_pipeline.loader import WindowSpec

    spec = WindowSpec(9, 2, (2, 4))
    joints = JointInfo(list("abcd"), 0, [0, 2, 1, 3])
    return evaluate_sequences(Stub(spec.tokens, 4), seqs, spec, [2, 4], joints)


def _table(text: str, title: str) -> list[list[str]]:
    lines = text.splitlines()
    i = lines.index(title)
    rows = []
    for line in lines[i + 2:]:
        if not line.startswith("|"):
            break
        rows.append([c.strip() for c in line.strip("|").split("|")])
    return [rows[0]] + rows[2:]


def test_per_action_and_stride_tables(h36m_report):
    from uplift.report import markdown_report

    text = markdown_report(h36m_report)
    rows = _table(text, "MPJPE (mm) ↓ per action and s_in (all frames and key-frames only):")
    assert rows[0] == ["action", "s_in = 2, all", "s_in = 2, key", "s_in = 4, all",
                       "s_in = 4, key"]
    # the paper's order (not the alphabet's: WalkTogether < Walking)
    assert [r[0] for r in rows[1:]] == ["Directions", "Walking", "WalkTogether", "AW"]
    by = {r[0]: r[1:] for r in rows[1:]}
    for c, (k, fs) in enumerate([(0, "all_frames"), (0, "key_frames"), (1, "all_frames"),
                                 (1, "key_frames")]):
        per = h36m_report["results"][k][fs]["per_action"]
        for a in ("Directions", "Walking", "WalkTogether"):
            assert by[a][c] == f"{per[a]['mpjpe_mm']:.1f}"
        # AW: the mean of the action rows (to the rounding of three cells)
        assert float(by["AW"][c]) == pytest.approx(
            np.mean([float(by[a][c]) for a in ("Directions", "Walking", "WalkTogether")]),
            abs=0.1)
    assert "P-MPJPE (mm) ↓ per action and s_in" in text
    assert "per action and s_in" not in markdown_report({**h36m_report, "protocol": "frames"})


def test_evaluation_figure_bars(h36m_report):
    from uplift.figures import evaluation_figure

    fig = evaluation_figure(h36m_report, "stub")
    strides, actions = fig.axes
    assert [c.get_label() for c in strides.containers] == ["all frames", "key-frames"]
    for c, fs in zip(strides.containers, ("all_frames", "key_frames"), strict=True):
        np.testing.assert_allclose([b.get_height() for b in c],
                                   [r[fs]["aw_mpjpe_mm"] for r in h36m_report["results"]])
    assert [t.get_text() for t in strides.get_xticklabels()] == ["2", "4"]
    assert [c.get_label() for c in actions.containers] == ["s_in 2", "s_in 4"]
    assert [t.get_text() for t in actions.get_xticklabels()] == ["Directions", "Walking",
                                                                "WalkTogether"]
    walking = h36m_report["results"][1]["all_frames"]["per_action"]["Walking"]["mpjpe_mm"]
    assert actions.containers[1][1].get_height() == pytest.approx(walking)
    assert len(evaluation_figure({**h36m_report, "protocol": "frames"}).axes) == 1


class _Page(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.images, self.tables, self.ids = [], 0, set()

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.ids |= {a["id"]} if "id" in a else set()
        self.images += [a["src"]] if tag == "img" else []
        self.tables += tag == "table"


def test_evaluation_page_holds_the_figure_and_every_table(h36m_report, tmp_path):
    from uplift.eval_page import write_evaluation_page
    from uplift.report import markdown_report, write_report

    _, md = write_report(h36m_report, tmp_path / "eval_test", "stub")
    png, page = write_evaluation_page(h36m_report, md.read_text(), tmp_path / "eval_test",
                                      "stub")
    assert png == tmp_path / "eval_test.png" and png.read_bytes()[:8] == PNG_MAGIC
    p = _Page()
    p.feed(page.read_text())
    assert p.images == ["eval_test.png"]
    markdown = markdown_report(h36m_report)
    # per s_in; per action for each s_in and frame set; per action x s_in, two scores
    assert p.tables == markdown.count("\n|---") == 1 + 2 * 2 + 2


def test_evaluation_page_renders_in_a_headless_browser(h36m_report, tmp_path):
    chromium_or_skip()
    from uplift.eval_page import write_evaluation_page
    from uplift.report import write_report

    _, md = write_report(h36m_report, tmp_path / "ev", "stub")
    _, page = write_evaluation_page(h36m_report, md.read_text(), tmp_path / "ev", "stub")
    shot = tmp_path / "shot.png"
    done = run_chromium([f"--screenshot={shot}", "--window-size=1300,900",
                         page.resolve().as_uri()], tmp_path)
    assert shot.is_file(), done.stderr[-2000:]
    from PIL import Image

    image = np.asarray(Image.open(shot).convert("RGB"), dtype=np.int16)
    assert image.shape == (900, 1300, 3) and image.std() > 20     # not blank
    # the bars drew (blue / orange); text, tables and a broken-image icon are grey
    saturation = image.max(-1) - image.min(-1)
    assert (saturation > 80).mean() > 0.01
    dom = run_chromium(["--dump-dom", page.resolve().as_uri()], tmp_path).stdout
    p = _Page()
    p.feed(dom)
    assert "evaluation-figure" in p.ids and "table-1" in p.ids and p.images == ["ev.png"]


# ------------------------------------------------------------------ predict --preview


def walking_sequence(frames: int = 12):
    """An h36m17 skeleton whose arms swing: 2D (pixels of a 1000 x 800 image, normalised),
    a prediction that turns about the vertical and a ground truth."""
    from mocap_pipeline.cameras import normalize_pixels
    from mocap_pipeline.regressors import load_joint_set

    js = load_joint_set("h36m17")
    rng = np.random.default_rng(0)
    rest = rng.normal(0, 0.25, (17, 3))
    rest[0] = 0
    t = np.arange(frames)[:, None, None]
    gt = rest[None] + 0.1 * np.sin(t / 2.0) * np.array([1.0, 0, 0])
    gt = gt - gt[:, :1]
    angle = t[..., 0] / frames * np.pi                         # (T, 1)
    pred = gt.copy()
    pred[..., 0] = np.cos(angle) * gt[..., 0] - np.sin(angle) * gt[..., 2]
    pred[..., 2] = np.sin(angle) * gt[..., 0] + np.cos(angle) * gt[..., 2]
    pixels = 500 + 300 * gt[..., :2] + [0, -100]
    seq = EvalSequence(normalize_pixels(pixels, 1000, 800).astype(np.float32),
                       gt.astype(np.float32), name="S9/Walking#0", subject="S9",
                       sequence="Walking", fps=10.0, image_size_px=(1000.0, 800.0))
    return seq, pred, js, pixels


def test_prediction_preview_gif_moves_and_draws_the_prediction(tmp_path):
    from PIL import Image, ImageSequence

    from mocap_pipeline.report.viz import new_figure
    from uplift.prediction_preview import (
        FADED,
        PredictionPanels,
        clip_views,
        keyframes,
        write_prediction_preview,
    )

    seq, pred, js, pixels = walking_sequence()
    out = write_prediction_preview(seq, pred, tmp_path / "p.gif", names=js.names,
                                   parents=js.parents, s_in=4, ground_truth=True, frames=5,
                                   dpi=40)
    with Image.open(out) as gif:
        frames = [np.asarray(f.convert("RGB"), dtype=np.int16)
                  for f in ImageSequence.Iterator(gif)]
    assert len(frames) == 5
    assert all(np.abs(frames[0] - f).mean() > 0.5 for f in frames[1:])  # it moves
    # the panels show the 2D pixels, the prediction (not the ground truth) and the truth
    views = clip_views(seq, pred, js.names, js.parents, ground_truth=True)
    panels = PredictionPanels(new_figure("test"), views, keyframes(seq, 4), (1, 3), [1, 2, 3])
    bones = [(p, j) for j, p in enumerate(js.parents) if p >= 0]
    for t in (3, 4):
        panels.show(t)
        for line, (p, j) in zip(panels.image.bone_lines, bones, strict=True):
            np.testing.assert_allclose(np.column_stack(line.get_data()), pixels[t, [p, j]],
                                       atol=1e-3)
        assert panels.image.bone_lines[0].get_alpha() == (1.0 if t == 4 else FADED)
        for space, truth in zip(panels.spaces, (pred, seq.pose_3d), strict=True):
            x, y, z = space.bone_lines[0].get_data_3d()
            p, j = bones[0]
            # the 3D axes show x right, z depth, -y up
            np.testing.assert_allclose([x, y, z], [truth[t, [p, j], 0], truth[t, [p, j], 2],
                                                   -truth[t, [p, j], 1]], atol=1e-6)
    err = np.linalg.norm(pred[4] - seq.pose_3d[4], axis=-1).mean() * 1000
    assert f"MPJPE {err:.0f} mm" in panels.spaces[1].title.get_text()


def test_predict_preview_command_on_a_corpus(tmp_path, parquet_corpus, capsys):
    from uplift.cli import main
    from uplift.evaluate import corpus_sequences
    from uplift.train import train

    corpus = parquet_corpus[0]
    train(corpus, tmp_path / "run", tiny_config(epochs=1, steps_per_epoch=1))
    clip = corpus_sequences(corpus, "val")[0][1].name
    args = ["predict", "--checkpoint", str(tmp_path / "run"), "--input", str(corpus),
            "--split", "val", "--output", str(tmp_path / "p.npz"), "--device", "cpu"]
    assert main(args + ["--preview", str(tmp_path / "p.png"), "--preview-sequence",
                        clip[:-1]]) == 2                   # a wrong name: close matches
    assert repr(clip) in capsys.readouterr().err and not (tmp_path / "p.npz").exists()
    assert main(args + ["--preview", str(tmp_path / "p.png"), "--preview-sequence",
                        clip]) == 0
    summary = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert summary["preview"] == str(tmp_path / "p.png") and summary["preview_sequence"] == clip
    assert (tmp_path / "p.png").read_bytes()[:8] == PNG_MAGIC


def test_a_missing_browser_fails_where_one_is_required(monkeypatch, tmp_path):
    from tests import helpers

    def outcome() -> type:
        try:
            helpers.chromium_or_skip()
        except BaseException as stop:  # pytest's skip and fail are BaseExceptions
            return type(stop)
        return type(None)

    monkeypatch.setattr(helpers, "CHROMIUM", tmp_path / "no-chromium")
    monkeypatch.delenv(helpers.REQUIRE_BROWSER, raising=False)
    assert outcome() is pytest.skip.Exception
    monkeypatch.setenv(helpers.REQUIRE_BROWSER, "1")
    assert outcome() is pytest.fail.Exception
