"""Our model against the authors' TensorFlow model: two small configurations of theirs
(41 and 71 tokens) with random weights saved as their train.py saves checkpoints, their
inputs, outputs and intermediates (tests/data/official_uplift/, see its README)."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from uplift.model import ModelConfig, UpliftUpsample, num_parameters
from uplift.weights import (
    H36M17_FROM_OFFICIAL,
    OFFICIAL_FROM_H36M17,
    WeightFileError,
    config_from_official,
    load_keras_h5,
)

# copied from the authors' code's outputs (see its README): part of the project, never skipped
FIXTURES = Path(__file__).resolve().parent / "data" / "official_uplift"
NAMES = ["uplift41_s2t2_sd8_td32", "uplift71_s2t2_sd8_td32"]
TOL = 1e-5


def _files(name: str) -> tuple[Path, Path, Path]:
    return (FIXTURES / f"{name}.weights.h5", FIXTURES / f"{name}.json",
            FIXTURES / f"{name}.io.npz")


def _ours(x_official: np.ndarray) -> torch.Tensor:
    """(B, M, 17, 2) in H36MOrder17P -> our h36m17 order."""
    return torch.from_numpy(x_official[:, :, list(H36M17_FROM_OFFICIAL)])


def _official(y_ours: torch.Tensor, joint_axis: int) -> np.ndarray:
    """Our h36m17 joints back to H36MOrder17P."""
    return np.take(y_ours.detach().numpy(), list(OFFICIAL_FROM_H36M17), axis=joint_axis)


def _max_diff(a: np.ndarray, b: np.ndarray) -> float:
    assert a.shape == b.shape
    return float(np.abs(a - b).max())


@pytest.fixture(scope="module", params=NAMES)
def case(request):
    weights, config, io = _files(request.param)
    model = load_keras_h5(weights, config)
    return request.param, model, dict(np.load(io))


def test_outputs_equal_the_authors_model(case):
    name, model, io = case
    assert not model.training
    with torch.no_grad():
        sequence, centre = model(_ours(io["keypoints2d"]), torch.from_numpy(io["stride_mask"]))
    assert _max_diff(_official(sequence, 2), io["full_output"]) < TOL, name
    assert _max_diff(_official(centre, 1), io["central_output"]) < TOL, name
    # non-key-frames are replaced by the upsampling token: unzeroed inputs change nothing
    with torch.no_grad():
        again = model(_ours(io["keypoints2d_unmasked"]), torch.from_numpy(io["stride_mask"]))
    assert torch.equal(again[0], sequence) and torch.equal(again[1], centre)


def test_intermediates_equal_the_authors_model(case):
    """After spatial_to_temporal_fc, after the temporal blocks, the attention weights of
    temporal block 1 (deferred upsampling-token attention) and after each strided block."""
    name, model, io = case
    x, mask = _ours(io["keypoints2d"]), torch.from_numpy(io["stride_mask"])
    with torch.no_grad():
        tokens = model.pose_tokens(x)
        first = model.temporal[0]
        attn = first.attn.weights(first.norm1(model.temporal_input(tokens, mask)), mask)
        y = model.temporal_features(x, mask)
        strided = []
        for blk in model.strided:
            strided.append(blk(strided[-1] if strided else y))
    assert _max_diff(tokens.numpy(), io["inter_after_spatial_to_temporal_fc"]) < TOL, name
    assert _max_diff(attn.numpy(), io["inter_attention_temporal_block_1"]) < TOL, name
    assert _max_diff(y.numpy(), io["inter_after_temporal_blocks"]) < TOL, name
    for i, z in enumerate(strided, 1):
        assert _max_diff(z.numpy(), io[f"inter_after_strided_temporal_block_{i}"]) < TOL, i
    # keys at non-key-frames get no weight in block 1: (B, key, head, query) at those keys
    to_masked_keys = attn.numpy().transpose(0, 3, 1, 2)[~io["stride_mask"]]
    assert to_masked_keys.size and float(to_masked_keys.max()) == 0.0


def test_their_joint_order_without_permutation(case):
    """to_h36m17=False keeps their order; both loads describe the same function."""
    name, _, io = case
    weights, config, _ = _files(name)
    model = load_keras_h5(weights, config, to_h36m17=False)
    with torch.no_grad():
        sequence, centre = model(torch.from_numpy(io["keypoints2d"]),
                                 torch.from_numpy(io["stride_mask"]))
    assert _max_diff(sequence.numpy(), io["full_output"]) < TOL
    assert _max_diff(centre.numpy(), io["central_output"]) < TOL


@pytest.mark.parametrize("name,expected", [(NAMES[0], 67_238), (NAMES[1], 69_542)])
def test_parameter_count_of_the_fixture_configurations(name, expected):
    cfg = config_from_official(_files(name)[1])
    assert num_parameters(UpliftUpsample(cfg)) == expected
    assert json.loads(_files(name)[1].read_text())["_fixture"]["num_params"] == expected


@pytest.mark.parametrize("tokens,strides,paddings,expected", [
    (41, [4, 4, 3], [[1, 1], [0, 0], [0, 0]], 10_377_254),
    (71, [3, 10, 3], [[0, 0], [0, 0], [0, 0]], 10_404_902)])
def test_parameter_count_of_the_published_configs(tokens, strides, paddings, expected):
    """The model keys of config/h36m_81.json and config/h36m_351.json."""
    official = {"SEQUENCE_LENGTH": tokens, "STRIDES": strides, "PADDINGS": paddings,
                "SPATIAL_EMBED_DIM": 32, "TEMPORAL_EMBED_DIM": 384, "NUM_HEADS": 8,
                "MASK_STRIDE": [4, 10, 20], "FIRST_STRIDED_TOKEN_ATTENTION_LAYER": 1}
    cfg = config_from_official(official)
    assert replace(cfg, strides=(), paddings=()) == ModelConfig(tokens=tokens)
    assert cfg.schedule() == ModelConfig(tokens=tokens).schedule()
    assert num_parameters(UpliftUpsample(cfg)) == expected


def test_a_file_of_another_configuration_is_refused():
    weights41, config41, _ = _files(NAMES[0])
    with pytest.raises(WeightFileError, match=r"'temporal_pe'.*shape \(41, 32\).*\(71, 32\)"):
        load_keras_h5(weights41, _files(NAMES[1])[1])
    deeper = config_from_official(config41)
    deeper.temporal_blocks = 3
    with pytest.raises(WeightFileError, match="missing in the file: \\['temporal_block_3'\\]"):
        load_keras_h5(weights41, deeper)
    wider = config_from_official(config41)
    wider.d_joint = 16
    with pytest.raises(WeightFileError, match="'keypoint_embedding'"):
        load_keras_h5(weights41, wider)


def test_a_missing_or_extra_weight_is_named(tmp_path):
    weights, config, _ = _files(NAMES[0])
    layer = "temporal_block_2"
    cut = tmp_path / "cut.h5"
    shutil.copy(weights, cut)
    with h5py.File(cut, "r+") as f:
        names = list(f[layer].attrs["weight_names"])
        f[layer].attrs["weight_names"] = names[:-1]  # drop the last MLP bias
    with pytest.raises(WeightFileError, match=f"layer '{layer}' stores 15 weights"):
        load_keras_h5(cut, config)
    extra = tmp_path / "extra.h5"
    shutil.copy(weights, extra)
    with h5py.File(extra, "r+") as f:
        text = h5py.string_dtype()
        f.create_group("refine").attrs["weight_names"] = np.array(["refine/kernel:0"], text)
        f.attrs["layer_names"] = np.array(list(f.attrs["layer_names"]) + ["refine"], text)
    with pytest.raises(WeightFileError, match=r"not in the model: \['refine'\]"):
        load_keras_h5(extra, config)
    swapped = tmp_path / "swapped.h5"
    shutil.copy(weights, swapped)
    with h5py.File(swapped, "r+") as f:
        names = list(f[layer].attrs["weight_names"])
        names[0], names[1] = names[1], names[0]  # beta where gamma belongs
        f[layer].attrs["weight_names"] = names
    with pytest.raises(WeightFileError, match="is a 'beta', the model expects a 'gamma'"):
        load_keras_h5(swapped, config)


def test_unsupported_official_settings_are_refused():
    base = {"MASK_STRIDE": [5, 10, 20], "SEQUENCE_LENGTH": 71, "STRIDES": [3, 10, 3],
            "PADDINGS": [[0, 0]] * 3, "TEMPORAL_EMBED_DIM": 384}
    assert config_from_official(base).tokens == 71
    for key, value in (("USE_REFINE", True), ("OUTPUT_BN", True), ("DROP_RATE", 0.1),
                       ("TOKEN_MASK_RATE", 0.2), ("MASK_STRIDE", None)):
        with pytest.raises(ValueError, match=key):
            config_from_official({**base, key: value})


#: the authors' H36MOrder17P joint names (common/dataset/keypoint_order.py), in its order
THEIR_NAMES = ["r_ankle", "r_knee", "r_hip", "l_hip", "l_knee", "l_ankle", "pelvis", "neck",
               "torso", "head", "head_top", "r_wrist", "r_elbow", "r_shoulder", "l_shoulder",
               "l_elbow", "l_wrist"]
#: our h36m17 joint names (regressors/joint_sets/h36m17.yaml), in its order
OUR_NAMES = ["pelvis", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee",
             "left_ankle", "spine", "thorax", "neck_nose", "head", "left_shoulder",
             "left_elbow", "left_wrist", "right_shoulder", "right_elbow", "right_wrist"]
#: the same body point in our names, for each of theirs: their "neck" is the Human3.6M
#: thorax, "torso" the spine, "head" the neck/nose point and "head_top" the head
OURS_FOR_THEIRS = ["right_ankle", "right_knee", "right_hip", "left_hip", "left_knee",
                   "left_ankle", "pelvis", "thorax", "spine", "neck_nose", "head",
                   "right_wrist", "right_elbow", "right_shoulder", "left_shoulder",
                   "left_elbow", "left_wrist"]
#: and in their names, for each of ours
THEIRS_FOR_OURS = ["pelvis", "r_hip", "r_knee", "r_ankle", "l_hip", "l_knee", "l_ankle",
                   "torso", "neck", "head", "head_top", "l_shoulder", "l_elbow", "l_wrist",
                   "r_shoulder", "r_elbow", "r_wrist"]


def test_joint_permutations_follow_the_joints_names():
    """OFFICIAL_FROM_H36M17 and H36M17_FROM_OFFICIAL, checked by name in both orders (not by
    converting with the permutation itself, which a swap would survive)."""
    from mocap_pipeline.regressors import load_joint_set

    assert list(load_joint_set("h36m17").names) == OUR_NAMES
    assert [OUR_NAMES[j] for j in OFFICIAL_FROM_H36M17] == OURS_FOR_THEIRS
    assert [THEIR_NAMES[i] for i in H36M17_FROM_OFFICIAL] == THEIRS_FOR_OURS
    # the authors' flip order (AUGM_FLIP_KEYPOINT_ORDER) swaps r_ and l_ names
    their_flip = [5, 4, 3, 2, 1, 0, 6, 7, 8, 9, 10, 16, 15, 14, 13, 12, 11]
    mirrored = ["r_" + n[2:] if n.startswith("l_") else "l_" + n[2:] if n.startswith("r_")
                else n for n in THEIR_NAMES]
    assert [THEIR_NAMES[i] for i in their_flip] == mirrored


# ------------------------------------------------------------- hostile weight files

KERNEL = "spatial_block_1/spatial_block_1/mha/dense/kernel:0"


def _damaged(tmp_path: Path, how) -> Path:
    """A copy of the 41-frame fixture with `how(h5py.File, dataset_path)` applied to the
    first attention kernel."""
    path = tmp_path / "w.h5"
    shutil.copy(_files(NAMES[0])[0], path)
    with h5py.File(path, "r+") as f:
        how(f, KERNEL)
    return path


def _nan(f, name):
    f[name][0, 0] = np.nan


def _text(f, name):
    shape = f[name].shape
    del f[name]
    f.create_dataset(name, data=np.full(shape, b"x", dtype="S1"))


def _missing(f, name):
    del f[name]


def _external_link(f, name):
    other = Path(f.filename).with_name("other.h5")
    with h5py.File(other, "w") as o:
        o.create_dataset("k", data=f[name][()])
    del f[name]
    f[name] = h5py.ExternalLink(str(other), "k")


def _soft_link(f, name):
    f.create_dataset("elsewhere", data=f[name][()])
    del f[name]
    f[name] = h5py.SoftLink("/elsewhere")


def _virtual(f, name):
    shape, dtype = f[name].shape, f[name].dtype
    layout = h5py.VirtualLayout(shape=shape, dtype=dtype)
    layout[...] = h5py.VirtualSource(str(Path(f.filename).with_name("absent.h5")), "k",
                                     shape=shape)
    del f[name]
    f.create_virtual_dataset(name, layout, fillvalue=0)


def _external_raw(f, name):
    shape, dtype = f[name].shape, f[name].dtype
    outside = Path(f.filename).with_name("any_file_on_the_machine.bin")
    outside.write_bytes(b"\x00" * (int(np.prod(shape)) * dtype.itemsize))
    del f[name]
    f.create_dataset(name, shape=shape, dtype=dtype,
                     external=[(str(outside), 0, h5py.h5f.UNLIMITED)])


@pytest.mark.parametrize("how, says", [
    (_nan, "1 NaN or infinite values"), (_text, "not floating-point weights"),
    (_missing, "is missing"), (_external_link, "is a ExternalLink to elsewhere"),
    (_soft_link, "is a SoftLink to elsewhere"), (_virtual, "(a virtual dataset)"),
    (_external_raw, "(external raw storage)")],
    ids=["nan", "text", "missing", "external-link", "soft-link", "virtual", "external-raw"])
def test_a_damaged_or_pointing_weight_file_is_one_line_naming_file_and_dataset(tmp_path, how,
                                                                                 says):
    """Bad values and weights that live outside the file are refused, never loaded (NaN
    weights would give NaN poses; links and external storage read other files)."""
    path = _damaged(tmp_path, how)
    with pytest.raises(WeightFileError) as caught:
        load_keras_h5(path, _files(NAMES[0])[1])
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and says in message and "\n" not in message
    assert "spatial_block_1" in message


@pytest.mark.parametrize("content", [b"not an hdf5 file\n", "half"], ids=["text", "truncated"])
def test_a_file_that_is_not_hdf5_or_is_cut_short_is_a_weight_file_error(tmp_path, content):
    whole = _files(NAMES[0])[0].read_bytes()
    path = tmp_path / "w.h5"
    path.write_bytes(whole[:len(whole) // 2] if content == "half" else content)
    with pytest.raises(WeightFileError, match=r"not a readable HDF5 file") as caught:
        load_keras_h5(path, _files(NAMES[0])[1])
    assert str(caught.value).startswith(f"{path}: ")
    from mocap_pipeline.errors import ConfigError

    assert isinstance(caught.value, ConfigError)   # a user error: the CLIs say it in a line
