"""The surfaces of issue 20 attacked with random cases (not part of the test suite).

Each trial runs the real command line in a subprocess (``python -m uplift ...``,
``python -m mocap_pipeline.cli ...``) and is classified: held (the expected exit code and
one line, or exit 0 with output that checks out), or failed: a traceback, another exit
code, exit 0 with bad output, no single line, a hang (past the timeout). The cases are
drawn at random beyond the test tables (tests/test_hostile_uplift.py,
tests/test_hostile_pipeline.py, tests/test_plausibility.py):

- checkpoints: random byte flips and truncations of a real ``checkpoint.pt`` (a tiny model
  trained for 3 steps on the demo corpus) given to ``uplift predict`` (exit 0 only with
  the unflipped file's prediction, to the bit), flips given to ``uplift train --resume``
  (exit 0 only when the flipped file loads to the saved content);
- recipes: a random numeric key of the recipe with a random value no key may take (NaN,
  +-inf, huge, negative), by ``--set`` or in a recipe file;
- predict inputs: random NaN / inf frames (filled and said, or refused with
  ``--missing error``), empty inputs, wrong types, deflate bombs under a small
  ``--max-array-mb`` (refused in bounded memory: the child's peak RSS);
- archive entries: one run over an archive of random hostile npz files (members without
  ``.npy`` inflating past the limit, forged headers, keys stored twice, other dtypes, raw
  bytes, truncations, byte flips): each a skipped input with a one-line reason (or, for a
  flip, converted only where the file still reads as before), the run exit 0, its peak
  RSS bounded, the corpus valid;
- output folder: removed, replaced or made read-only (a read-only bind mount; root only)
  at a random moment of a run;
- plausibility: a clip edited then re-hashed (shard checksum, manifest and part-manifest
  updated, 2D projected again): moved far away, scaled, teleported, growing, head and a
  limb end swapped, each caught by ``validate`` naming the clip (exit 1); small edits
  inside the bounds as controls (exit 0, no line).

It prints one line per surface, e.g. ``checkpoints: 12 of 12 byte flips refused in one
line, exit 2 ...``; failures are listed under their line.

    python benchmarks/attack_surfaces.py              # ~3.5 minutes on a 2-core VM
    python benchmarks/attack_surfaces.py --checkpoint-flips 40 --recipes 30 ...

``benchmarks/attack_campaign.py`` runs these trials after its own (same counts).
"""

from __future__ import annotations

import argparse
import collections
import contextlib
import dataclasses
import io
import json
import math
import os
import platform
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import typing
import warnings
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import yaml

from mocap_pipeline.cameras import Camera
from mocap_pipeline.files import sha256_file
from mocap_pipeline.loader import SyntheticDataWarning
from mocap_pipeline.regressors import load_joint_set
from mocap_pipeline.shards import read_shard, validate_corpus, write_shard
from mocap_pipeline.synthetic import write_all, write_demo_archive

ROOT = Path(__file__).resolve().parents[1]
#: the pipeline config of the demo corpus (attack_campaign.py's too; {fmt}: parquet, hdf5)
CONFIG = """input: {archive}
body_models: {models}
output: corpus
regressor: h36m17
joint_set: h36m17
fps: 50.0
splits: amass
rig: h36m
views_per_sequence: 2
format: {fmt}
shard_frames: 1500
seed: 7
"""
#: a tiny model on the shipped h36m_81 recipe (tests/test_hostile_uplift.py's)
TINY = ["frames=9", "out_stride=2", "in_strides=[4, 8]", "steps_per_epoch=4",
        "centre_stride=5", "val_centre_stride=16", "model.d_joint=8", "model.d_temp=16",
        "model.spatial_blocks=1", "model.temporal_blocks=1", "model.heads=2",
        "model.drop_path=0.0"]
TIMEOUT = 180.0


# ---------------------------------------------------------------------- commands


@dataclasses.dataclass
class Result:
    code: int | None  # None: killed past the timeout
    out: str
    err: str
    rss_mib: float    # the child's peak resident memory (its largest process)


def command(args: list[str], timeout: float = TIMEOUT, during: Callable | None = None
            ) -> Result:
    """Run ``python ARGS`` from the repository (own session, output to files); `during`
    (called with the process id until it returns True) acts on the running command."""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [str(ROOT), *filter(None, [os.environ.get("PYTHONPATH")])]))
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        proc = subprocess.Popen([sys.executable, *args], stdout=out, stderr=err, cwd=ROOT,
                                env=env, start_new_session=True, text=True)
        done = during is None
        code, rss = None, 0
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid:
                code, rss = os.waitstatus_to_exitcode(status), usage.ru_maxrss
                break
            if time.perf_counter() - start > timeout:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(proc.pid, signal.SIGKILL)
                _, status, usage = os.wait4(proc.pid, 0)
                rss = usage.ru_maxrss
                break
            if not done:
                done = bool(during(proc.pid))
            time.sleep(0.02)
        proc.returncode = code if code is not None else -9
        with contextlib.suppress(ProcessLookupError):  # workers left behind
            os.killpg(proc.pid, signal.SIGKILL)
        out.seek(0)
        err.seek(0)
        return Result(code, out.read(), err.read(), rss / 1024)


def uplift(*args: object) -> list[str]:
    return ["-m", "uplift", *map(str, args)]


