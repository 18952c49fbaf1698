"""Hostile inputs to the training package (issue 20), one table per surface: checkpoint
files (evaluate, predict, finetune), resuming a run (damaged state, another corpus),
``uplift predict`` inputs (and ``mocap-pipeline h36m``'s), recipe values. Every row is a
command as a user types it, with the exit status and the one line it must say; none
may end in a traceback or exit 0 with bad output.
"""

from __future__ import annotations

import json
import math
import pickle
import pickletools
import shutil
import struct
import tracemalloc
import typing
import zipfile
from dataclasses import asdict, fields
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from mocap_pipeline.errors import BadInput, ConfigError
from mocap_pipeline.sources.amass import ReadLimits
from tests.helpers import tiny_train_args
from uplift.checkpoint import checked_checkpoint, write_checkpoint
from uplift.model import ModelConfig, UpliftUpsample
from uplift.predict import fill_missing, keypoint_file_sequences
from uplift.recipe import TrainConfig, config_from_mapping, config_to_mapping, recipe_path
from uplift.recipe import read_mapping as read_recipe

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY = ModelConfig(tokens=5, d_joint=8, d_temp=16, spatial_blocks=1, temporal_blocks=1,
                   heads=2)
#: stderr lines the commands say before their work (not errors)
_PREAMBLE = ("uplift: recipe:", "uplift: evaluating", "uplift: fine-tuning recipe")


def tiny_content(**change) -> dict:
    """The content of a checkpoint of a tiny model (frames 9, s_out 2), `change`d; a
    change to None removes the key."""
    torch.manual_seed(0)
    content = {"model": UpliftUpsample(TINY).state_dict(), "model_config": asdict(TINY),
               "train_config": config_to_mapping(TrainConfig(frames=9, out_stride=2,
                                                             in_strides=(2, 4), model=TINY))}
    content.update(change)
    return {k: v for k, v in content.items() if v is not None}


def error_lines(capsys, prefix: str = "uplift: error:") -> tuple[list[str], str]:
    """(the error lines a command printed, all it printed on stderr)."""
    err = capsys.readouterr().err
    return [line for line in err.splitlines() if line.startswith(prefix)], err


def assert_one_line(capsys, code: int, says: str, starts: str = "uplift: error: ") -> str:
    """The command exited 2 with exactly one error line, which holds `says`."""
    lines, err = error_lines(capsys, starts.rstrip())
    assert code == 2, err
    assert len(lines) == 1 and says in lines[0], err
    assert "Traceback" not in err
    return lines[0]


# ------------------------------------------------------------------ checkpoints


def _member_data(path: Path, name: str) -> int:
    """Byte offset in the file of the data of the zip member ending in `name`."""
    with zipfile.ZipFile(path) as zf:
        info = next(i for i in zf.infolist() if i.filename.endswith(name))
    head = path.read_bytes()[info.header_offset:info.header_offset + 30]
    name_len, extra_len = struct.unpack("<2H", head[26:30])
    return info.header_offset + 30 + name_len + extra_len


def flip(path: Path, offset: int, bit: int = 0) -> None:
    data = bytearray(path.read_bytes())
    data[offset] ^= 1 << bit
    path.write_bytes(bytes(data))


def _lr_offset(path: Path) -> int:
    """Offset of the last byte (the mantissa's lowest) of lr's float in the pickle."""
    data = path.read_bytes()
    key = data.index(b"X\x02\x00\x00\x00lr")          # BINUNICODE "lr"
    opcode = data.index(b"G", key + 7)                  # BINFLOAT, big-endian
    assert opcode - key < 16 and struct.unpack(">d", data[opcode + 1:opcode + 9])[0] == 4e-5
    return opcode + 8


def _memo_reference(path: Path) -> int:
    """Offset of the index byte of the first early BINGET (a reference to an object the
    pickle made before) in data.pkl, which torch stores uncompressed."""
    with zipfile.ZipFile(path) as zf:
        pkl = zf.read(next(n for n in zf.namelist() if n.endswith("data.pkl")))
    pos = next(pos for op, arg, pos in pickletools.genops(pkl)
               if op.name == "BINGET" and arg < 64)
    return _member_data(path, "data.pkl") + pos + 1


