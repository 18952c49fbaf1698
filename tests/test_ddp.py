"""Data-parallel training (``uplift.distributed``): two gloo processes on the CPU train
to the weights one process reaches with the same global batch, stop together, and
resume, also on another number of processes.

The processes are forked from the test (as torchrun starts them, with RANK, WORLD_SIZE,
LOCAL_RANK, MASTER_ADDR and MASTER_PORT in the environment, but without importing torch
again per process); ``uplift.cli.main`` runs in them as under torchrun.

Tolerance: one process averages the loss over the global batch of 2L rows; two ranks
average it over their L rows each and DDP averages the gradients, so the gradients agree
to float32 rounding of the order of summation (1e-7 relative). The authors' AdamW steps a
weight by ``lr * m / (sqrt(v) + eps)``: about lr for any gradient well above its rounding
noise, the same on both sides to a few float32 ulps. Weights whose exact gradient is 0 or
nearly (the attention's key biases: softmax is unchanged by a shift of all logits of a
query; key weights while a block's tokens are still alike) get the rounding noise
normalised to steps of up to lr. So: at least 95 % of the weights agree within 1e-6 (a
few ulps; measured 98.7 % within 1e-7 after 3 steps), and none differs by more than
Adam's bound of 2 lr per step. Another batch moves nearly every weight by a good part
of lr (1e-3).
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import multiprocessing
import os
import socket
import traceback
import warnings

import numpy as np
import pytest
import torch
import yaml

from mocap_pipeline.errors import ConfigError
from tests.helpers import TINY, tiny_config
from uplift.distributed import Ranks
from uplift.model import ModelConfig
from uplift.recipe import config_to_mapping

pytestmark = pytest.mark.usefixtures("one_torch_thread", "no_synthetic_notice")

LR = 1e-3


# ------------------------------------------------------------------ forked ranks


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _child(rank: int, world: int, port: int, queue, target, args) -> None:
    os.environ.update(RANK=str(rank), WORLD_SIZE=str(world), LOCAL_RANK=str(rank),
                      MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    out, err = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), \
                warnings.catch_warnings():
            warnings.simplefilter("ignore")
            result = target(rank, *args)
        queue.put((rank, result, out.getvalue(), err.getvalue()))
    except BaseException:  # reported to the test, which fails with it
        queue.put((rank, "crashed: " + traceback.format_exc(), out.getvalue(),
                   err.getvalue()))


def launch(world: int, target, *args) -> list[tuple]:
    """Run ``target(rank, *args)`` in `world` forked processes of one gloo group; returns
    (result, stdout, stderr) of each rank, in rank order."""
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    port = _free_port()
    procs = [ctx.Process(target=_child, args=(r, world, port, queue, target, args))
             for r in range(world)]
    for p in procs:
        p.start()
    got = {}
    for _ in procs:
        rank, *rest = queue.get(timeout=120)
        got[rank] = rest
    for p in procs:
        p.join(timeout=60)
        assert p.exitcode == 0
    for rank, (result, _, err) in got.items():
        assert not (isinstance(result, str) and result.startswith("crashed")), \
            f"rank {rank}: {result}\n{err}"
    return [tuple(got[r]) for r in range(world)]


def _cli(rank: int, argv: list[str]) -> int:
    from uplift.cli import main

    return main(argv)


def _train_api(rank: int, corpus, out, cfg, resume: bool, stop_on_rank: int | None,
               stop_at: int):
    from uplift.distributed import Ranks
    from uplift.train import TrainingInterrupted, train

    ranks = Ranks.from_env("cpu")
    asks = (lambda step: step == stop_at) if rank == stop_on_rank else None
    try:
        history = train(corpus, out, cfg, resume=resume, on_step=asks, ranks=ranks)
        return ("done", len(history))
    except TrainingInterrupted as stop:
        return ("interrupted", stop.step)
    finally:
        ranks.close()


def _train_warnings(rank: int, corpus, out, cfg) -> list[str]:
    """The warnings a rank's ``train`` gives (the SYNTHETIC notice aside)."""
    from uplift.distributed import Ranks
    from uplift.train import train

    ranks = Ranks.from_env("cpu")
    try:
        with warnings.catch_warnings(record=True) as said:
            warnings.simplefilter("always")
            train(corpus, out, cfg, ranks=ranks)
        return [str(w.message) for w in said if "SYNTHETIC" not in str(w.message)]
    finally:
        ranks.close()


# ------------------------------------------------------------------ comparisons


def _load(path):
    return torch.load(path, map_location="cpu", weights_only=True)


