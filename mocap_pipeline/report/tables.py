"""The tables of a corpus from its ``manifest.json`` alone (no shard is read): totals,
per split, per subset, and the reasons of skipped inputs.

``mocap-pipeline inspect`` prints these tables; ``mocap-pipeline report --out`` shows them
on its page, so both show the same numbers.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

from ..kinds import WORLD, manifest_kind


def read_manifest(folder: str | Path) -> dict[str, Any]:
    """The parsed ``manifest.json`` of a corpus folder."""
    return json.loads((Path(folder) / "manifest.json").read_text())


def corpus_tables(folder: str | Path, manifest: dict[str, Any] | None = None) -> dict:
    """Totals and per-split / per-subset counts of a corpus (JSON-friendly).

    Keys: kind (the corpus kind: views or world), totals (the manifest's, incl. per_split
    {split: {inputs, clips, frames}}), per_subset {subset: {inputs, skipped, clips,
    frames}} (subset: first folder of an input's relpath, sorted), joint_set (name), fps
    (Hz), hours, shards (count); a world corpus (one clip per sequence, no views) also
    rig: {spec, name, cameras} of its manifest's ``world`` block.
    manifest: the already parsed manifest, to avoid reading it again.
    """
    m = read_manifest(folder) if manifest is None else manifest
    per_subset: dict[str, dict[str, int]] = defaultdict(
        lambda: {"inputs": 0, "skipped": 0, "clips": 0, "frames": 0})
    for i in m["inputs"]:
        s = per_subset[i["relpath"].split("/")[0]]
        s["inputs"] += 1
        s["skipped"] += i["status"] != "ok"
        s["clips"] += i["clips"]
        s["frames"] += i["frames"]
    kind = manifest_kind(m)
    return {"kind": kind, "totals": m["totals"], "per_subset": dict(sorted(per_subset.items())),
            "joint_set": m["joint_set"]["name"],
            "fps": m["config"]["fps"], "hours": corpus_hours(m), "shards": len(m["shards"]),
            **({"rig": m["world"]["rig"]} if kind == WORLD else {})}


def corpus_hours(manifest: dict[str, Any]) -> float:
    """Hours of motion in a corpus's clips (every view counted; a world corpus: the motion
    itself, once), each input's frames at the rate it was stored at
    (``config.fps_by_relpath`` where a corpus mixes rates)."""
    cfg = manifest["config"]
    rates = cfg.get("fps_by_relpath") or {}
    return sum(i["frames"] / rates.get(i["relpath"], cfg["fps"]) for i in manifest["inputs"]
               ) / 3600


def skip_reasons(manifest: dict[str, Any]) -> list[dict[str, Any]]:
    """The inputs that gave no clips, grouped by (status, reason), most frequent first.

    Each entry: status (e.g. "skipped"), reason (the manifest's one line), count, relpaths
    (sorted input paths relative to the archive root).
    """
    groups: dict[tuple[str, str], list[str]] = defaultdict(list)
    for i in manifest["inputs"]:
        if i["status"] != "ok":
            groups[(i["status"], i["reason"] or "(no reason recorded)")].append(i["relpath"])
    ranked = sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    return [{"status": status, "reason": reason, "count": len(paths),
             "relpaths": sorted(paths)} for (status, reason), paths in ranked]