def _write_case(case: str, path: Path, tmp_path: Path) -> None:
    """The damaged checkpoint of row `case` at `path` (sealed with a checksum unless the
    damage is the file's)."""
    good = tiny_content()
    if case == "empty":
        path.write_bytes(b"")
    elif case == "truncated":
        write_checkpoint(tmp_path / "good.pt", good)
        whole = (tmp_path / "good.pt").read_bytes()
        path.write_bytes(whole[: len(whole) // 2])
    elif case == "a folder":
        path.mkdir()
    elif case == "bare tensor":
        torch.save(torch.zeros(3), path)
    elif case == "pickle payload":
        class Payload:
            def __reduce__(self):
                return (print, ("code ran",))
        path.write_bytes(pickle.dumps({"model": Payload()}))
    elif case.startswith("bit in"):
        write_checkpoint(path, good)
        where = {"bit in a weight": lambda: _member_data(path, "data/0"),
                 "bit in lr": lambda: _lr_offset(path),
                 "bit in the checksum's key": lambda: path.read_bytes().index(b"sha256"),
                 "bit in a pickle reference": lambda: _memo_reference(path),
                 "bit in the zip directory": lambda: path.read_bytes().index(b"PK\x01\x02")}
        flip(path, where[case](), 7 if case == "bit in a pickle reference" else 0)
    else:
        mcfg = good["model_config"]
        state = dict(good["model"])
        first = next(k for k, v in state.items() if v.is_floating_point())
        state[first] = torch.full_like(state[first], float("nan"))
        change = {"no model_config": {"model_config": None},
                  "unknown key": {"model_config": {**mcfg, "d_tmp": 3}},
                  "another model": {"model_config": {**mcfg, "d_joint": 4}},
                  "huge model": {"model_config": {**mcfg, "d_temp": 4096}},
                  "beyond range": {"model_config": {**mcfg, "d_temp": 40000}},
                  "no heads": {"model_config": {**mcfg, "heads": 0}},
                  "nan weights": {"model": state}}[case]
        write_checkpoint(path, tiny_content(**change))


CHECKPOINTS = [
    ("empty", "not a checkpoint of uplift train, or damaged"),
    ("truncated", "not a checkpoint of uplift train, or damaged"),
    ("a folder", "a folder without checkpoint.pt"),
    ("bare tensor", "holds a Tensor, not a checkpoint"),
    ("pickle payload", "not a checkpoint of uplift train, or damaged (UnpicklingError"),
    ("no model_config", "no key model_config"),
    ("unknown key", "key model_config: unknown keys ['d_tmp']"),
    ("another model", "key model: weights of another model than its model_config"),
    # refused from its shapes on the meta device: the 4096-wide model is never allocated
    ("huge model", "key model: weights of another model than its model_config"),
    ("beyond range", "key model_config: model.d_temp: 40000 is outside the allowed range "
                     "[1, 4,096]"),
    ("no heads", "key model_config: model.heads: 0 is outside the allowed range [1, 256]"),
    ("nan weights", "holds NaN or infinite values"),
    # one flipped bit loads silently without the checksum (a float's lowest bit)
    ("bit in a weight", "damaged: its content does not hash to the sha256 recorded"),
    ("bit in lr", "damaged: its content does not hash to the sha256 recorded"),
    ("bit in the checksum's key", "unknown key(s) ['rha256']"),
    ("bit in the zip directory", "not a checkpoint of uplift train, or damaged"),
    # a reference to no object: torch's unpickler fails with a KeyError of its own
    ("bit in a pickle reference", "not a checkpoint of uplift train, or damaged (KeyError: "),
]


@pytest.mark.parametrize("case, says", CHECKPOINTS, ids=[c for c, _ in CHECKPOINTS])
def test_a_damaged_checkpoint_is_one_line_and_exit_2_everywhere(tmp_path, capsys, case, says):
    """evaluate, predict and finetune refuse it before building a model or reading the
    corpus (there is none here); no traceback, no code from the file runs."""
    from uplift.cli import main

    path = tmp_path / "bad.pt"
    _write_case(case, path, tmp_path)
    (tmp_path / "in.npz").write_bytes(b"")
    for args in (["evaluate", "--checkpoint", str(path), "--corpus", str(tmp_path)],
                 ["predict", "--checkpoint", str(path), "--input", str(tmp_path / "in.npz"),
                  "--output", str(tmp_path / "o.npz")],
                 ["finetune", "--checkpoint", str(path), "--corpus", str(tmp_path), "--out",
                  str(tmp_path / "ft")]):
        code = main(args + ["--device", "cpu"])
        captured = capsys.readouterr()
        err = [line for line in captured.err.splitlines() if not line.startswith(_PREAMBLE)]
        assert code == 2, (case, args[0], captured.err)
        assert len(err) == 1 and err[0].startswith(f"uplift: error: {path}: "), (case, err)
        assert says in err[0] and "Traceback" not in captured.err, (case, err)
        assert "code ran" not in captured.out


def _same(a, b) -> bool:
    """Equal content, tensors by value (the oracle of an unchanged load)."""
    if isinstance(a, torch.Tensor):
        return isinstance(b, torch.Tensor) and a.dtype == b.dtype and torch.equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return isinstance(b, list | tuple) and len(a) == len(b) and all(
            _same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def test_any_flipped_bit_loads_unchanged_or_is_one_line(tmp_path):
    """Bits all over a sealed file (zip headers, the pickle, tensor data, the directory):
    each load gives the saved content back (a bit the reader never uses) or one
    ConfigError line naming the file; never other content, never another exception."""
    good = tmp_path / "good.pt"
    write_checkpoint(good, tiny_content())
    saved = torch.load(good, weights_only=True)
    data = good.read_bytes()
    bad, refused = tmp_path / "bad.pt", 0
    for k in range(48):
        offset = (k * 7919 + 13) * len(data) // (48 * 7919)
        bad.write_bytes(data)
        flip(bad, offset, k % 8)
        try:
            content, _ = checked_checkpoint(bad)
        except ConfigError as error:
            assert str(error).startswith(f"{bad}: ") and "\n" not in str(error), offset
            refused += 1
            continue
        assert _same(content, saved), f"bit {k % 8} of byte {offset} changed the content"
    assert refused >= 24  # most of the file is what the reader uses


def test_checkpoints_without_a_checksum_still_load(tmp_path):
    """Files written before the checksum (no ``sha256`` key) load as they did; a sealed
    one loads to what was saved."""
    torch.save(tiny_content(), tmp_path / "old.pt")
    write_checkpoint(tmp_path / "new.pt", tiny_content())
    old, cfg = checked_checkpoint(tmp_path / "old.pt")
    new, _ = checked_checkpoint(tmp_path / "new.pt")
    assert "sha256" not in old and len(new["sha256"]) == 64 and cfg == TINY
    assert _same({k: v for k, v in new.items() if k != "sha256"}, old)


# ------------------------------------------------------------------ resume




@pytest.fixture(scope="module")
def trained(tmp_path_factory, parquet_corpus):
    """(corpus, run): a copy of the parquet corpus and a run of 3 steps on it."""
    from uplift.cli import main

    root = tmp_path_factory.mktemp("resume")
    corpus = root / "corpus"
    shutil.copytree(parquet_corpus[0], corpus)
    assert main(tiny_train_args(corpus, root / "run", "--max-steps", "3")) == 0
    return corpus, root / "run"


def _other_corpus(corpus: Path, to: Path) -> Path:
    """A copy of `corpus` with its shards listed in reverse order: the same clips, other
    window indices, so another corpus for a resumed run."""
    shutil.copytree(corpus, to)
    manifest = json.loads((to / "manifest.json").read_text())
    assert len(manifest["shards"]) > 1
    manifest["shards"] = manifest["shards"][::-1]
    (to / "manifest.json").write_text(json.dumps(manifest))
    return to


def _state_moment(ts):
    """A per-parameter optimiser state tensor of a checkpoint's train_state (a moment)."""
    state = ts["optimizer"]["state"]
    entry = state[next(iter(state))]
    return entry, next(k for k, v in entry.items() if isinstance(v, torch.Tensor) and v.ndim)


def _damage(case: str, ckpt: dict, tmp_path: Path, corpus: Path) -> Path:
    """Edit checkpoint content `ckpt` for row `case`; returns the corpus to resume on."""
    ts = ckpt["train_state"]
    if case == "negative step":
        ckpt["step"] = -7
    elif case == "rng":
        ts["rng"]["torch"] = "not a state"
    elif case == "moment shape":
        entry, name = _state_moment(ts)
        entry[name] = torch.zeros(3, 3, 3)
    elif case == "nan raw weights":
        raw = ckpt["raw_model"] if ckpt.get("raw_model") else ckpt["model"]
        first = next(k for k, v in raw.items() if v.is_floating_point())
        raw[first] = torch.full_like(raw[first], float("inf"))
        ckpt["raw_model"] = raw
    elif case == "no history":
        del ts["history"]
    elif case == "no corpus entry":  # written before the corpus was recorded
        del ckpt["corpus"]
    elif case == "another corpus":
        return _other_corpus(corpus, tmp_path / "other")
    elif case == "corpus changed in place":
        ckpt["corpus"]["folder"] = str(_other_corpus(corpus, tmp_path / "same"))
        return tmp_path / "same"
    elif case == "moved corpus":
        shutil.copytree(corpus, tmp_path / "moved")
        return tmp_path / "moved"
    return corpus


RESUMES = [
    ("negative step", 2, "key step: -7 is not a step of this run (0 .. 8)"),
    ("rng", 2, "key train_state.rng: not a torch RNG state"),
    ("moment shape", 2, "key train_state: the optimiser or RNG state does not fit"),
    ("nan raw weights", 2, "key raw_model: "),
    ("no history", 2, "key train_state.history: missing or damaged"),
    ("flipped bit", 2, "damaged: its content does not hash to the sha256 recorded"),
    ("another corpus", 2, "is another corpus"),
    ("corpus changed in place", 2, "has changed since"),
    ("moved corpus", 0, "resuming after step 3"),
    ("no corpus entry", 0, "resuming after step 3"),
]


@pytest.mark.parametrize("case, code, says", RESUMES, ids=[c for c, _, _ in RESUMES])
def test_resume_refuses_damage_and_another_corpus_in_one_line(tmp_path, capsys, trained,
                                                              case, code, says):
    """``train --resume``: a damaged checkpoint (sealed again after the edit, so what
    fires is the check of that key; or a flipped bit, caught by the checksum) or another
    corpus than the run's is one line naming the checkpoint and the key, exit 2; the same
    corpus moved elsewhere, or a checkpoint from before corpora were recorded, resumes."""
    from uplift.cli import main

    corpus, run = trained
    out = tmp_path / "run"
    shutil.copytree(run, out)
    path = out / "checkpoint.pt"
    if case == "flipped bit":
        flip(path, _member_data(path, "data/0"))
    else:
        ckpt = torch.load(path, weights_only=True)
        corpus = _damage(case, ckpt, tmp_path, corpus)
        write_checkpoint(path, {k: v for k, v in ckpt.items() if k != "sha256"})
    capsys.readouterr()
    got = main(tiny_train_args(corpus, out, "--resume", *(["--max-steps", "4"] if code == 0
                                                       else [])))
    if code == 0:
        err = capsys.readouterr().err
        assert got == 0 and f"uplift: {says}" in err.splitlines(), err
        return
    line = assert_one_line(capsys, got, says, f"uplift: error: {path}: ")
    if "corpus" in case:  # both corpora named, and the way out
        assert str(trained[0]) in line or case == "corpus changed in place", line
        assert f"--corpus {corpus}" in line and "train from scratch" in line, line


def test_finetuning_on_another_corpus_is_not_refused(tmp_path, capsys, trained):
    """A run's checkpoint starts a new run on any corpus (``--init``): that is not a
    resume; the new run records its own corpus."""
    from uplift.cli import main

    corpus, run = trained
    other = _other_corpus(corpus, tmp_path / "other")
    assert main(tiny_train_args(other, tmp_path / "ft", "--init", str(run / "checkpoint.pt"),
                            "--max-steps", "1")) == 0, capsys.readouterr().err
    recorded = torch.load(tmp_path / "ft" / "checkpoint.pt", weights_only=True)["corpus"]
    before = torch.load(run / "checkpoint.pt", weights_only=True)["corpus"]
    assert recorded["folder"] == str(other) and recorded["digest"] != before["digest"]


# ------------------------------------------------------------------ predict inputs


@pytest.fixture(scope="module")
def tiny_weights(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    write_checkpoint(path, tiny_content())
    return path


def _poses_2d(frames: int = 40, joints: int = 17) -> np.ndarray:
    """(frames, joints, 2) pixels inside a 1000 x 1000 image."""
    return np.random.default_rng(0).uniform(200, 800, (frames, joints, 2))


def _holes(v: np.ndarray) -> np.ndarray:
    v = v.copy()
    v[3:8, 2] = np.nan
    v[20, :, 1] = np.inf
    return v


def _save(path: Path, **members) -> Path:
    """An .npz of `members`, dicts and lists pickled as 0-d object arrays (VideoPose3D's
    way)."""
    def held(v):
        if not isinstance(v, dict | list):
            return v
        box = np.empty((), dtype=object)
        box[()] = v
        return box
    np.savez(path, **{k: held(v) for k, v in members.items()})
    return path


def _not_a_zip(path: Path) -> Path:
    path.write_bytes(b"x" * 100)
    return path


def _stream_bomb(path: Path, frames: int) -> Path:
    """An .npz whose plain positions_2d array of `frames` zero frames is deflated as it
    is written (a few MiB on disk, never whole in memory)."""
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as zf, \
            zf.open("positions_2d.npy", "w", force_zip64=True) as fh:
        np.lib.format.write_array_header_1_0(
            fh, {"descr": "<f4", "fortran_order": False, "shape": (frames, 17, 2)})
        block = bytes(17 * 2 * 4 * 4096)
        for _ in range(frames // 4096):
            fh.write(block)
    return path


def _pickled_bomb(path: Path, mib: int) -> Path:
    """positions_2d as the usual pickled dict holding one `mib` MiB array of zeros."""
    zeros = np.zeros((mib * 2**20 // (17 * 2 * 4), 17, 2), np.float32)
    np.savez_compressed(path, positions_2d=np.array({"S1": {"Walking": [zeros]}}, dtype=object))
    return path


def _predict_input(case: str, tmp: Path) -> tuple[Path, list[str]]:
    """(the input file of row `case`, extra arguments)."""
    v = _poses_2d()
    one = {"S1": {"Walking": [v]}}
    files = {
        "missing 2D filled": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [_holes(v)]}}),
        "missing 2D, --missing error": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [_holes(v)]}}),
        "a joint never seen": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [np.where(np.arange(17)[None, :, None] == 4, np.nan, v)]}}),
        "0 frames": lambda: _save(tmp / "in.npz", positions_2d={"S1": {"Walking": [v[:0]]}}),
        "no sequences": lambda: _save(tmp / "in.npz", positions_2d={}),
        "actions as a list": lambda: _save(tmp / "in.npz", positions_2d={"S1": [v]}),
        "cameras as a dict": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": {"0": v}}}),
        "no cameras": lambda: _save(tmp / "in.npz", positions_2d={"S1": {"Walking": []}}),
        "complex pixels": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [v + 1j]}}),
        "boolean pixels": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [v > 500]}}),
        "wrong joints": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [v[:, :16]]}}),
        "metadata a list": lambda: _save(tmp / "in.npz", positions_2d=one,
                                         metadata=["h36m"]),
        "num_joints text": lambda: _save(tmp / "in.npz", positions_2d=one,
                                         metadata={"num_joints": "seventeen"}),
        "image width NaN": lambda: _save(tmp / "in.npz", positions_2d=one, metadata={
            "video_metadata": {"S1": {"w": float("nan"), "h": 1000}}}),
        "--width 0": lambda: _save(tmp / "in.npz", positions_2d=one),
        "2D far outside the image": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {"Walking": [v * 1e36]}}),
        "not a zip": lambda: _not_a_zip(tmp / "in.npz"),
        "no positions_2d": lambda: _save(tmp / "in.npz", metadata={}),
        "longer than --max-frames": lambda: _save(tmp / "in.npz", positions_2d=one),
        "deflate bomb": lambda: _stream_bomb(tmp / "in.npz", 16 * 4096),
        "pickled deflate bomb": lambda: _pickled_bomb(tmp / "in.npz", 8),
        "one array referenced often": lambda: _save(tmp / "in.npz", positions_2d={
            "S1": {f"A{i}": [v] * 4 for i in range(400)}}),
    }
    extra = {"missing 2D, --missing error": ["--missing", "error"],
             "--width 0": ["--width", "0", "--height", "1000"],
             "longer than --max-frames": ["--max-frames", "30"],
             "deflate bomb": ["--max-array-mb", "1"],
             "pickled deflate bomb": ["--max-array-mb", "1"],
             "one array referenced often": ["--max-array-mb", "8"]}
    return files[case](), extra.get(case, [])


