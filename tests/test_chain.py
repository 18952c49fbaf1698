"""The README's chain (its ``<!-- chain -->`` block), line by line, with fewer steps: the
demo's corpora, pre-training stopped after 3 steps and resumed, fine-tuning, evaluation
and prediction, through the two command lines as a user types them."""

from __future__ import annotations

import json
import shlex
import shutil
from pathlib import Path

import numpy as np
import pytest

from mocap_pipeline.cli import main as pipeline_main
from uplift.cli import main as uplift_main

README = Path(__file__).resolve().parents[1] / "README.md"
#: fewer steps than the recipes: 2 epochs of 5 (pre-training), of 3 (fine-tuning)
FEWER = {"train": ["--set", "steps_per_epoch=5", "--set", "epochs=2"],
         "finetune": ["--set", "steps_per_epoch=3", "--set", "epochs=2"]}

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def chain_lines() -> list[list[str]]:
    """The commands of the README's chain block, split as a shell would."""
    lines, inside = [], False
    for line in README.read_text().splitlines():
        if line.strip() == "<!-- chain -->":
            inside = True
        elif inside and line.startswith("```bash"):
            continue
        elif inside and line.startswith("```"):
            break
        elif inside and line.strip():
            lines.append(shlex.split(line, comments=True))
    return lines


def test_the_readme_chain_runs_as_written(model_dir, tmp_path, monkeypatch, capsys):
    lines = chain_lines()
    assert [cmd[:2] for cmd in lines] == [
        ["mocap-pipeline", "demo"], ["uplift", "train"], ["uplift", "train"],
        ["uplift", "finetune"], ["uplift", "evaluate"], ["uplift", "predict"]]
    monkeypatch.chdir(tmp_path)
    shutil.copytree(model_dir, tmp_path / "demo_out" / "models")  # made once per session
    first_train = True
    for cmd in lines:
        tool, args = cmd[0], cmd[1:]
        args = args + FEWER.get(args[0], [])
        if args[0] == "train" and first_train:
            args += ["--max-steps", "3"]    # stopped after step 3, as a Ctrl-C would
            first_train = False
        code = (pipeline_main if tool == "mocap-pipeline" else uplift_main)(args)
        assert code == 0, (cmd, capsys.readouterr().err[-2000:])
    err = capsys.readouterr().err
    assert "resuming after step 3" in err
    history = json.loads(Path("runs/pretrain/history.json").read_text())
    assert history[-1]["steps"] == 10
    report = json.loads(Path("eval/eval_test.json").read_text())
    assert report["protocol"] == "h36m" and report["split"] == "test"
    assert {"eval_test.md", "eval_test.png", "eval_test.html"} <= set(
        p.name for p in Path("eval").iterdir())
    with np.load("pred.npz", allow_pickle=True) as z:
        poses = z["positions_3d"].item()
    assert sorted(poses) == ["S1", "S11", "S5", "S6", "S7", "S8", "S9"]
    one = poses["S9"][next(iter(poses["S9"]))][0]
    assert one.shape[1:] == (17, 3) and np.abs(one[:, 0]).max() < 1e-6
    assert Path("pred.gif").read_bytes()[:6] == b"GIF89a"
    assert Path("runs/pretrain/learning_curve.png").is_file()
