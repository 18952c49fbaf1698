"""The corpus manifest (``manifest.json``), its JSON Schema, and corpus-level validation.

The manifest records the schema and package versions, the resolved config and its
sha256, the joint set, every input file (relative path, size, sha256, status and reason,
clips and frames produced), every shard (path, format, clips, frames, bytes, sha256) and
totals per split. It holds no time stamps: reruns of the same config on the same bytes
give the same manifest.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from importlib import resources
from pathlib import Path
from typing import Any

import jsonschema

from .. import __version__
from ..config import PipelineConfig
from ..files import sha256_file
from ..regressors import JointSet
from .io import read_shard_data
from .schema import SCHEMA_VERSION
from .validate import validate_shard


def build_manifest(cfg: PipelineConfig | dict, parts: list[dict], joint_set: JointSet) -> dict:
    """The manifest from part-manifests in task order; `cfg` a PipelineConfig or, for
    corpora made by other converters (target datasets), a plain dict of settings."""
    if isinstance(cfg, dict):
        config = cfg
        config_sha = hashlib.sha256(json.dumps(cfg, sort_keys=True).encode()).hexdigest()
    else:
        config, config_sha = cfg.resolved(), cfg.sha256()
    inputs = [i for p in parts for i in p["inputs"]]
    shards = [p["shard"] for p in parts if p["shard"]]
    per_split: dict[str, dict[str, int]] = {}
    for i in inputs:
        if i["status"] == "ok":
            s = per_split.setdefault(i["split"] or "train", {"inputs": 0, "clips": 0,
                                                             "frames": 0})
            s["inputs"] += 1
            s["clips"] += i["clips"]
            s["frames"] += i["frames"]
    ok = sum(1 for i in inputs if i["status"] == "ok")
    return {
        "schema_version": SCHEMA_VERSION,
        "package_version": __version__,
        "config": config,
        "config_sha256": config_sha,
        "joint_set": {"name": joint_set.name, "names": list(joint_set.names),
                      "parents": list(joint_set.parents), "root": joint_set.root,
                      "flip_left": list(joint_set.flip_left),
                      "flip_right": list(joint_set.flip_right)},
        "inputs": inputs,
        "shards": shards,
        "totals": {
            "inputs": len(inputs), "inputs_ok": ok, "inputs_skipped": len(inputs) - ok,
            "skipped_by_reason": dict(sorted(Counter(
                i["reason"] for i in inputs if i["status"] != "ok").items())),
            "clips": sum(s["clips"] for s in shards),
            "frames": sum(s["frames"] for s in shards),
            "source_frames": sum(i["source_frames"] for i in inputs),
            "bytes": sum(s["bytes"] for s in shards),
            "per_split": dict(sorted(per_split.items())),
        },
    }


def manifest_schema() -> dict:
    """The JSON Schema (draft 2020-12) of manifest.json shipped with the package."""
    text = resources.files("mocap_pipeline").joinpath("data/manifest.schema.json").read_text()
    return json.loads(text)


def schema_errors(manifest: Any) -> list[str]:
    """Problems of a parsed manifest against the shipped JSON Schema, one line each
    (``$.path.to.key: message``), by the ``jsonschema`` package."""
    validator = jsonschema.Draft202012Validator(manifest_schema())
    errors = sorted(validator.iter_errors(manifest), key=lambda e: list(map(str, e.path)))
    return [f"${''.join(f'[{p}]' if isinstance(p, int) else f'.{p}' for p in e.path)}: "
            f"{e.message}" for e in errors]


# ------------------------------------------------- corpus validation


def validate_corpus(folder: str | Path, margin_px: float | None = None) -> list[str]:
    """Every problem of a corpus folder, one line each naming the file and the check.

    Checks: manifest.json parses and matches the JSON Schema; every shard listed exists
    with the recorded size and sha256; each shard passes ``validate_shard`` (schema,
    metadata, finite values, frame counts, 2D inside the image margin, 3D/2D agreement);
    the shard's clips and frames match the manifest; no shard file is unlisted; every
    input's clips add up to its shard's clips. Empty list: all checks hold.
    """
    folder = Path(folder)
    path = folder / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except OSError:
        return [f"{path}: missing (not a corpus folder, or the run did not finish)"]
    except ValueError as exc:
        return [f"{path}: not valid JSON ({exc})"]
    problems = [f"{path}: schema: {e}" for e in schema_errors(manifest)]
    if problems:
        return problems
    if margin_px is None:
        margin_px = float(manifest["config"].get("placement", {}).get("margin_px", 0.0))
    listed = set()
    clips_by_input: Counter[str] = Counter()
    for shard in manifest["shards"]:
        p = folder / shard["path"]
        listed.add(p.name)
        problems += _check_shard(p, shard, manifest, margin_px, clips_by_input)
    for p in sorted(folder.glob("shard-*")):
        if p.name not in listed:
            problems.append(f"{p}: shard file not listed in the manifest")
    for i in manifest["inputs"]:
        if i["status"] == "ok" and clips_by_input.get(i["relpath"], 0) != i["clips"]:
            problems.append(f"{path}: input {i['relpath']!r} lists {i['clips']} clips, shards "
                            f"hold {clips_by_input.get(i['relpath'], 0)}")
    totals = manifest["totals"]
    if totals["clips"] != sum(s["clips"] for s in manifest["shards"]):
        problems.append(f"{path}: totals.clips disagrees with the shards")
    return problems


def _check_shard(p: Path, shard: dict, manifest: dict, margin_px: float,
                 clips_by_input: Counter) -> list[str]:
    if not p.is_file():
        return [f"{p}: listed in the manifest but missing"]
    problems = []
    size = p.stat().st_size
    if size != shard["bytes"]:
        problems.append(f"{p}: size {size} bytes, manifest says {shard['bytes']}")
    if sha256_file(p) != shard["sha256"]:
        problems.append(f"{p}: sha256 differs from the manifest (file changed or corrupt)")
    found = validate_shard(p, margin_px=margin_px)
    problems += found
    if found:
        return problems
    # validate_shard has checked the frames; the counts need only two small columns
    data = read_shard_data(p, only=["relpath", "num_frames"])
    relpaths, frames = data.columns["relpath"], int(data.columns["num_frames"].sum())
    if len(relpaths) != shard["clips"] or frames != shard["frames"]:
        problems.append(f"{p}: holds {len(relpaths)} clips / {frames} frames, manifest says "
                        f"{shard['clips']} / {shard['frames']}")
    if data.meta.get("joint_set") != manifest["joint_set"]["name"]:
        problems.append(f"{p}: joint set {data.meta.get('joint_set')!r}, manifest says "
                        f"{manifest['joint_set']['name']!r}")
    clips_by_input.update(str(r) for r in relpaths)
    return problems