PREDICT_INPUTS = [
    ("missing 2D, --missing error", "positions_2d S1/Walking camera 0: NaN or infinite "
                                    "values in 6 of 40 frames (3-7, 20)"),
    ("a joint never seen", "camera 0: joint 4 is NaN or infinite in all 40 frames"),
    ("0 frames", "positions_2d S1/Walking camera 0: 0 frames"),
    ("no sequences", "key 'positions_2d' is empty"),
    ("actions as a list", "key 'positions_2d' ['S1'] is a list; expected a dict {action"),
    ("cameras as a dict", "positions_2d S1/Walking is a dict; expected a list of per-camera"),
    ("no cameras", "positions_2d S1/Walking is an empty list"),
    ("complex pixels", "positions_2d S1/Walking camera 0: not an array of numbers (dtype "
                       "complex128); expected (T, 17, 2) pixels"),
    ("boolean pixels", "camera 0: not an array of numbers (dtype bool)"),
    ("wrong joints", "camera 0 has shape (40, 16, 2); expected (T, 17, 2)"),
    ("metadata a list", "key metadata is a list, not a dict"),
    ("num_joints text", "key metadata: num_joints is 'seventeen', not an integer"),
    ("image width NaN", "metadata video_metadata S1 w, h: image size nan x 1000"),
    ("--width 0", "--width / --height: image size 0.0 x 1000.0 is not two finite numbers"),
    ("2D far outside the image", "the model's 3D is NaN or infinite in 1 sequence(s), e.g. "
                                 "S1/Walking#0 frames 0-39"),
    ("not a zip", "not a readable .npz"),
    ("no positions_2d", "no key 'positions_2d'"),
    ("longer than --max-frames", "camera 0: 40 frames, more than max_frames = 30"),
    ("deflate bomb", "key 'positions_2d' is 8.5 MiB decompressed, more than max_array_mb = "
                     "1.0 MiB; refused before reading it"),
    ("pickled deflate bomb", "key 'positions_2d' is 8.0 MiB decompressed, more than "
                             "max_array_mb = 1.0 MiB"),
    ("one array referenced often", "MiB held (its arrays counted each time they are "
                                   "referenced), more than max_array_mb = 8.0 MiB"),
]