def pipeline(*args: object) -> list[str]:
    return ["-m", "mocap_pipeline.cli", *map(str, args)]


def verdict(res: Result, code: int, prefix: str, says: str | tuple[str, ...] = ""
            ) -> str | None:
    """None when `res` exited `code` with exactly one line starting with `prefix` (holding
    one of `says`) and no traceback; else what went wrong."""
    if res.code is None:
        return "hang"
    if "Traceback" in res.err:
        return "traceback"
    if res.code != code:
        return f"exit {res.code}"
    if code == 0:
        return None
    lines = [line for line in res.err.splitlines() if line.startswith(prefix)]
    if len(lines) != 1:
        return f"{len(lines)} lines"
    says = (says,) if isinstance(says, str) else says
    if not any(s in lines[0] for s in says):
        return "message"
    return None


class Tally:
    """Trials of one surface: held, or failed by kind (with a few examples)."""

    def __init__(self) -> None:
        self.n = 0
        self.failed: collections.Counter = collections.Counter()
        self.examples: list[str] = []
        self.notes: collections.Counter = collections.Counter()

    def add(self, failure: str | None, case: str = "", res: Result | None = None) -> None:
        self.n += 1
        if failure is None:
            return
        self.failed[failure] += 1
        if len(self.examples) < 3:
            tail = (res.err.strip().splitlines() or [""])[-1][:300] if res else ""
            self.examples.append(f"    {failure}: {case}: {tail}")

    @property
    def held(self) -> int:
        return self.n - sum(self.failed.values())

    def line(self, text: str) -> str:
        """`text` (with {held} and {n}), then the failures, if any, on lines below."""
        line = text.format(held=self.held, n=self.n)
        if self.failed:
            line += "; FAILED: " + ", ".join(f"{k} {v}" for k, v in self.failed.items())
            line += "\n" + "\n".join(self.examples)
        return line


# ---------------------------------------------------------------------- workspace


@dataclasses.dataclass
class Workspace:
    work: Path
    models: Path
    corpus: Path      # the demo corpus (parquet)
    config: Path      # its pipeline config
    run: Path         # a tiny uplift run of 3 steps on it
    keypoints: Path   # a 2D keypoint file (S1/Walking, 40 frames)
    prediction: dict  # the run's checkpoint.pt prediction of it
    predict_rss: float


def train_args(corpus: Path, out: Path, *extra: object) -> list[str]:
    args = ["train", "--config", "h36m_81", "--corpus", corpus, "--out", out, "--epochs",
            "2", "--batch-size", "16", "--device", "cpu", "--val-split", "val",
            "--no-progress"]
    for s in TINY:
        args += ["--set", s]
    return uplift(*args, *extra)


def save_npz(path: Path, **members) -> Path:
    """An .npz of `members`, dicts and lists pickled as 0-d object arrays (VideoPose3D's)."""
    def held(v):
        if not isinstance(v, dict | list):
            return v
        box = np.empty((), dtype=object)
        box[()] = v
        return box
    np.savez(path, **{k: held(v) for k, v in members.items()})
    return path


def poses_2d(rng: np.random.Generator, frames: int, joints: int = 17) -> np.ndarray:
    return rng.uniform(200, 800, (frames, joints, 2))


def positions_3d(path: Path) -> dict:
    with np.load(path, allow_pickle=True) as z:
        return {"3d": z["positions_3d"].item(), "meta": z["metadata"].item()}


def prepare(work: Path, archive: Path | None = None, models: Path | None = None,
            corpus: Path | None = None) -> Workspace:
    """The demo data (or the caller's), a tiny run on its corpus, a keypoint file and its
    prediction by the run's checkpoint."""
    if models is None:
        models = work / "models"
        write_all(models)
    archive = archive or write_demo_archive(work / "amass")
    config = work / "surfaces.yaml"
    config.write_text(CONFIG.format(archive=archive, models=models, fmt="parquet"))
    if corpus is None:
        corpus = work / "surfaces-corpus"
        res = command(pipeline("run", config, "--output", corpus, "--no-progress"))
        if res.code != 0:
            raise SystemExit(f"the demo corpus run failed: {res.err}")
    run = work / "tiny-run"
    res = command(train_args(corpus, run, "--max-steps", "3"))
    if res.code != 0:
        raise SystemExit(f"the tiny training run failed: {res.err}")
    keypoints = save_npz(work / "keypoints.npz", positions_2d={
        "S1": {"Walking": [poses_2d(np.random.default_rng(0), 40)]}})
    out = work / "reference-prediction.npz"
    res = command(uplift("predict", "--checkpoint", run / "checkpoint.pt", "--input",
                         keypoints, "--output", out, "--device", "cpu"))
    if res.code != 0:
        raise SystemExit(f"the reference prediction failed: {res.err}")
    return Workspace(work, models, corpus, config, run, keypoints,
                     positions_3d(out), res.rss_mib)


