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
from ..errors import BadInput
from ..files import sha256_file
from ..regressors import JointSet
from .files import one_line
from .io import check_shard_schema, read_shard_data
from .schema import SCHEMA_VERSION
from .validate import validate_shard

#: written in a corpus folder when a run starts, removed when its manifest is written: while
#: it is there the folder holds a run in progress or an interrupted one, and the manifest
#: (if any) may describe other shards than the ones on disk
IN_PROGRESS = "run-in-progress.json"

#: what a corpus made with the synthetic stand-ins says of itself (and readers repeat)
SYNTHETIC_NOTICE = ("built with the project's SYNTHETIC body models (not SMPL): for trying "
                    "the tool and testing, never for research results")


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
    synthetic = any(i.get("synthetic_model") for i in inputs)
    labels = {"synthetic_body_models": synthetic}
    if synthetic:
        labels["notice"] = SYNTHETIC_NOTICE
    return {
        "schema_version": SCHEMA_VERSION,
        "package_version": __version__,
        "config": config,
        "config_sha256": config_sha,
        **labels,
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


def unfinished_run(folder: str | Path) -> str | None:
    """A one-line warning when `folder` holds a run in progress or an interrupted one
    (``IN_PROGRESS`` is there), else None."""
    marker = Path(folder) / IN_PROGRESS
    if not marker.is_file():
        return None
    return (f"{marker}: in_progress: a run is writing this corpus or was interrupted: the "
            "manifest may not match the shards; rerun the same `mocap-pipeline run` command "
            "to finish it")


def validate_corpus(folder: str | Path, margin_px: float | None = None, *,
                    schema_only: bool = False, progress: bool = False) -> list[str]:
    """Every problem of a corpus folder, one line ``<file>: <check>: <detail>`` each.

    Checks: no run is in progress; manifest.json parses and matches the JSON Schema; the
    corpus holds clips; every shard listed exists with the recorded size and sha256; each
    shard passes ``validate_shard`` (schema, metadata, finite values, frame counts, 2D
    inside the image margin, 3D/2D agreement); the shard's clips and frames match the
    manifest; no shard file is unlisted; every input's clips add up to its shard's clips.
    schema_only: only the manifest, the shards' sizes, schemas and metadata (no frame data
    is read: seconds for a corpus of any size). progress: a tqdm bar over the shards.
    Empty list: all checks hold.
    """
    folder = Path(folder)
    path = folder / "manifest.json"
    unfinished = unfinished_run(folder)
    if unfinished:
        return [unfinished]
    try:
        manifest = json.loads(path.read_text())
    except OSError:
        return [f"{path}: open: missing (not a corpus folder, or the run did not finish)"]
    except ValueError as exc:
        return [f"{path}: json: not valid JSON ({exc})"]
    problems = [f"{path}: schema: {e}" for e in schema_errors(manifest)]
    if problems:
        return problems
    if not manifest["shards"] or manifest["totals"]["clips"] == 0:
        problems.append(f"{path}: empty: empty corpus, no clip (every input was skipped: see "
                        "the manifest's `inputs` reasons)")
    if margin_px is None:
        margin_px = float(manifest["config"].get("placement", {}).get("margin_px", 0.0))
    listed = set()
    clips_by_input: Counter[str] = Counter()
    shards = manifest["shards"]
    if progress:
        from tqdm import tqdm

        shards = tqdm(shards, unit="shard", desc="validate")
    for shard in shards:
        p = folder / shard["path"]
        listed.add(p.name)
        if schema_only:
            problems += _check_shard_schema(p, shard, manifest)
        else:
            problems += _check_shard(p, shard, manifest, margin_px, clips_by_input)
    for p in sorted(folder.glob("shard-*")):
        if p.name not in listed:
            problems.append(f"{p}: unlisted: shard file not listed in the manifest")
    if schema_only:
        return problems
    for i in manifest["inputs"]:
        if i["status"] == "ok" and clips_by_input.get(i["relpath"], 0) != i["clips"]:
            problems.append(f"{path}: inputs: input {i['relpath']!r} lists {i['clips']} "
                            f"clips, shards hold {clips_by_input.get(i['relpath'], 0)}")
    totals = manifest["totals"]
    if totals["clips"] != sum(s["clips"] for s in manifest["shards"]):
        problems.append(f"{path}: totals: totals.clips disagrees with the shards")
    return problems


def _check_shard_schema(p: Path, shard: dict, manifest: dict) -> list[str]:
    """Size, schema, metadata and joint set of one listed shard, without its data."""
    if not p.is_file():
        return [f"{p}: open: listed in the manifest but missing"]
    problems = []
    if p.stat().st_size != shard["bytes"]:
        problems.append(f"{p}: size: {p.stat().st_size} bytes, manifest says {shard['bytes']}")
    try:
        meta = check_shard_schema(p)
    except BadInput as exc:
        return problems + [one_line(exc)]
    if meta.get("joint_set") != manifest["joint_set"]["name"]:
        problems.append(f"{p}: joint_set: joint set {meta.get('joint_set')!r}, manifest says "
                        f"{manifest['joint_set']['name']!r}")
    return problems


def _check_shard(p: Path, shard: dict, manifest: dict, margin_px: float,
                 clips_by_input: Counter) -> list[str]:
    if not p.is_file():
        return [f"{p}: open: listed in the manifest but missing"]
    problems = []
    size = p.stat().st_size
    if size != shard["bytes"]:
        problems.append(f"{p}: size: {size} bytes, manifest says {shard['bytes']}")
    if sha256_file(p) != shard["sha256"]:
        problems.append(f"{p}: sha256: differs from the manifest (file changed or corrupt)")
    found = validate_shard(p, margin_px=margin_px)
    problems += found
    if found:
        return problems
    # validate_shard has checked the frames; the counts need only two small columns
    data = read_shard_data(p, only=["relpath", "num_frames"])
    relpaths, frames = data.columns["relpath"], int(data.columns["num_frames"].sum())
    if len(relpaths) != shard["clips"] or frames != shard["frames"]:
        problems.append(f"{p}: counts: holds {len(relpaths)} clips / {frames} frames, "
                        f"manifest says {shard['clips']} / {shard['frames']}")
    if data.meta.get("joint_set") != manifest["joint_set"]["name"]:
        problems.append(f"{p}: joint_set: joint set {data.meta.get('joint_set')!r}, "
                        f"manifest says {manifest['joint_set']['name']!r}")
    clips_by_input.update(str(r) for r in relpaths)
    return problems