def assert_same_weights(a: dict, b: dict, steps: int) -> None:
    """The unwrapped model's keys in order; 95 % of the weights within 1e-6, all within
    2 lr per step (see the module docstring)."""
    assert list(a) == list(b)
    diff = torch.cat([(a[k] - b[k]).abs().flatten() for k in a])
    assert float(diff.max()) <= 2 * LR * steps
    close = float((diff <= 1e-6).double().mean())
    assert close >= 0.95, f"only {close:.1%} of the weights agree within 1e-6"


def _recipe(tmp_path, cfg) -> str:
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(config_to_mapping(cfg), sort_keys=False))
    return str(path)


# ------------------------------------------------------------------ tests


def test_two_ranks_reach_the_weights_of_one_process_and_a_resume_continues(
        tmp_path, parquet_corpus):
    """`uplift train` under two ranks (as torchrun runs it) against one process with the
    same global batch: weights, loss and validation scores; rank 0 alone speaks; the
    checkpoint holds the unwrapped keys and both ranks' RNG states; one process then
    resumes it to the weights of an uninterrupted single-process run."""
    from uplift.checkpoint import load_checkpoint
    from uplift.train import train

    corpus = parquet_corpus[0]
    cfg = tiny_config(epochs=1, steps_per_epoch=3, lr=LR)
    single = train(corpus, tmp_path / "one", cfg)
    ranks = launch(2, _cli, ["train", "--config", _recipe(tmp_path, cfg), "--corpus",
                             str(corpus), "--out", str(tmp_path / "two"), "--no-progress"])
    assert [r[0] for r in ranks] == [0, 0]
    (_, out0, err0), (_, out1, err1) = ranks
    assert out1 == "" and err1 == ""                       # one voice: rank 0's
    assert "data-parallel over 2 processes" in err0 and "done: 3 steps" in err0
    lines = [json.loads(line) for line in out0.splitlines()]
    assert len(lines) == 1 and lines[0]["steps"] == 3
    for key in ("train_loss_m", "mpjpe_mm", "p_mpjpe_mm"):
        assert lines[0][key] == pytest.approx(single[0][key], rel=1e-6), key

    two = _load(tmp_path / "two" / "checkpoint.pt")
    assert_same_weights(_load(tmp_path / "one" / "checkpoint.pt")["model"], two["model"], 3)
    assert len(two["train_state"]["rank_rng"]) == 2
    load_checkpoint(tmp_path / "two" / "checkpoint.pt")    # loads in one process

    longer = dataclasses.replace(cfg, epochs=2)
    train(corpus, tmp_path / "two", longer, resume=True)    # 2 ranks -> 1 process
    train(corpus, tmp_path / "one6", longer)
    assert_same_weights(_load(tmp_path / "one6" / "checkpoint.pt")["model"],
                        _load(tmp_path / "two" / "checkpoint.pt")["model"], 6)


def test_a_stop_on_one_rank_stops_both_and_the_resume_is_exact(tmp_path, parquet_corpus):
    """Drop path on (each rank draws its own): a stop asked on rank 1 alone stops both
    after that step with one checkpoint; resuming on two ranks (each its saved RNG)
    reaches exactly the weights of the uninterrupted two-rank run."""
    corpus = parquet_corpus[0]
    cfg = tiny_config(epochs=1, steps_per_epoch=4, lr=LR, ema=0.9,
                      model=ModelConfig(**{**TINY, "drop_path": 0.3}))
    full = launch(2, _train_api, corpus, tmp_path / "full", cfg, False, None, 0)
    assert [r[0] for r in full] == [("done", 1)] * 2
    cut = launch(2, _train_api, corpus, tmp_path / "cut", cfg, False, 1, 2)
    assert [r[0] for r in cut] == [("interrupted", 2)] * 2
    assert _load(tmp_path / "cut" / "checkpoint.pt")["step"] == 2
    resumed = launch(2, _train_api, corpus, tmp_path / "cut", cfg, True, None, 0)
    assert [r[0] for r in resumed] == [("done", 1)] * 2
    a, b = _load(tmp_path / "full" / "checkpoint.pt"), _load(tmp_path / "cut" /
                                                            "checkpoint.pt")
    for key in ("model", "raw_model"):   # the EMA and the raw weights
        for name, value in a[key].items():
            assert torch.equal(value, b[key][name]), (key, name)


