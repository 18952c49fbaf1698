"""The rest of the authors' training, each part against an oracle made from their own code
(tests/data/authors_*; see each README): their loss (ground truth root-relative, prediction
not), fp32, their window edges, their tfa AdamW step for step, their lockstep key-frame
draws at N = 81, and the last weights evaluated for the Human3.6M recipes."""

from __future__ import annotations

import dataclasses
import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.loader import Corpus, PoseWindows, WindowSpec
from uplift.model import ModelConfig, UpliftUpsample
from uplift.recipe import RECIPES, TrainConfig, load_recipe

pytestmark = pytest.mark.usefixtures("one_torch_thread", "no_synthetic_notice")

DATA = Path(__file__).parent / "data"
TINY = ["frames=9", "out_stride=2", "steps_per_epoch=3", "batch_size=16",
        "centre_stride=3", "val_centre_stride=4", "device=cpu", "model.d_joint=8",
        "model.d_temp=16", "model.spatial_blocks=1", "model.temporal_blocks=1",
        "model.heads=2", "model.drop_path=0.0"]


def npz(name: str) -> dict[str, np.ndarray]:
    with np.load(DATA / name / f"{name}.npz") as z:
        return {k: z[k] for k in z.files}


# ------------------------------------------------------------------ a. the loss

LOSS_CASES = ("n41_b3_near", "n71_b2_near", "n41_b2_random", "n9_b4_rootoff")


class Fixed(torch.nn.Module):
    """Stands in for the model: returns given predictions (and holds one parameter, so a
    train step can run its optimiser)."""

    def __init__(self, sequence: np.ndarray, centre: np.ndarray) -> None:
        super().__init__()
        self.sequence, self.centre = torch.from_numpy(sequence), torch.from_numpy(centre)
        self.w = torch.nn.Parameter(torch.zeros(()))

    def forward(self, pose_2d, mask):
        return self.sequence + 0 * self.w, self.centre + 0 * self.w