@pytest.mark.parametrize("case, says", PREDICT_INPUTS, ids=[c for c, _ in PREDICT_INPUTS])
def test_bad_predict_input_is_one_line_and_exit_2(tmp_path, capsys, tiny_weights, case, says):
    """Naming the file, the key and (for NaN) the frames; nothing is written."""
    from uplift.cli import main

    source, extra = _predict_input(case, tmp_path)
    out = tmp_path / "pred.npz"
    code = main(["predict", "--checkpoint", str(tiny_weights), "--input", str(source),
                 "--output", str(out), "--device", "cpu", *extra])
    line = assert_one_line(capsys, code, says)
    assert line.startswith(f"uplift: error: {source}: ") or case == "--width 0", line
    assert not out.exists()


def test_missing_2d_is_filled_said_and_listed(tmp_path, capsys, tiny_weights):
    """NaN / inf 2D (missed detections) is filled in, said in one warning line naming the
    frames, and listed in the output's metadata; the 3D written is finite and equals the
    prediction from the filled 2D given directly."""
    from uplift.cli import main

    source, _ = _predict_input("missing 2D filled", tmp_path)
    out = tmp_path / "pred.npz"
    args = ["--checkpoint", str(tiny_weights), "--device", "cpu"]
    assert main(["predict", *args, "--input", str(source), "--output", str(out)]) == 0
    captured = capsys.readouterr()
    warned = [line for line in captured.err.splitlines() if "warning" in line]
    assert warned == [
        f"uplift: warning: {source}: 2D NaN or infinite in 6 frames of 1 sequence(s) "
        "(S1/Walking#0 frames 3-7, 20), filled by linear interpolation in time per joint, "
        f"so their 3D is a guess: the frames are in {out}'s metadata['filled_frames'] "
        "(--missing error refuses such input)"], captured.err
    assert json.loads(captured.out)["filled_frames"] == 6
    with np.load(out, allow_pickle=True) as z:
        meta, got = z["metadata"].item(), z["positions_3d"].item()["S1"]["Walking"][0]
    assert meta["filled_frames"] == {"S1/Walking#0": [3, 4, 5, 6, 7, 20]}
    assert np.isfinite(got).all()
    filled, _ = fill_missing(_holes(_poses_2d()), "x")
    _save(tmp_path / "filled.npz", positions_2d={"S1": {"Walking": [filled]}})
    assert main(["predict", *args, "--input", str(tmp_path / "filled.npz"), "--output",
                 str(tmp_path / "direct.npz")]) == 0
    with np.load(tmp_path / "direct.npz", allow_pickle=True) as z:
        np.testing.assert_array_equal(z["positions_3d"].item()["S1"]["Walking"][0], got)