def test_a_refinement_on_two_ranks_reaches_the_refiner_of_one_process(tmp_path,
                                                                     parquet_corpus):
    """``refine: true`` under two ranks: the frozen model unchanged, the refiner's
    weights those one process reaches (no dropout: each rank would draw its own masks),
    the same validation scores of the refined predictions."""
    from uplift.train import train
    from uplift.training import build_model

    corpus = parquet_corpus[0]
    cfg = tiny_config()
    model = build_model(cfg, cfg.spec(), 17)       # untrained: a model to refine
    init = tmp_path / "base.pt"
    torch.save({"model": model.state_dict(), "model_config": dataclasses.asdict(model.cfg),
                "train_config": config_to_mapping(cfg)}, init)
    cfg = tiny_config(epochs=1, steps_per_epoch=3, lr=LR, refine=True, refine_fc_size=32,
                      refine_drop_rate=0.0)
    single = train(corpus, tmp_path / "one", cfg, init=init)
    ranks = launch(2, _cli, ["train", "--config", _recipe(tmp_path, cfg), "--corpus",
                             str(corpus), "--out", str(tmp_path / "two"), "--init", str(init),
                             "--no-progress"])
    assert [r[0] for r in ranks] == [0, 0]
    row = json.loads(ranks[0][1].splitlines()[-1])
    for key in ("train_loss_m", "mpjpe_mm"):
        assert row[key] == pytest.approx(single[0][key], rel=1e-6), key
    one, two = _load(tmp_path / "one" / "checkpoint.pt"), _load(tmp_path / "two" /
                                                                "checkpoint.pt")
    base = _load(init)["model"]
    assert all(torch.equal(v, base[k]) for k, v in two["model"].items())
    assert_same_weights(one["refine"], two["refine"], 3)


@pytest.mark.parametrize("in_batch_flip", [True, False])
def test_the_ranks_shares_of_a_step_are_disjoint_and_make_up_the_step(parquet_corpus,
                                                                     in_batch_flip):
    """Each rank loads a contiguous quarter of every step's stream positions; together
    the shares are the step's samples, a pass uses every sample once across the ranks,
    and with in-batch flips a window's mirror is on the rank of the window: the rank
    batches are the one-process batch's rows, regrouped."""
    from mocap_pipeline.loader import Corpus
    from uplift.training import step_batches

    corpus = Corpus(parquet_corpus[0], "train")
    cfg = tiny_config(in_batch_flip=in_batch_flip, batch_size=16)
    one = step_batches(corpus, cfg)
    world = 4
    parts = [step_batches(corpus, cfg, ranks=Ranks(r, world, r)) for r in range(world)]
    per_pass = one.stream.pass_length
    steps = -(-per_pass // cfg.loaded_per_step) + 1
    seen = np.concatenate([p.stream.positions(k) for k in range(steps) for p in parts])
    assert np.array_equal(np.sort(seen), np.arange(steps * cfg.loaded_per_step))
    codes = np.concatenate([p.stream.codes(k)[0] for k in range(steps) for p in parts])
    first_pass = codes[np.argsort(seen)][:per_pass]
    assert np.array_equal(np.sort(first_pass), np.arange(per_pass))  # each sample once

    for step in (0, steps - 1):   # the last one runs over into the next pass
        whole = one[step]
        shares = [p[step] for p in parts]
        loaded = cfg.loaded_per_step
        share = loaded // world
        rows = [np.r_[r * share:(r + 1) * share] for r in range(world)]
        if in_batch_flip:   # the window rows, then their mirrors, on every rank
            rows = [np.r_[r, r + loaded] for r in rows]
        for key in ("pose_2d", "pose_3d", "root_3d", "camera", "keyframe_mask", "index",
                    "mirrored"):
            assert torch.equal(torch.cat([s[key] for s in shares]),
                               whole[key][np.concatenate(rows)]), key


def test_a_step_that_does_not_divide_among_the_ranks_is_refused(tmp_path, parquet_corpus):
    from uplift.training import setup

    cfg = tiny_config(batch_size=16)   # 8 windows per step (+ 8 mirrors)
    with pytest.raises(ConfigError, match="8 windows, which do not divide among 3 ranks"):
        setup(parquet_corpus[0], tmp_path / "run", cfg, ranks=Ranks(0, 3, 0))
    with pytest.raises(ConfigError, match="under torchrun each rank takes the GPU"):
        Ranks(1, 2, 1).device("cuda:1")


def test_a_missing_validation_split_is_said_once_by_rank_0(tmp_path, parquet_corpus):
    """Every rank finds the validation split empty; only rank 0 says so."""
    cfg = tiny_config(epochs=1, steps_per_epoch=2, lr=LR, val_split="nothing")
    said = [r[0] for r in launch(2, _train_warnings, parquet_corpus[0], tmp_path / "run",
                                 cfg)]
    assert [sum("no clips in split 'nothing'" in m for m in s) for s in said] == [1, 0]

