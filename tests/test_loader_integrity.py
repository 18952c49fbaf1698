"""The loader refuses shards that differ from the manifest, before any batch is built."""

from __future__ import annotations

import json
import shutil

import pytest

from mocap_pipeline.errors import ConfigError
from mocap_pipeline.files import sha256_file
from mocap_pipeline.loader import Corpus, ShardIntegrityError, WindowSpec, make_loader
from mocap_pipeline.shards import read_shard, write_shard

SPEC = WindowSpec(9, 1, (1,))


@pytest.fixture(params=["parquet", "hdf5"])
def copy(request, tmp_path):
    """A private copy of a session corpus (tests damage it)."""
    folder = request.getfixturevalue(f"{request.param}_corpus")[0]
    target = tmp_path / request.param
    shutil.copytree(folder, target)
    return target


def listed(folder):
    return json.loads((folder / "manifest.json").read_text())["shards"]


def flip_byte(path, position):
    data = bytearray(path.read_bytes())
    data[position] ^= 0xFF
    path.write_bytes(bytes(data))


def test_an_intact_corpus_loads(copy):
    batch = next(iter(make_loader(copy, spec=SPEC, batch_size=8, centre_stride=7)))
    assert batch["pose_3d"].shape == (8, 9, 17, 3)


@pytest.mark.parametrize("where", [0.3, 0.5, 0.9])
def test_a_flipped_byte_is_refused_with_the_shard_name(copy, where):
    shard = copy / listed(copy)[-1]["path"]
    flip_byte(shard, int(shard.stat().st_size * where))
    with pytest.raises(ShardIntegrityError, match=rf"{shard.name}: sha256: .*mocap-pipeline "
                                                  r"validate.*mocap-pipeline run"):
        make_loader(copy, spec=SPEC, batch_size=8)


def test_a_shard_of_another_corpus_under_a_listed_name_is_refused(copy, parquet_corpus,
                                                                  hdf5_corpus):
    """The other format's corpus has the same clips: its shard under this name is a valid
    shard of the same joint set, with other bytes."""
    other = hdf5_corpus[0] if copy.name == "parquet" else parquet_corpus[0]
    mine, theirs = listed(copy)[0], listed(other)[0]
    shutil.copyfile(other / theirs["path"], copy / mine["path"])
    with pytest.raises(ShardIntegrityError, match=rf"{mine['path']}: (size|sha256)"):
        make_loader(copy, spec=SPEC, batch_size=8)


def test_another_shard_of_the_same_size_is_refused_by_its_checksum(copy):
    """Same size, same joint set, same clip counts: only the sha256 tells it apart. The
    shard is rewritten with one clip's 3D moved by 1 mm (the bytes change, the length
    rarely does: the test retries offsets until it matches)."""
    entry = listed(copy)[0]
    path = copy / entry["path"]
    clips, meta = read_shard(path)
    size = path.stat().st_size
    for step in range(1, 200):
        clips[0].joints_3d_camera[0, 0, 0] += 1e-3 * step
        write_shard(path, clips, joint_set=meta["joint_set"], joint_names=meta["joint_names"],
                    extra=meta["extra"])
        if path.stat().st_size == size:
            break
    else:
        pytest.skip("no same-size rewrite found")
    assert sha256_file(path) != entry["sha256"]
    with pytest.raises(ShardIntegrityError, match=rf"{path.name}: sha256"):
        Corpus(copy)
    Corpus(copy, verify=False)  # without the hash the same-size swap goes through


def test_a_shard_with_another_joint_set_is_refused(copy):
    """The manifest is made to agree on size and sha256, so only the shard's metadata
    (joint names) differs from the manifest's joint set."""
    manifest = json.loads((copy / "manifest.json").read_text())
    entry = manifest["shards"][0]
    path = copy / entry["path"]
    clips, meta = read_shard(path)
    names = list(meta["joint_names"])
    names[1], names[4] = names[4], names[1]
    info = write_shard(path, clips, joint_set=meta["joint_set"], joint_names=names,
                       extra=meta["extra"])
    entry["bytes"], entry["sha256"] = info["bytes"], info["sha256"]
    (copy / "manifest.json").write_text(json.dumps(manifest))
    for verify in (True, False):
        with pytest.raises(ShardIntegrityError, match=rf"{path.name}: joint_set"):
            Corpus(copy, verify=verify)


def test_a_missing_or_truncated_shard_is_refused_even_without_verify(copy):
    first, last = (copy / s["path"] for s in (listed(copy)[0], listed(copy)[-1]))
    whole = first.read_bytes()
    first.write_bytes(whole[:-10])
    with pytest.raises(ShardIntegrityError, match=rf"{first.name}: size"):
        Corpus(copy, verify=False)
    first.write_bytes(whole)
    last.unlink()
    with pytest.raises(ShardIntegrityError, match=rf"{last.name}: open"):
        Corpus(copy, verify=False)


def test_a_shard_changed_after_opening_is_refused_when_read(copy):
    corpus = Corpus(copy, splits=None, cache_shards=1)
    path = corpus.shards[0].path
    flip_byte(path, path.stat().st_size // 2)
    with pytest.raises(ShardIntegrityError, match=rf"{path.name}: changed"):
        corpus.shard_arrays(0)


@pytest.mark.parametrize("key, value", [("root", 99), ("flip_left", [1, 2]),
                                        ("flip_right", [1, 99, 3])])
def test_manifest_joint_set_root_and_flips_are_validated(copy, key, value):
    manifest = json.loads((copy / "manifest.json").read_text())
    manifest["joint_set"][key] = value
    (copy / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(ConfigError, match="manifest.json"):
        Corpus(copy, verify=False)