def test_fill_missing_is_the_linear_interpolation_between_finite_frames():
    """Against the obvious loop: each missing (frame, joint) is the straight line between
    the nearest finite frames before and after it, or the nearest one at an end."""
    rng = np.random.default_rng(5)
    view = rng.uniform(0, 1000, (30, 5, 2))
    holes = rng.random((30, 5)) < 0.3
    holes[:4, 1] = holes[-3:, 2] = True          # runs at both ends
    view[holes] = np.where(rng.random((holes.sum(), 2)) < 0.5, np.nan, -np.inf)
    got, frames = fill_missing(view, "x")
    for j in range(5):
        known = [t for t in range(30) if not holes[t, j]]
        for t in range(30):
            if not holes[t, j]:
                np.testing.assert_array_equal(got[t, j], view[t, j])
                continue
            before = [k for k in known if k < t]
            after = [k for k in known if k > t]
            if not before or not after:
                want = view[(after or before)[0 if after else -1], j]
            else:
                a, b = before[-1], after[0]
                want = view[a, j] + (view[b, j] - view[a, j]) * (t - a) / (b - a)
            np.testing.assert_allclose(got[t, j], want, rtol=1e-12)
    np.testing.assert_array_equal(frames, np.flatnonzero(holes.any(axis=1)))