def mpjpe_both_by_hand(gt, seq, cen, root):
    """The other rule, in float64 numpy: prediction and ground truth both root-relative."""
    rel = lambda p: p - p[..., root:root + 1, :]  # noqa: E731
    g, s, c = rel(gt.astype(np.float64)), rel(seq.astype(np.float64)), rel(cen.astype(
        np.float64))
    return 0.5 * np.linalg.norm(g - s, axis=-1).mean() + \
        0.5 * np.linalg.norm(g[:, len(gt[0]) // 2] - c, axis=-1).mean()


@pytest.mark.parametrize("case", LOSS_CASES)
def test_training_loss_is_the_authors(case):
    """A train step of each recipe returns the loss their train.py computes for the same
    predictions (ground truth root-relative, prediction as it is; root = their index 6),
    its two terms too; ``loss_root: both`` the MPJPE loss instead. Float32 sums over at
    most 4.8 k joints: rel 1e-6 (the README: float64 numpy matches to 1e-7); the rules
    differ by 17 % to 330 %."""
    from uplift.metrics import uplift_loss
    from uplift.train import train_step

    z = npz("authors_loss")
    gt, seq, cen = z[f"{case}_gt"], z[f"{case}_pred_sequence"], z[f"{case}_pred_centre"]
    batch = {"pose_2d": torch.zeros(gt.shape[:-1] + (2,)),
             "keyframe_mask": torch.ones(gt.shape[:2], dtype=torch.bool),
             "pose_3d": torch.from_numpy(gt)}
    for name in RECIPES:
        cfg = load_recipe(name)
        model = Fixed(seq, cen)
        loss = train_step(model, torch.optim.SGD(model.parameters(), lr=0.0), None, batch,
                          cfg, root=6)
        assert float(loss) == pytest.approx(float(z[f"{case}_loss"]), rel=1e-6), name
    args = (torch.from_numpy(seq), torch.from_numpy(cen), torch.from_numpy(gt), gt.shape[1] // 2)
    assert float(uplift_loss(*args, (1.0, 0.0), 6)) == pytest.approx(
        float(z[f"{case}_sequence_loss"]), rel=1e-6)
    assert float(uplift_loss(*args, (0.0, 1.0), 6)) == pytest.approx(
        float(z[f"{case}_central_loss"]), rel=1e-6)
    cfg = dataclasses.replace(load_recipe("h36m_351"), loss_root="both")
    model = Fixed(seq, cen)
    both = train_step(model, torch.optim.SGD(model.parameters(), lr=0.0), None, batch, cfg,
                      root=6)
    assert float(both) == pytest.approx(mpjpe_both_by_hand(gt, seq, cen, 6), rel=1e-6)
    assert float(both) != pytest.approx(float(z[f"{case}_loss"]), rel=0.1)


def test_loss_root_is_a_checked_recipe_key():
    assert {load_recipe(name).loss_root for name in RECIPES} == {"authors"}
    assert load_recipe("h36m_81", ["loss_root=both"]).loss_root == "both"
    with pytest.raises(ConfigError, match="loss_root: one of authors, both, got 'none'"):
        load_recipe("h36m_81", ["loss_root=none"])


# ------------------------------------------------------------------ b. precision


def test_training_runs_in_fp32_unless_bf16_is_asked_for(tmp_path):
    """The recipes and the default train in fp32 (the authors' precision) on a GPU too;
    bf16 autocast only with ``precision: bf16`` (``--precision bf16``), and then the
    model's matrix products run in bfloat16."""
    from uplift.cli import _config, _parser
    from uplift.train import train_step
    from uplift.training import _autocast_dtype

    cuda, cpu = torch.device("cuda"), torch.device("cpu")
    for cfg in [TrainConfig()] + [load_recipe(name) for name in RECIPES]:
        assert _autocast_dtype(cuda, cfg) is None
        assert _autocast_dtype(cpu, cfg) is None
    args = _parser().parse_args(["train", "--corpus", "c", "--out", str(tmp_path),
                                 "--config", "h36m_351", "--precision", "bf16"])
    asked = _config(args, "amass_351")
    assert asked.precision == "bf16" and _autocast_dtype(cpu, asked) == torch.bfloat16
    with pytest.raises(ConfigError, match="precision: fp16 needs a CUDA device"):
        _autocast_dtype(cpu, dataclasses.replace(asked, precision="fp16"))
    with pytest.raises(ConfigError, match="precision: one of fp32, bf16, fp16"):
        load_recipe("h36m_81", ["precision=tf32"])
    # what the step computes in: the dtype of the model's first linear layer's output
    model = UpliftUpsample(ModelConfig(tokens=5, d_joint=8, d_temp=16, spatial_blocks=1,
                                       temporal_blocks=1, heads=2, drop_path=0.0))
    seen = []
    first = next(m for m in model.modules() if isinstance(m, torch.nn.Linear))
    first.register_forward_hook(lambda mod, inp, out: seen.append(out.dtype))
    batch = {"pose_2d": torch.randn(2, 5, 17, 2), "keyframe_mask": torch.ones(2, 5, dtype=bool),
             "pose_3d": torch.randn(2, 5, 17, 3)}
    opt = torch.optim.SGD(model.parameters(), lr=0.0)
    for cfg in (TrainConfig(), asked):
        train_step(model, opt, None, batch, cfg, root=0, amp_dtype=_autocast_dtype(cpu, cfg))
    assert seen == [torch.float32, torch.bfloat16]


def test_checkpoints_of_the_earlier_format_keep_what_they_were_trained_with():
    """A train_config written before these keys (``amp``, no loss_root / optimizer /
    phase_draw) reads back as it was trained: bf16 autocast, MPJPE loss, torch AdamW."""
    from uplift.checkpoint import train_config
    from uplift.recipe import config_to_mapping

    data = config_to_mapping(load_recipe("h36m_351"))
    for key in ("precision", "loss_root", "optimizer", "phase_draw", "eval_weights"):
        del data[key]
    old = train_config({**data, "amp": True}, "old.pt")
    assert (old.precision, old.loss_root, old.optimizer, old.phase_draw) == \
        ("bf16", "both", "torch", "uniform")
    assert train_config({**data, "amp": False}, "old.pt").precision == "fp32"


# ------------------------------------------------------------------ c. window edges

#: recipe of the edges fixture -> (window spec, source lengths)
EDGE_RECIPES = {"h36m_81": WindowSpec(81, 2, (4, 10, 20)),
                "h36m_351": WindowSpec(351, 5, (5, 10, 20))}


def test_edge_padding_rule_equals_their_generator():
    from mocap_pipeline.loader import grid_frames

    z = npz("authors_edges")
    for recipe, spec in EDGE_RECIPES.items():
        lengths = z[f"{recipe}_sequence_lengths"][z[f"{recipe}_sequence"]]
        got = grid_frames(z[f"{recipe}_centre"], lengths, spec)
        np.testing.assert_array_equal(got, z[f"{recipe}_source_frame"].astype(np.int64))


@pytest.fixture(scope="module")
def h36m_corpus(tmp_path_factory):
    """A Human3.6M corpus from prepared files: S1 (train) with the edges fixture's source
    lengths (150, 61, 420, 203 frames), S9 (test) with two short clips. Every joint drifts
    2 mm per frame in x, so a frame is known by its root position."""
    from tests.helpers import h36m_world_body, write_prepared_h36m

    root = tmp_path_factory.mktemp("h36m_authors")
    rng = np.random.default_rng(3)
    acts = {"S1": (("Walking 1", 150), ("Eating", 61), ("Directions", 420),
                   ("Phoning", 203)),
            "S9": (("Walking", 40), ("Eating 2", 33))}
    pos = {}
    for s, actions in acts.items():
        pos[s] = {}
        for a, n in actions:
            body = h36m_world_body(rng)
            drift = 0.002 * np.arange(n)[:, None, None] * [1.0, 0.0, 0.0]
            sway = 0.05 * np.sin(np.arange(n) / 7.0)[:, None, None] * [0.0, 1.0, 0.0]
            pos[s][a] = (body[None] + drift + sway).astype(np.float32)
    return write_prepared_h36m(root, pos)


def source_frames(ds: PoseWindows, root_3d: np.ndarray, clip: int) -> np.ndarray:
    """(M,) the frame of clip `clip` whose stored root each token's root (M, 3) equals."""
    entry = int(np.flatnonzero(ds._e_clip == clip)[0])
    arrays = ds.corpus.shard_arrays(int(ds._e_shard[entry]))
    row = int(ds._e_row[entry])
    lo, hi = int(arrays["offsets"][row]), int(arrays["offsets"][row + 1])
    roots = arrays["joints_3d_camera"][lo:hi, ds.corpus.root]
    hit = (root_3d[:, None] == roots[None]).all(-1)                 # (M, T)
    assert (hit.sum(1) == 1).all()
    return hit.argmax(1)


@pytest.mark.parametrize("recipe", list(EDGE_RECIPES))
def test_training_windows_hold_the_frames_their_generator_gives(h36m_corpus, recipe):
    """Every training window of the 150 / 61 (N = 81) or 420 / 203 (N = 351) frame clips,
    built one by one (``ds[i]``) and as a batch: each token holds the source frame their
    H36mSequenceGenerator gives (found by its root position in the stored clip)."""
    spec, z = EDGE_RECIPES[recipe], npz("authors_edges")
    lengths = z[f"{recipe}_sequence_lengths"]
    want = {(int(lengths[s]), int(c)): f for s, c, f in zip(
        z[f"{recipe}_sequence"], z[f"{recipe}_centre"], z[f"{recipe}_source_frame"],
        strict=True)}
    ds = PoseWindows(Corpus(h36m_corpus, "train"), spec, train=True, seed=1)
    clip_len = np.concatenate(ds.corpus.clip_lengths())
    # one camera's clips (S1's first four): each length once
    chosen = [int(np.flatnonzero(clip_len[ds._e_clip] == n)[0]) for n in lengths]
    index = np.concatenate([np.arange(ds._starts[e], ds._starts[e + 1]) for e in chosen])
    batch = ds.batch(index)
    checked = 0
    for k, i in enumerate(index.tolist()):
        sample = ds[i]
        clip, centre = int(sample["clip"]), int(sample["frame"])
        expect = want[(int(clip_len[clip]), centre)]
        for got in (sample["root_3d"].numpy(), batch["root_3d"][k].numpy()):
            np.testing.assert_array_equal(source_frames(ds, got, clip), expect)
        checked += 1
    assert checked == int(lengths.sum())


# ------------------------------------------------------------------ d. the optimiser

OPT_RUNS = {"amass351": (4e-5, 4e-6, 0.99, 6000), "short_decay": (4e-5, 4e-6, 0.99, 6),
            "pt_strong_decay": (2e-5, 2e-6, 0.5, 7)}
OPT_VARS = ("w", "b", "tiny", "sparse")


def run_optimizer(run: str, dtype: str, z: dict, make=None, **keys):
    """An optimiser stepped as the trainer steps it (``set_step_rates`` from the recipe's
    schedule) on their variables and gradients; `make(module, cfg)` builds it (default
    ``build_optimizer``); `keys`: more TrainConfig keys. Yields (step, cfg, module,
    optimiser) after each step."""
    from uplift.train import set_step_rates

    lr, wd, rate, every = OPT_RUNS[run]
    cfg = TrainConfig(lr=lr, weight_decay=wd, lr_decay=rate, steps_per_epoch=every, **keys)
    tdt = getattr(torch, dtype)
    module = torch.nn.Module()
    for v in OPT_VARS:
        module.register_parameter(v, torch.nn.Parameter(torch.tensor(z["init_" + v],
                                                                     dtype=tdt)))
    if make is None:
        from uplift.training import build_optimizer as make
    opt = make(module, cfg)
    for k in range(20):
        set_step_rates(opt, cfg, k)
        for v in OPT_VARS:
            getattr(module, v).grad = torch.tensor(z["grad_" + v][k], dtype=tdt)
        opt.step()
        yield k, cfg, module, opt


def trainers_optimizer(corpus: Path, out: Path):
    """`make` for ``run_optimizer``: the optimiser ``uplift.training.setup`` builds for
    the run's recipe (a tiny model on `corpus`), moved onto the module's parameters."""
    from uplift.training import setup

    def make(module, cfg):
        small = dataclasses.replace(cfg, frames=9, out_stride=2, in_strides=(2, 4),
                                    device="cpu", model=ModelConfig(
                                        d_joint=8, d_temp=16, spatial_blocks=1,
                                        temporal_blocks=1, heads=2, drop_path=0.0))
        opt = setup(corpus, out / f"{cfg.steps_per_epoch}", small).opt
        assert len(opt.param_groups) == 1
        opt.param_groups[0]["params"] = list(module.parameters())
        return opt

    return make


#: float64 runs: rounding only (their float64 run is reproduced exactly by float64 numpy);
#: float32 runs: 8 float32 ulps (torch's eps placement moves w by 1e-5, tiny by 15 steps)
OPT_RTOL = {"float64": 1e-12, "float32": 1e-6}


@pytest.mark.parametrize("dtype", ["float32", "float64"])
@pytest.mark.parametrize("run", list(OPT_RUNS))
def test_optimizer_steps_equal_their_tfa_adamw(run, dtype, parquet_corpus, tmp_path):
    """Variables, m and v after each of 20 steps and the rates of each step equal those of
    their tfa AdamW (epsilon 1e-8 on sqrt(v), decay first and not times lr, float32 rates
    and betas), with the optimiser the trainer builds by default."""
    z = npz("authors_optimizer")
    make = trainers_optimizer(parquet_corpus[0], tmp_path)
    for k, _, module, opt in run_optimizer(run, dtype, z, make):
        for v in OPT_VARS:
            p = getattr(module, v)
            for got, key in ((p.detach(), v), (opt.state[p]["exp_avg"], "m_" + v),
                             (opt.state[p]["exp_avg_sq"], "v_" + v)):
                np.testing.assert_allclose(got.numpy(), z[f"{run}_{dtype}_{key}"][k],
                                           rtol=OPT_RTOL[dtype], atol=0,
                                           err_msg=f"step {k} {key}")
        # the schedule: float32 values, as theirs (1 ulp = 6e-8 relative)
        group = opt.param_groups[0]
        assert group["lr"] == pytest.approx(z[f"{run}_{dtype}_lr"][k], rel=6e-8, abs=0)
        assert group["weight_decay"] == pytest.approx(z[f"{run}_{dtype}_wd"][k], rel=6e-8,
                                                      abs=0)


def test_torch_adamw_stays_available_and_differs_from_theirs():
    z = npz("authors_optimizer")
    *_, (k, cfg, module, opt) = run_optimizer("amass351", "float64", z, optimizer="torch")
    assert type(opt) is torch.optim.AdamW
    theirs = z["amass351_float64_tiny"][19]
    assert np.abs(module.tiny.detach().numpy() - theirs).max() > 1e-6  # their steps: 4e-5
    assert {load_recipe(name).optimizer for name in RECIPES} == {"authors"}


def test_optimizer_state_round_trips_to_the_same_steps():
    """Saved (torch.save, as in checkpoint.pt) after 10 steps and loaded into a new
    optimiser, 10 more steps give the same variables and moments bit for bit as 20
    uninterrupted steps."""
    from uplift.optim import KerasAdamW
    from uplift.train import set_step_rates

    z = npz("authors_optimizer")
    *_, (_, cfg, full, full_opt) = run_optimizer("short_decay", "float32", z)

    def steps(module, opt, ks):
        for k in ks:
            set_step_rates(opt, cfg, k)
            for v in OPT_VARS:
                getattr(module, v).grad = torch.tensor(z["grad_" + v][k], dtype=torch.float32)
            opt.step()

    def fresh():
        module = torch.nn.Module()
        for v in OPT_VARS:
            module.register_parameter(v, torch.nn.Parameter(torch.tensor(
                z["init_" + v], dtype=torch.float32)))
        return module, KerasAdamW(module.parameters())

    first, opt = fresh()
    steps(first, opt, range(10))
    buffer = io.BytesIO()
    torch.save({"module": first.state_dict(), "opt": opt.state_dict()}, buffer)
    buffer.seek(0)
    saved = torch.load(buffer, weights_only=True)
    again, opt2 = fresh()
    again.load_state_dict(saved["module"])
    opt2.load_state_dict(saved["opt"])
    steps(again, opt2, range(10, 20))
    assert opt2.param_groups[0]["step"] == 20
    for v in OPT_VARS:
        assert torch.equal(getattr(again, v), getattr(full, v))
        for key in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(opt2.state[getattr(again, v)][key],
                               full_opt.state[getattr(full, v)][key])


# ------------------------------------------------------------------ e. key-frame draws


def key_frame_draws() -> dict[str, np.ndarray]:
    with np.load(DATA / "authors_windows" / "authors_key_frame_draws.npz") as z:
        return {k: z[k] for k in z.files}


def draws_of_masks(mask: np.ndarray, out_stride: int) -> tuple[np.ndarray, np.ndarray]:
    """(s_in, phase) of key-frame masks (B, M) as the fixture counts them: s_in = token
    spacing of the key-frames times s_out, phase = (M // 2 - first key token) mod
    (s_in / s_out)."""
    s_in, phase = [], []
    for row in mask:
        keys = np.flatnonzero(row)
        ratio = int(keys[1] - keys[0])
        s_in.append(ratio * out_stride)
        phase.append((len(row) // 2 - keys[0]) % ratio)
    return np.array(s_in), np.array(phase)


def test_lockstep_draws_are_their_generators():
    """All 46,000 draws of two passes of their generator at h36m_81 (seed 0)."""
    from mocap_pipeline.loader import lockstep_draws

    z = key_frame_draws()
    spec = WindowSpec(81, 2, (4, 10, 20))
    draws = lockstep_draws(0, np.arange(46_000), spec)
    ratio = draws.in_stride // 2
    np.testing.assert_array_equal(draws.in_stride, z["h36m_81_s_in"])
    np.testing.assert_array_equal(draws.shift % ratio, z["h36m_81_phase"])
    np.testing.assert_array_equal(draws.shift % ratio == 0, z["h36m_81_centre_is_key"])
    part = lockstep_draws(0, np.arange(30_001, 30_300), spec)  # anywhere in the stream
    np.testing.assert_array_equal(part.in_stride, z["h36m_81_s_in"][30_001:30_300])


def test_h36m_81_training_batches_draw_key_frames_as_theirs(parquet_corpus):
    """The h36m_81 recipe's step batches: the row at stream position p has the key-frame
    stride and phase of their generator's p-th window, across passes and at any step
    taken alone (so a resume draws the same); the N = 351 recipes keep uniform draws."""
    from uplift.training import step_batches

    z = key_frame_draws()
    cfg = load_recipe("h36m_81", ["batch_size=64"])
    corpus = Corpus(parquet_corpus[0], "train")
    batches = step_batches(corpus, cfg)
    assert batches.stream.pass_length < 44_800  # step 700 lies in a later pass
    for step in (0, 1, 700, 3):
        mask = batches[step]["keyframe_mask"].numpy()
        s_in, phase = draws_of_masks(mask, cfg.out_stride)
        rows = slice(64 * step, 64 * step + 64)
        np.testing.assert_array_equal(s_in, z["h36m_81_s_in"][rows])
        np.testing.assert_array_equal(phase, z["h36m_81_phase"][rows])
    assert {n: load_recipe(n).phase_draw for n in RECIPES} == {
        "amass_351": "uniform", "h36m_351": "uniform", "h36m_351_pt": "uniform",
        "h36m_81": "authors", "demo_cpu": "uniform", "demo_cpu_ft": "uniform"}
    with pytest.raises(ConfigError, match="phase_draw: 'authors' needs every input stride"):
        load_recipe("h36m_351", ["phase_draw=authors"])
    uniform = step_batches(corpus, dataclasses.replace(cfg, phase_draw="uniform"))
    s_in, _ = draws_of_masks(uniform[0]["keyframe_mask"].numpy(), cfg.out_stride)
    assert (s_in != z["h36m_81_s_in"][:64]).any()


# ------------------------------------------------------------------ f. evaluated weights


def train_h36m(corpus: Path, out: Path, *extra: str) -> None:
    """A tiny h36m_81 run of 2 epochs validated on S9 / S11 after each; lr 0.5 is absurd,
    so epoch 2 is worse (AW-MPJPE about 840 m, then 1,500 m) and best.pt (epoch 1) and
    checkpoint.pt hold different weights."""
    from uplift.cli import main

    sets = [*TINY, "in_strides=[4, 8]", "val_interval=1", "lr=0.5", *extra]
    args = ["train", "--config", "h36m_81", "--corpus", str(corpus), "--out", str(out),
            "--epochs", "2", "--no-progress"]
    for s in sets:
        args += ["--set", s]
    assert main(args) == 0


def evaluate_report(given: Path, corpus: Path, out: Path, capsys) -> dict:
    """The JSON report of ``uplift evaluate --checkpoint given`` (and its stderr)."""
    from uplift.cli import main

    assert main(["evaluate", "--checkpoint", str(given), "--corpus", str(corpus),
                 "--device", "cpu", "--out", str(out)]) == 0
    report = json.loads(out.with_suffix(".json").read_text())
    report["err"] = capsys.readouterr().err
    return report


def test_evaluate_scores_the_last_weights_of_human36m_runs(h36m_corpus, tmp_path, capsys):
    """``uplift evaluate --checkpoint RUN`` of an h36m_81 run scores checkpoint.pt (the
    last weights), says so, and gives the scores of checkpoint.pt given by name, not
    those of best.pt; best.pt given by name is said to be selected on the test split it
    is scored on; training says what best.pt is selected on. A run with ``eval_weights:
    best`` scores best.pt."""
    run = tmp_path / "run"
    train_h36m(h36m_corpus, run)
    err = capsys.readouterr().err
    reports = {name: evaluate_report(given, h36m_corpus, tmp_path / f"eval_{name}", capsys)
               for name, given in (("run", run), ("last", run / "checkpoint.pt"),
                                   ("best", run / "best.pt"))}
    assert reports["run"]["checkpoint"] == str(run / "checkpoint.pt")
    assert reports["run"]["results"] == reports["last"]["results"]
    assert reports["run"]["results"] != reports["best"]["results"]
    assert "the last weights of the run (step 6)" in reports["run"]["err"]
    assert "not held out" in reports["best"]["err"]
    assert "not held out" not in reports["run"]["err"]
    assert reports["best"]["weights"] == ("the best validation's weights, selected by "
                                          "aw_mpjpe_mm on split 'test' at epoch 1 (step 3)")
    assert "best.pt is selected by aw_mpjpe_mm on it" in err and "split 'test'" in err
    assert "scores checkpoint.pt (eval_weights: last)" in err
    other = tmp_path / "other"
    train_h36m(h36m_corpus, other, "eval_weights=best")
    capsys.readouterr()
    assert evaluate_report(other, h36m_corpus, tmp_path / "o", capsys)["checkpoint"] == \
        str(other / "best.pt")
    assert [load_recipe(n).eval_weights for n in RECIPES] == ["best", "last", "last", "last",
                                                              "best", "last"]