def same_tree(a, b) -> bool:
    """Nested dicts / lists of arrays equal to the bit (NaN where NaN)."""
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(
            same_tree(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and len(a) == len(b) and all(
            same_tree(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and a.shape == b.shape and \
            a.tobytes() == b.tobytes()
    return a == b


# ---------------------------------------------------------------------- checkpoints


def checkpoint_flips(ws: Workspace, flips: int, truncations: int, rng: random.Random
                     ) -> str:
    good = (ws.run / "checkpoint.pt").read_bytes()
    folder = ws.work / "ckpt-trials"
    folder.mkdir(exist_ok=True)
    flips_t, cuts_t, loaded = Tally(), Tally(), 0
    for trial in range(flips + truncations):
        data = bytearray(good)
        path = folder / f"t{trial}.pt"
        if trial < flips:
            at = rng.randrange(len(data))
            data[at] ^= rng.randrange(1, 256)
            case, tally = f"byte {at:,} of {len(good):,}", flips_t
        else:
            del data[rng.randrange(len(data)):]
            case, tally = f"cut to {len(data):,} bytes", cuts_t
        path.write_bytes(bytes(data))
        out = folder / f"t{trial}.npz"
        res = command(uplift("predict", "--checkpoint", path, "--input", ws.keypoints,
                             "--output", out, "--device", "cpu"))
        failure = verdict(res, 2, "uplift: error:", f"uplift: error: {path}: ")
        if res.code == 0 and "Traceback" not in res.err and tally is flips_t:
            same = out.is_file() and same_tree(positions_3d(out)["3d"], ws.prediction["3d"])
            failure = None if same else "bad output"   # a bit the reader never uses
            loaded += same
        tally.add(failure, case, res)
    return "\n".join(filter(None, [
        flips_t.line("checkpoints: {held} of {n} byte flips of checkpoint.pt (uplift "
                     f"predict) refused in one line, exit 2, or ({loaded} of them) loaded "
                     "to the same prediction, to the bit") if flips else "",
        cuts_t.line("checkpoints: {held} of {n} truncations refused in one line, exit 2")
        if truncations else ""]))


def resume_flips(ws: Workspace, trials: int, rng: random.Random) -> str:
    """``train --resume`` on a copy of the run with one byte of checkpoint.pt flipped."""
    import torch

    path = ws.run / "checkpoint.pt"
    good = path.read_bytes()
    saved = torch.load(path, weights_only=True)
    tally, resumed = Tally(), 0
    for trial in range(trials):
        out = ws.work / f"resume-{trial}"
        shutil.copytree(ws.run, out)
        data = bytearray(good)
        at = rng.randrange(len(data))
        data[at] ^= rng.randrange(1, 256)
        (out / "checkpoint.pt").write_bytes(bytes(data))
        try:
            same = same_content(torch.load(out / "checkpoint.pt", weights_only=True), saved)
        except Exception:  # noqa: BLE001 - any refusal of torch's: not the same content
            same = False
        res = command(train_args(ws.corpus, out, "--resume", "--max-steps", "4"))
        if res.code == 0 and "Traceback" not in res.err:  # only right for the same content
            failure = None if same else "resumed from other content"
            resumed += 1
        else:
            failure = verdict(res, 2, "uplift: error:",
                              f"uplift: error: {out / 'checkpoint.pt'}")
        tally.add(failure, f"byte {at:,}", res)
        shutil.rmtree(out)
    return tally.line("resume: {held} of {n} byte flips of checkpoint.pt (uplift train "
                      f"--resume) refused in one line, exit 2, or ({resumed}) resumed from "
                      "the saved content")


def same_content(a, b) -> bool:
    import torch

    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and a.shape == b.shape \
            and bool(torch.equal(a, b) or (a.is_floating_point() and torch.equal(
                torch.nan_to_num(a, 1.0), torch.nan_to_num(b, 1.0))))
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(
            same_content(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and len(a) == len(b) and all(
            same_content(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and (a == b or a != a and b != b)


# ---------------------------------------------------------------------- recipes


def bad_values(hint) -> list:
    """Values no numeric key may take, for a field of type `hint` (NaN, +-inf, huge,
    negative; lists of them)."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        items = bad_values(args[0])
        if typing.get_origin(args[0]) is tuple:
            return [[item] for item in items]
        return [[item] * (len(args) if Ellipsis not in typing.get_args(hint) else 1)
                for item in items]
    if origin in (typing.Union, type(int | float)):
        return [v for a in typing.get_args(hint) for v in bad_values(a)]
    if hint is int:
        return [10**20, 2**63, -1, -(10**9)]
    if hint is float:
        return [math.nan, math.inf, -math.inf, 1e300, 1e30, -1e300, -1.0]
    return []


def recipe_rows() -> list[tuple[str, object]]:
    from uplift.model import ModelConfig
    from uplift.recipe import TrainConfig

    rows = []
    for cls, prefix in ((TrainConfig, ""), (ModelConfig, "model.")):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            rows += [(prefix + f.name, v) for v in bad_values(hints[f.name])]
    return rows


def as_yaml(value) -> str:
    return yaml.safe_dump(value, default_flow_style=True).removesuffix("\n...\n").strip()


def recipes(ws: Workspace, trials: int, rng: random.Random) -> str:
    from uplift.recipe import apply_overrides, read_mapping, recipe_path

    rows = recipe_rows()
    tally, keys = Tally(), set()
    base = apply_overrides(read_mapping(recipe_path("h36m_81")), TINY)
    for trial in range(trials):
        key, value = rng.choice(rows)
        keys.add(key)
        out = ws.work / f"recipe-{trial}"
        common = ["--corpus", ws.corpus, "--out", out, "--device", "cpu", "--no-progress"]
        if trial % 2:  # in a recipe file
            data = json.loads(json.dumps(base))
            target, name = (data.setdefault("model", {}), key[6:]) if key.startswith(
                "model.") else (data, key)
            target[name] = value
            recipe = ws.work / f"recipe-{trial}.yaml"
            recipe.write_text(yaml.safe_dump(data))
            args = uplift("train", "--config", recipe, *common)
            where = recipe
        else:
            sets = [a for s in TINY for a in ("--set", s)]
            args = uplift("train", "--config", "h36m_81", *common, *sets, "--set",
                          f"{key}={as_yaml(value)}")
            where = recipe_path("h36m_81")
        res = command(args)
        failure = verdict(res, 2, "uplift: error:", f"uplift: error: {where}: {key}")
        if failure is None and not any(w in res.err for w in ("allowed", "at least")):
            failure = "no range said"
        tally.add(failure, f"{key}={as_yaml(value)} ({'file' if trial % 2 else '--set'})",
                  res)
        shutil.rmtree(out, ignore_errors=True)
    return tally.line("recipes: {held} of {n} random bad values (" + str(len(keys)) +
                      f" of {len({k for k, _ in rows})} numeric keys; NaN, +-inf, huge, "
                      "negative; by --set or in a file) refused in one line naming the "
                      "file and the key, exit 2")


# ---------------------------------------------------------------------- predict inputs


def stream_bomb(path: Path, frames: int, joints: int = 17) -> Path:
    """positions_2d as a plain float32 array of `frames` zero frames, deflated as it is
    written (never whole in memory)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf, \
            zf.open("positions_2d.npy", "w", force_zip64=True) as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f4", "fortran_order": False, "shape": (frames, joints, 2)})
        block = bytes(joints * 2 * 4 * 4096)
        for _ in range(frames // 4096):
            fh.write(block)
    return path


def predict_case(kind: str, path: Path, rng: random.Random
                 ) -> tuple[list[str], int, tuple[str, ...], dict]:
    """Write the input of a random case of `kind`: (extra args, expected exit code, what
    its one line holds, what an exit 0 must show)."""
    g = np.random.default_rng(rng.randrange(2**32))
    frames = rng.randrange(20, 120)
    v = poses_2d(g, frames)
    if kind in ("NaN frames", "NaN frames, --missing error"):
        bad = sorted(rng.sample(range(frames), rng.randrange(1, frames // 2)))
        for t in bad:
            joints = rng.sample(range(17), rng.randrange(1, 17))
            v[t, joints, rng.randrange(2)] = rng.choice([np.nan, np.inf, -np.inf])
        save_npz(path, positions_2d={"S1": {"Walking": [v]}})
        if kind == "NaN frames":
            return [], 0, (), {"filled": {"S1/Walking#0": bad}}
        return ["--missing", "error"], 2, (f"NaN or infinite values in {len(bad)} of "
                                           f"{frames} frames",), {}
    if kind == "empty":
        how = rng.choice(["0 frames", "no sequences", "0 bytes", "no positions_2d",
                          "no actions", "no cameras"])
        if how == "0 bytes":
            path.write_bytes(b"")
        elif how == "no positions_2d":
            save_npz(path, metadata={})
        else:
            value = {"0 frames": {"S1": {"Walking": [v[:0]]}}, "no sequences": {},
                     "no actions": {"S1": {}}, "no cameras": {"S1": {"Walking": []}}}[how]
            save_npz(path, positions_2d=value)
        return [], 2, ("0 frames", "empty", "not a readable .npz", "no key"), {"how": how}
    if kind == "wrong type":
        how = rng.choice(["actions as a list", "cameras as a dict", "text", "wrong joints",
                          "1-D", "a number", "complex", "metadata a list", "subjects a list",
                          "None"])
        value = {"actions as a list": {"S1": [v]}, "cameras as a dict": {"S1": {"W": {"0": v}}},
                 "text": {"S1": {"W": ["sixty frames"]}},
                 "wrong joints": {"S1": {"W": [v[:, :rng.choice([1, 16, 18, 32])]]}},
                 "1-D": {"S1": {"W": [v.ravel()]}}, "a number": {"S1": {"W": [3.0]}},
                 "complex": {"S1": {"W": [v.astype(complex)]}},
                 "metadata a list": {"S1": {"W": [v]}}, "subjects a list": [v],
                 "None": {"S1": {"W": [None]}}}[how]
        members = {"positions_2d": value}
        if how == "metadata a list":
            members["metadata"] = ["h36m"]
        save_npz(path, **members)
        return [], 2, (f"{path}: ",), {"how": how}
    # a deflate bomb: many times the limit, refused from the zip directory
    limit = rng.randrange(1, 9)
    mib = rng.randrange(4 * limit, 160)
    stream_bomb(path, mib * 2**20 // 136 // 4096 * 4096)
    return ["--max-array-mb", str(limit)], 2, (f"more than max_array_mb = {limit:.1f} MiB",), \
        {"mib": mib}


PREDICT_KINDS = ["NaN frames", "NaN frames, --missing error", "empty", "wrong type",
                 "deflate bomb"]


def predict_inputs(ws: Workspace, trials: int, rng: random.Random) -> str:
    tally, kinds = Tally(), collections.Counter()
    ckpt = ws.run / "checkpoint.pt"
    bomb_rss, bomb_mib = 0.0, 0
    for trial in range(trials):
        kind = PREDICT_KINDS[trial % len(PREDICT_KINDS)] if trial < len(PREDICT_KINDS) \
            else rng.choice(PREDICT_KINDS)
        kinds[kind] += 1
        source, out = ws.work / f"in-{trial}.npz", ws.work / f"pred-{trial}.npz"
        extra, code, says, want = predict_case(kind, source, rng)
        res = command(uplift("predict", "--checkpoint", ckpt, "--input", source, "--output",
                             out, "--device", "cpu", *extra))
        failure = verdict(res, code, "uplift: error:", says)
        if failure is None and code == 2 and out.exists():
            failure = "wrote an output"
        if failure is None and code == 0:
            warned = [line for line in res.err.splitlines() if "warning" in line]
            got = positions_3d(out) if out.is_file() else None
            if got is None or not all(np.isfinite(a).all() for a in
                                      got["3d"]["S1"]["Walking"]):
                failure = "bad output"
            elif got["meta"].get("filled_frames") != want["filled"] or len(warned) != 1:
                failure = "filled frames not said"
        if kind == "deflate bomb":
            bomb_rss, bomb_mib = max(bomb_rss, res.rss_mib), max(bomb_mib, want["mib"])
            if failure is None and res.rss_mib > ws.predict_rss + 64:
                failure = "memory"
        tally.add(failure, f"{kind} {want.get('how', '')}", res)
        source.unlink(missing_ok=True)
    said = ", ".join(f"{v} {k}" for k, v in kinds.items())
    mem = (f"; bombs of up to {bomb_mib} MiB refused at a peak RSS of {bomb_rss:.0f} MiB "
           f"(a good prediction: {ws.predict_rss:.0f} MiB)" if bomb_mib else "")
    return tally.line("predict inputs: {held} of {n} random inputs (" + said + ") refused in "
                      "one line naming the file, exit 2, or filled, said in one warning and "
                      "listed (NaN frames, exit 0, finite 3D)" + mem)


# ---------------------------------------------------------------------- archive entries


def motion_arrays(frames: int = 100) -> dict[str, np.ndarray]:
    """A SMPL-H motion at 50 Hz of random poses, each frame drawn anew (jittery, yet a body
    whose long limbs keep their lengths: validate accepts its corpus)."""
    g = np.random.default_rng(frames)
    return {"poses": g.normal(0, 0.2, (frames, 156)),
            "trans": np.zeros((frames, 3)) + [0, 0, 0.9], "betas": np.zeros(16),
            "gender": np.array("male"), "mocap_framerate": np.array(50.0)}


def npy(array) -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array(member, np.asanyarray(array))
    return member.getvalue()


def header_only(shape: tuple, descr: str = "<f8") -> bytes:
    member = io.BytesIO()
    np.lib.format.write_array_header_1_0(member, {"descr": descr, "fortran_order": False,
                                                  "shape": shape})
    return member.getvalue() + b"\0" * 64


def write_members(path: Path, arrays: dict, rename: dict | None = None,
                  replace: dict | None = None, extra: tuple = (),
                  big: tuple[str, str, int] | None = None) -> None:
    """A deflated npz of `arrays`; `big` = (key, member name, frames): that key streamed
    as zero frames of 156 values."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf:
            for key, value in arrays.items():
                if big and key == big[0]:
                    with zf.open(big[1], "w", force_zip64=True) as fh:
                        np.lib.format.write_array_header_1_0(fh, {
                            "descr": "<f8", "fortran_order": False, "shape": (big[2], 156)})
                        for _ in range(big[2] // 1024):
                            fh.write(bytes(156 * 8 * 1024))
                    continue
                data = (replace or {}).get(key, npy(value))
                zf.writestr((rename or {}).get(key, f"{key}.npy"), data)
            for name, data in extra:
                zf.writestr(name, data)


ENTRY_KINDS = ["member without .npy past max_array_mb", "declared frames",
               "forged header", "stored twice", "other dtype", "raw bytes", "truncated",
               "byte flip"]


def entry_case(kind: str, path: Path, rng: random.Random
               ) -> tuple[tuple[str, ...], dict | None, int]:
    """Write one hostile archive file: (words its reason must hold, the arrays it must
    read as when it may be converted, decompressed MiB of a bomb)."""
    arrays = motion_arrays()
    key = rng.choice(["poses", "trans", "betas"])
    name = rng.choice([key, f"{key}.npy"])  # the key np.load reads it as, either way
    if kind == "member without .npy past max_array_mb":
        mib = rng.randrange(10, 200)
        write_members(path, arrays, big=(key, rng.choice([key, f"{key}.npy"]),
                                         mib * 2**20 // (156 * 8 * 1024) * 1024))
        return ("max_array_mb", "max_frames"), None, mib
    if kind == "declared frames":
        shape = (rng.randrange(100_001, 10**10), 3 if key == "trans" else 156)
        write_members(path, arrays, rename={key: name}, replace={key: header_only(shape)})
        return ("max_frames", "declares", "max_array_mb"), None, 0
    if kind == "forged header":
        shape = (rng.randrange(1000, 90_000), 156) if key != "betas" else (rng.randrange(
            100, 10**5),)
        write_members(path, arrays, rename={key: name}, replace={key: header_only(shape)})
        return ("declares", "holds"), None, 0
    if kind == "stored twice":
        write_members(path, arrays, rename={key: name},
                      extra=((rng.choice([key, f"{key}.npy"]), npy(arrays[key])),))
        return ("stored twice",), None, 0
    if kind == "other dtype":
        dtype = rng.choice([np.int8, np.int32, np.uint16, np.complex64, np.bool_])
        write_members(path, arrays, rename={key: name},
                      replace={key: npy(arrays[key].astype(dtype))})
        return ("not real floats", "dtype"), None, 0
    if kind == "raw bytes":
        raw = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 400)))
        write_members(path, arrays, rename={key: name}, replace={key: raw})
        return ("unreadable", "header", "not", "key"), None, 0
    np.savez(path, **arrays) if rng.random() < 0.5 else np.savez_compressed(path, **arrays)
    data = bytearray(path.read_bytes())
    if kind == "truncated":
        del data[rng.randrange(len(data)):]
        path.write_bytes(bytes(data))
        return ("",), None, 0
    at = rng.randrange(len(data))
    data[at] ^= rng.randrange(1, 256)
    path.write_bytes(bytes(data))
    try:
        with np.load(path) as z:
            after = {k: z[k] for k in z.files}
    except Exception:  # noqa: BLE001 - numpy cannot read it: it must be skipped
        after = None
    return ("",), after if after is not None and same_tree(after, arrays) else None, 0


def archive_entries(ws: Workspace, trials: int, rng: random.Random) -> str:
    """One run over an archive of a good motion and `trials` random hostile files."""
    root = ws.work / "hostile-archive"
    good = root / "CMU" / "01" / "good_poses.npz"
    good.parent.mkdir(parents=True)
    np.savez(good, **motion_arrays())
    cases, kinds, bombs = {}, collections.Counter(), 0
    for trial in range(trials):
        kind = ENTRY_KINDS[trial % len(ENTRY_KINDS)] if trial < len(ENTRY_KINDS) \
            else rng.choice(ENTRY_KINDS)
        kinds[kind] += 1
        rel = f"CMU/{10 + trial % 5}/hostile{trial}_poses.npz"
        says, same, mib = entry_case(kind, root / rel, rng)
        cases[rel] = (kind, says, same)
        bombs += mib
    config = ws.work / "hostile.yaml"
    config.write_text(CONFIG.format(archive=root, models=ws.models, fmt="parquet").replace(
        "shard_frames: 1500", "shard_frames: 150") +
        "max_frames: 100000\nmax_array_mb: 8\nmax_skipped_fraction: 1.0\n")
    out = ws.work / "hostile-corpus"
    res = command(pipeline("run", config, "--output", out, "--no-progress"))
    tally = Tally()
    whole = verdict(res, 0, "error:")
    inputs = {}
    if whole is None:
        inputs = {i["relpath"]: i for i in json.loads((out / "manifest.json").read_text())
                  ["inputs"]}
    for rel, (kind, says, same) in cases.items():
        record = inputs.get(rel)
        failure = whole
        if failure is None:
            reason = record and record.get("reason") or ""
            if record is None:
                failure = "not accounted for"
            elif record["status"] == "ok":
                failure = None if same is not None else "converted"
            elif record["status"] != "skipped" or "\n" in reason or not reason:
                failure = "no one-line reason"
            elif not any(s in reason for s in says):
                failure = "reason"
            res.err = f"{rel}: {reason}"
        tally.add(failure, f"{kind} {rel}", res)
    problems = validate_corpus(out) if whole is None else ["the run failed"]
    ok = inputs.get("CMU/01/good_poses.npz", {}).get("status") == "ok" and not problems
    converted = sum(1 for rel in cases if inputs.get(rel, {}).get("status") == "ok")
    said = ", ".join(f"{v} {k}" for k, v in kinds.items())
    return tally.line(
        "archive entries: {held} of {n} random hostile files (" + said + ") skipped with a "
        f"one-line reason in one run (exit {res.code}), or ({converted}) converted where "
        f"the file still reads as written; the good file converted and the corpus valid: "
        f"{'yes' if ok else 'NO'}; {bombs} MiB of bombs, the run's peak RSS "
        f"{res.rss_mib:.0f} MiB" + (f"\n    corpus not valid: {len(problems)} problem(s), "
                                    f"e.g. {problems[0]}" if problems and whole is None
                                    else ""))


# ---------------------------------------------------------------------- output folder


REMOVED = "the output folder was removed or replaced during the run"


def output_folder(ws: Workspace, trials: int, rng: random.Random) -> str:
    """A run of the demo config whose --output is removed, replaced or mounted read-only
    at a random moment after its first part-manifest."""
    ways = ["removed", "replaced"] + (["read-only"] if os.geteuid() == 0 else [])
    tally, kinds, early = Tally(), collections.Counter(), 0
    for trial in range(trials):
        way = ways[trial % len(ways)] if trial < len(ways) else rng.choice(ways)
        out = ws.work / f"folder-{trial}"
        delay = rng.uniform(0.0, 1.0)
        state = {"at": None, "done": False}

        def during(pid, out=out, way=way, delay=delay, state=state):
            parts = out / "parts"
            if state["at"] is None:
                if parts.is_dir() and any(parts.glob("*.json")):
                    state["at"] = time.perf_counter() + delay
                return False
            if time.perf_counter() < state["at"]:
                return False
            # the manifest written: the run's last write is done, a change is too late
            state["late"] = (out / "manifest.json").exists()
            if way == "removed":
                shutil.rmtree(out, ignore_errors=True)
            elif way == "replaced":
                out.rename(out.with_name(out.name + ".old"))
                out.mkdir()
            else:
                subprocess.run(["mount", "--bind", str(out), str(out)], check=True)
                subprocess.run(["mount", "-o", "remount,ro,bind", str(out)], check=True)
            state["done"] = True
            return True

        try:
            res = command(pipeline("run", ws.config, "--output", out, "--no-progress"),
                          during=during)
        finally:
            if way == "read-only" and state["done"]:
                subprocess.run(["umount", str(out)], check=False)
        if not state["done"] or state.get("late"):  # finished before the change: no trial
            early += 1
            shutil.rmtree(out, ignore_errors=True)
            continue
        kinds[way] += 1
        if way == "read-only":
            failure = verdict(res, res.code if res.code in (1, 2) else 1, "error:",
                              ("Read-only file system",))
            if failure is None:  # made writable again, the rerun resumes to a valid corpus
                again = command(pipeline("run", ws.config, "--output", out, "--no-progress"))
                if again.code != 0 or validate_corpus(out):
                    failure, res = "rerun", again
        else:
            failure = verdict(res, 1, "error:", (REMOVED,))
            if failure is None and way == "removed" and out.exists():
                failure = "folder recreated"
            if failure is None and way == "replaced" and any(out.iterdir()):
                failure = "wrote into the new folder"
        tally.add(failure, way, res)
        shutil.rmtree(out, ignore_errors=True)
        shutil.rmtree(out.with_name(out.name + ".old"), ignore_errors=True)
    said = ", ".join(f"{v} {k}" for k, v in kinds.items())
    return tally.line("output folder: {held} of {n} runs whose --output was changed mid-run ("
                      + said + ") stopped in one line (exit 1 'removed or replaced', the "
                      "folder never recreated or written into; read-only: exit "
                      "1 or 2 naming it, the rerun resumed to a valid corpus)"
                      + (f"; {early} run(s) finished before the change" if early else ""))


# ---------------------------------------------------------------------- plausibility


def rehash(folder: Path, edit: Callable, shard: int, clip: int) -> str:
    """`edit` one clip, rewrite its shard (content checksum recomputed), its 2D projected
    again, the manifest's and the part-manifest's size and sha256 updated."""
    manifest = json.loads((folder / "manifest.json").read_text())
    entry = manifest["shards"][shard]
    path = folder / entry["path"]
    old = dict(entry)
    stored, meta = read_shard(path)
    edited = edit(stored[clip])
    camera = Camera.from_dict(edited.camera)
    pixels = camera.project(edited.joints_3d_camera.astype(np.float64))
    stored[clip] = dataclasses.replace(edited, joints_2d=pixels.astype(np.float32))
    write_shard(path, stored, joint_set=meta["joint_set"], joint_names=meta["joint_names"],
                extra=meta["extra"])
    entry.update(bytes=path.stat().st_size, sha256=sha256_file(path))
    manifest["totals"]["bytes"] += entry["bytes"] - old["bytes"]
    (folder / "manifest.json").write_text(json.dumps(manifest, indent=1))
    for part_path in (folder / "parts").glob("*.json"):
        part = json.loads(part_path.read_text())
        if part.get("shard") == old:
            part["shard"] = dict(entry)
            part_path.write_text(json.dumps(part, indent=1))
    return stored[clip].clip_id


def _joints(clip, fn):
    x = clip.joints_3d_camera.copy()
    return dataclasses.replace(clip, joints_3d_camera=fn(x).astype(np.float32))


def plausibility_edit(kind: str, rng: random.Random, names: list[str]
                      ) -> tuple[Callable, str]:
    if kind == "moved away":
        metres = rng.uniform(20, 2000)
        return (lambda c: _joints(c, lambda x: x + np.float32([0, 0, metres]))), \
            f"{metres:.0f} m farther"
    if kind == "scaled":
        f = rng.choice([rng.uniform(0.01, 0.5), rng.uniform(2.0, 8.0)])
        return (lambda c: _joints(c, lambda x: x[:, :1] + np.float32(f) * (x - x[:, :1]))), \
            f"x {f:.2f}"
    if kind == "teleported":
        metres = rng.uniform(1.0, 10.0)

        def jump(x):
            frame = rng.randrange(1, len(x))
            x[frame:] += np.float32(metres) * x[frame, 0] / np.linalg.norm(x[frame, 0])
            return x
        return (lambda c: _joints(c, jump)), f"{metres:.1f} m in one frame"
    if kind == "growing":
        last = rng.uniform(1.5, 3.0)

        def grow(x):
            s = np.linspace(1.0, last, len(x), dtype=np.float32)[:, None, None]
            return x[:, :1] + s * (x - x[:, :1])
        return (lambda c: _joints(c, grow)), f"to x {last:.2f}"
    if kind == "head and a limb end swapped":
        a = names.index("head")
        b = names.index(rng.choice(["left_wrist", "right_wrist", "left_ankle",
                                    "right_ankle"]))

        def swap(x):
            x[:, [a, b]] = x[:, [b, a]]
            return x
        return (lambda c: _joints(c, swap)), names[b]
    f = rng.uniform(0.99, 1.01)  # a control, inside every bound
    return (lambda c: _joints(c, lambda x: x[:, :1] + np.float32(f) * (x - x[:, :1]))), \
        f"x {f:.3f}"


PLAUSIBILITY_KINDS = ["moved away", "scaled", "teleported", "growing",
                      "head and a limb end swapped", "control"]


def plausibility(ws: Workspace, trials: int, rng: random.Random) -> str:
    names = list(load_joint_set("h36m17").names)
    shards = json.loads((ws.corpus / "manifest.json").read_text())["shards"]
    tally, kinds, controls = Tally(), collections.Counter(), 0
    for trial in range(trials):
        kind = PLAUSIBILITY_KINDS[trial % len(PLAUSIBILITY_KINDS)] \
            if trial < len(PLAUSIBILITY_KINDS) else rng.choice(PLAUSIBILITY_KINDS)
        kinds[kind] += 1
        folder = shutil.copytree(ws.corpus, ws.work / f"plausible-{trial}")
        shard = rng.randrange(len(shards))
        edit, how = plausibility_edit(kind, rng, names)
        clip_id = rehash(folder, edit, shard, rng.randrange(shards[shard]["clips"]))
        res = command(pipeline("validate", folder, "--max-problems", "0"))
        lines = res.out.splitlines()[1:]
        if kind == "control":
            controls += 1
            failure = verdict(res, 0, "") or ("flagged" if lines else None)
        else:
            failure = verdict(res, 1, "")
            # caught by plausibility, or by a check before it (a body scaled 5 times
            # leaves the image and passes behind the camera: depth, image lines)
            if failure is None and (not lines or not all(
                    f"clip {clip_id!r}" in line for line in lines)):
                failure = "not named"
        tally.add(failure, f"{kind} {how} {clip_id}", res)
        shutil.rmtree(folder)
    said = ", ".join(f"{v} {k}" for k, v in kinds.items() if k != "control")
    return tally.line("plausibility: {held} of {n} clips edited then re-hashed (" + said +
                      f"; {controls} small controls) caught by validate naming the clip, "
                      "exit 1 (the controls: exit 0, no line)")


# ---------------------------------------------------------------------- main


@dataclasses.dataclass
class Counts:
    checkpoint_flips: int = 6
    truncations: int = 2
    resume_flips: int = 1
    recipes: int = 4
    predict_inputs: int = 5
    entries: int = 16
    folder: int = 3
    plausibility: int = 6


def add_arguments(ap: argparse.ArgumentParser) -> None:
    d = Counts()
    ap.add_argument("--checkpoint-flips", type=int, default=d.checkpoint_flips,
                    help="byte flips of checkpoint.pt given to uplift predict")
    ap.add_argument("--truncations", type=int, default=d.truncations,
                    help="truncations of checkpoint.pt given to uplift predict")
    ap.add_argument("--resume-flips", type=int, default=d.resume_flips,
                    help="byte flips of checkpoint.pt given to uplift train --resume")
    ap.add_argument("--recipes", type=int, default=d.recipes, help="random bad recipe values")
    ap.add_argument("--predict-inputs", type=int, default=d.predict_inputs,
                    help="random bad uplift predict inputs")
    ap.add_argument("--entries", type=int, default=d.entries,
                    help="random hostile archive files (in one run)")
    ap.add_argument("--folder-trials", type=int, default=d.folder,
                    help="runs whose output folder is changed mid-run")
    ap.add_argument("--plausibility", type=int, default=d.plausibility,
                    help="clips edited then re-hashed for validate")


def counts_from(args: argparse.Namespace) -> Counts:
    return Counts(args.checkpoint_flips, args.truncations, args.resume_flips, args.recipes,
                  args.predict_inputs, args.entries, args.folder_trials, args.plausibility)


def surfaces(ws: Workspace, counts: Counts, rng: random.Random):
    """The lines of every surface, as each finishes (its seconds after its first line)."""
    trials = [(checkpoint_flips, (counts.checkpoint_flips, counts.truncations)),
              (resume_flips, (counts.resume_flips,)), (recipes, (counts.recipes,)),
              (predict_inputs, (counts.predict_inputs,)), (archive_entries, (counts.entries,)),
              (output_folder, (counts.folder,)), (plausibility, (counts.plausibility,))]
    for trial, n in trials:
        if any(n):
            start = time.perf_counter()
            first, *rest = trial(ws, *n, rng).split("\n")
            yield "\n".join([f"{first} [{time.perf_counter() - start:.0f} s]", *rest])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    add_arguments(ap)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    warnings.simplefilter("ignore", SyntheticDataWarning)
    rng = random.Random(args.seed)
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="surfaces-") as tmp:
        ws = prepare(Path(tmp))
        print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python "
              f"{platform.python_version()}; demo corpus, a tiny uplift run of 3 steps, "
              f"set up in {time.perf_counter() - t0:.0f} s", flush=True)
        for line in surfaces(ws, counts_from(args), rng):
            print(line, flush=True)
    print(f"surfaces: {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