def test_a_deflate_bomb_is_refused_in_bounded_memory(tmp_path, tiny_weights, capsys):
    """A 24 MiB array in a small file, limit 1 MiB: refused from the zip directory before
    any of it is inflated (peak traced memory far below the array)."""
    bombs = [_stream_bomb(tmp_path / "plain.npz", 24 * 2**20 // 136 // 4096 * 4096),
             _pickled_bomb(tmp_path / "pickled.npz", 24)]
    assert all(b.stat().st_size < 2**20 for b in bombs)
    for bomb in bombs:
        tracemalloc.start()
        with pytest.raises(BadInput, match="refused before reading it"):
            keypoint_file_sequences(bomb, 17, limits=ReadLimits(max_array_bytes=2**20))
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        assert peak < 4 * 2**20, (bomb.name, peak)


def _save_3d(path: Path, value) -> Path:
    np.savez(path, positions_3d=np.array(value, dtype=object))
    return path


def _h36m_3d(case: str, tmp: Path) -> tuple[Path, list[str]]:
    body = np.random.default_rng(2).normal(0, 0.3, (60, 32, 3)) + [0.0, 0.0, 1.0]
    if case == "NaN in 3D":
        body[10:12, 0] = np.nan
        return _save_3d(tmp / "d3.npz", {"S1": {"Walking": body}}), []
    if case == "actions as a list":
        return _save_3d(tmp / "d3.npz", {"S1": [body]}), []
    if case == "0 frames":
        return _save_3d(tmp / "d3.npz", {"S1": {"Walking": body[:0]}}), []
    if case == "text":
        return _save_3d(tmp / "d3.npz", {"S1": {"Walking": "sixty frames"}}), []
    if case == "complex":
        return _save_3d(tmp / "d3.npz", {"S1": {"Walking": body * (1 + 1j)}}), []
    if case == "NaN in 2D detections":
        views = [_poses_2d(62) for _ in range(4)]
        views[2][5, 3] = np.nan
        det = _save(tmp / "d2.npz", positions_2d={"S1": {"Walking": views}})
        return _save_3d(tmp / "d3.npz", {"S1": {"Walking": body}}), ["--data-2d", str(det)]
    big = np.zeros((2**22 // (32 * 3 * 8) + 1, 32, 3))
    np.savez_compressed(tmp / "d3.npz", positions_3d=np.array({"S1": {"Walking": big}},
                                                              dtype=object))
    return tmp / "d3.npz", ["--max-array-mb", "1"]


H36M_3D = [
    ("NaN in 3D", "positions_3d S1/Walking: NaN or infinite values in 2 of 60 frames (10-11)"),
    ("actions as a list", "key 'positions_3d' ['S1'] is a list"),
    ("0 frames", "positions_3d S1/Walking: 0 frames"),
    ("text", "positions_3d S1/Walking: not an array of numbers"),
    ("complex", "positions_3d S1/Walking: not an array of numbers (dtype complex128)"),
    ("NaN in 2D detections", "positions_2d S1/Walking camera 2: NaN or infinite values in 1 "
                             "of 62 frames (5)"),
    ("deflate bomb", "more than max_array_mb = 1.0 MiB; refused before reading it"),
]


@pytest.mark.parametrize("case, says", H36M_3D, ids=[c for c, _ in H36M_3D])
def test_bad_h36m_data_3d_is_one_line_and_exit_2(tmp_path, capsys, case, says):
    """``mocap-pipeline h36m --data-3d``: the same reader, the same one line."""
    from mocap_pipeline.cli import main

    source, extra = _h36m_3d(case, tmp_path)
    code = main(["h36m", "--data-3d", str(source), "--output", str(tmp_path / "c"), *extra])
    line = assert_one_line(capsys, code, says, "error: ")
    assert line.startswith(f"error: {extra[-1] if '--data-2d' in extra else source}: ")
    assert not (tmp_path / "c" / "manifest.json").exists()


# ------------------------------------------------------------------ recipe values


RECIPES = [
    ("lr=.inf", "lr: inf is not a finite number (allowed: (0, 1], learning rate per step)"),
    ("lr=.nan", "lr: nan is not a finite number (allowed: (0, 1]"),
    ("lr=-1e-4", "lr: -0.0001 is outside the allowed range (0, 1]"),
    ("lr=0", "lr: 0.0 is outside the allowed range (0, 1]"),
    ("alpha=[.nan, 0.5]", "alpha[0]: nan is not a finite number (allowed: [0, 1,000]"),
    ("alpha=[0, 0]", "alpha: [0.0, 0.0]: one of the two loss weights must be positive"),
    ("model.drop_path=.nan", "model.drop_path[0]: nan is not a finite number (allowed: [0, 1)"),
    ("model.drop_path=1.0", "model.drop_path[0]: 1.0 is outside the allowed range [0, 1)"),
    ("model.heads=0", "model.heads: 0 is outside the allowed range [1, 256]"),
    ("model.d_temp=40000", "model.d_temp: 40000 is outside the allowed range [1, 4,096]"),
    ("model.mlp_ratio=.nan", "model.mlp_ratio: nan is not a finite number"),
    ("in_strides=[]", "in_strides: [] has 0 values, at least 1 needed, each in [1, 1,000]"),
    ("in_strides=[0]", "in_strides[0]: 0 is outside the allowed range [1, 1,000]"),
    ("in_strides=[4, -4]", "in_strides[1]: -4 is outside the allowed range [1, 1,000]"),
    ("frames=100000001", "frames: 100000001 is outside the allowed range [1, 10,001]"),
    ("out_stride=0", "out_stride: 0 is outside the allowed range [1, 1,000]"),
    ("ema=1.0", "ema: 1.0 is outside the allowed range [0, 1)"),
    ("weight_decay=.inf", "weight_decay: inf is not a finite number"),
    ("epochs=0", "epochs: 0 is outside the allowed range [1, 1,000,000]"),
    ("seed=-1", "seed: -1 is outside the allowed range [0, 9,223,372,036,854,775,807]"),
    ("view_root_depth_m=[.nan, 5]", "view_root_depth_m[0]: nan is not a finite number"),
]


@pytest.mark.parametrize("override, says", RECIPES, ids=[o for o, _ in RECIPES])
def test_a_bad_recipe_value_is_one_line_naming_file_and_key(tmp_path, capsys, override, says):
    """``--set`` on a shipped recipe: refused before the corpus is read (there is none)."""
    from uplift.cli import main

    code = main(["train", "--config", "h36m_81", "--corpus", str(tmp_path / "none"), "--out",
                 str(tmp_path / "o"), "--device", "cpu", "--set", override])
    line = assert_one_line(capsys, code, says)
    assert line.startswith(f"uplift: error: {recipe_path('h36m_81')}: "), line
    assert not (tmp_path / "o").exists()


def test_bad_recipe_values_in_a_file_a_flag_and_finetune(tmp_path, capsys, tiny_weights):
    from uplift.cli import main

    recipe = tmp_path / "mine.yaml"
    recipe.write_text(yaml.safe_dump({**read_recipe(recipe_path("h36m_81")), "lr": math.nan}))
    base = ["--corpus", str(tmp_path / "none"), "--out", str(tmp_path / "o"), "--device", "cpu"]
    assert_one_line(capsys, main(["train", "--config", str(recipe), *base]),
                    f"{recipe}: lr: nan is not a finite number")
    assert_one_line(capsys, main(["train", "--config", "h36m_81", "--lr", "inf", *base]),
                    "h36m_81.yaml: lr: expected number, got 'inf'")
    assert_one_line(capsys, main(["finetune", "--checkpoint", str(tiny_weights), *base,
                                  "--set", "in_strides=[0]"]),
                    f"h36m_351_pt + {tiny_weights}: in_strides[0]: 0 is outside")


def _bad_values(hint) -> list:
    """Values no numeric key may take, for a field of type `hint`: not finite, far above
    any range, below zero; lists of such items."""
    origin = typing.get_origin(hint)
    if origin is tuple:
        args = [a for a in typing.get_args(hint) if a is not Ellipsis]
        items = _bad_values(args[0])
        if typing.get_origin(args[0]) is tuple:          # pairs (paddings)
            return [[item] for item in items]
        return [[item] * (len(args) if Ellipsis not in typing.get_args(hint) else 1)
                for item in items]
    if origin in (typing.Union, type(int | float)):
        return [v for a in typing.get_args(hint) for v in _bad_values(a)]
    if hint is int:
        return [10**20, -1]
    if hint is float:
        return [math.nan, math.inf, -math.inf, 1e300, -1e300]
    return []


def _numeric_keys() -> list[tuple[str, object]]:
    """(key, bad value) for every int / float field of TrainConfig and ModelConfig, found
    from the dataclasses themselves (a key added later is swept too)."""
    rows = []
    for cls, prefix in ((TrainConfig, ""), (ModelConfig, "model.")):
        hints = typing.get_type_hints(cls)
        for f in fields(cls):
            for value in _bad_values(hints[f.name]):
                rows.append((prefix + f.name, value))
    return rows


def test_every_numeric_recipe_key_is_checked_finite_and_in_range():
    """No numeric key takes NaN, +-inf, 1e300 or a huge or negative integer (the model's
    num_joints and tokens come from the corpus; still checked, in checkpoints)."""
    base = read_recipe(recipe_path("h36m_81"))
    rows = _numeric_keys()
    assert {k for k, _ in rows} >= {"lr", "alpha", "in_strides", "frames", "model.heads",
                                    "model.drop_path", "model.paddings", "seed"}
    for key, value in rows:
        data = json.loads(json.dumps(base))
        if key.startswith("model."):
            data.setdefault("model", {})[key[6:]] = value
        else:
            data[key] = value
        with pytest.raises(ConfigError) as error:
            config_from_mapping(data, "r.yaml")
        text = str(error.value)
        assert text.startswith(f"r.yaml: {key}") and "\n" not in text, (key, value, text)
        assert "allowed" in text or "at least" in text, (key, value, text)
