"""Commands that read corpora: validate, schema, inspect, report, preview, export."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from ..files import write_bytes
from .common import EXIT_FAILED, EXIT_OK, EXIT_USAGE, is_corpus, note_synthetic, warn_unfinished


def cmd_validate(args: argparse.Namespace) -> int:
    from ..convert import load_pipeline_rig
    from ..shards import validate_corpus
    from ..shards.bounds import DEFAULT_BOUNDS, load_bounds

    if not Path(args.folder).is_dir():  # a usage error (exit 2), not a failed check
        print(f"error: {args.folder}: no such folder (give a corpus folder: the --output "
              "of mocap-pipeline run)", file=sys.stderr)
        return EXIT_USAGE
    bounds = DEFAULT_BOUNDS if args.bounds is None else load_bounds(args.bounds)
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    problems = validate_corpus(args.folder, margin_px=args.margin_px,
                               schema_only=args.schema_only, progress=progress and not args.json,
                               inputs_root=args.inputs, bounds=bounds,
                               rig_loader=load_pipeline_rig)
    what = "schema-only" if args.schema_only else "full"
    note_synthetic(args.folder)
    if args.json:
        print(json.dumps(validation_report(Path(args.folder), problems, what), indent=1))
        return EXIT_OK if not problems else EXIT_FAILED
    print(f"{args.folder}: {'OK' if not problems else f'{len(problems)} problem(s)'} "
          f"({what} check)")
    shown = problems if args.max_problems <= 0 else problems[:args.max_problems]
    for p in shown:
        print(p)
    if len(shown) < len(problems):
        print(f"... and {len(problems) - len(shown)} more (--max-problems 0 lists all)")
    return EXIT_OK if not problems else EXIT_FAILED


def validation_report(folder: Path, problems: list[str], what: str) -> dict:
    """The ``validate --json`` document: ok, the check kind, each problem as file / check /
    message (lines read ``<file>: <check>: <message>``), and the manifest's totals."""
    rows = []
    for line in problems:
        parts = line.split(": ", 2)
        file, check, message = parts if len(parts) == 3 else (parts[0], "", parts[-1])
        rows.append({"file": file, "check": check, "message": message})
    try:
        totals = json.loads((folder / "manifest.json").read_text())["totals"]
    except (OSError, ValueError, KeyError, TypeError):
        totals = None
    return {"folder": str(folder), "ok": not problems, "check": what,
            "problems": rows, "totals": totals}


def cmd_schema(args: argparse.Namespace) -> int:
    from ..shards import META_KEY, arrow_schema, manifest_schema
    from ..shards.schema import LAYOUTS

    layout = LAYOUTS[args.kind]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes(out / "manifest.schema.json",
                (json.dumps(manifest_schema(), indent=1) + "\n").encode())
    written = [out / "manifest.schema.json"]
    if args.format == "json":
        shard = {"corpus_kind": layout.kind, "schema_version": layout.schema_version,
                 "metadata_key": META_KEY, "num_joints": args.joints,
                 "clip_columns": [{"name": c.name, "dtype": c.dtype, "size": c.size,
                                   "unit": c.unit} for c in layout.columns],
                 "frame_arrays": [{"name": n, "shape": ["T", args.joints, ch], "unit": unit,
                                   "optional": n in layout.optional}
                                  for n, (ch, unit) in layout.frames.items()]}
        path = out / "shard.schema.json"
        write_bytes(path, (json.dumps(shard, indent=1) + "\n").encode())
    else:
        path = out / "shard.arrow-schema"
        schema = arrow_schema(args.joints, args.world, kind=layout.kind)
        write_bytes(path, schema.serialize().to_pybytes())
    written.append(path)
    for p in written:
        print(p)
    return EXIT_OK


def inspect_tables(folder: Path) -> dict:
    from ..report.tables import corpus_tables

    return corpus_tables(folder)


def inspect_text(folder: Path) -> str:
    t = inspect_tables(folder)
    tot = t["totals"]
    world = t["kind"] == "world"
    unit = "sequences" if world else "clips"  # a world corpus: one clip per sequence
    w = len(unit) + 1 if world else 8
    lines = [f"{folder}: {'world corpus, ' if world else ''}{t['shards']} shards, "
             f"{tot['clips']} {unit}, {tot['frames']} frames "
             f"({t['hours']:.3f} h at {t['fps']:g} Hz), joint set {t['joint_set']}, "
             f"{tot['inputs_ok']}/{tot['inputs']} inputs ok",
             *([f"no stored views: views are drawn at training time from the rig "
                f"{t['rig']['name']} ({t['rig']['cameras']} cameras)"] if world else []),
             *([f"empty corpus: no clip ({tot['inputs']} input(s), all skipped; see "
                "`skipped_by_reason` in manifest.json)"] if tot["clips"] == 0 else []),
             f"{'split':<12}{'inputs':>8}{unit:>{w}}{'frames':>10}"]
    for split, s in tot["per_split"].items():
        lines.append(f"{split:<12}{s['inputs']:>8}{s['clips']:>{w}}{s['frames']:>10}")
    lines.append(f"{'subset':<20}{'inputs':>8}{'skipped':>8}{unit:>{w}}{'frames':>10}")
    for subset, s in t["per_subset"].items():
        lines.append(f"{subset:<20}{s['inputs']:>8}{s['skipped']:>8}{s['clips']:>{w}}"
                     f"{s['frames']:>10}")
    return "\n".join(lines)


def cmd_inspect(args: argparse.Namespace) -> int:
    folder = Path(args.folder)
    if not is_corpus(folder):
        return EXIT_USAGE
    warn_unfinished(folder)
    note_synthetic(folder)
    if args.json:
        print(json.dumps(inspect_tables(folder), indent=1))
    else:
        print(inspect_text(folder))
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from ..report import collect, corpus_statistics
    from ..report.sampling import SAMPLE_FRAMES

    folder = Path(args.folder)
    if not is_corpus(folder):
        return EXIT_USAGE
    warn_unfinished(folder)
    note_synthetic(folder)
    sample_frames = SAMPLE_FRAMES if args.sample_frames is None else args.sample_frames
    if sample_frames < 1:
        print(f"error: --sample-frames {sample_frames}: keep at least 1 frame",
              file=sys.stderr)
        return EXIT_USAGE
    sample = collect(folder, sample_frames=sample_frames)
    stats = corpus_statistics(folder, sample, fresh_windows=max(0, args.fresh_windows))
    print(json.dumps(stats, indent=1))
    if not sample.num_clips:
        print(f"{folder}: empty corpus (no clips)", file=sys.stderr)
    for line in stats.get("warnings", []):
        print(f"warning: {folder}: {line}", file=sys.stderr)
    if args.plot and sample.num_clips:
        from ..report.figures import plot_report

        print(f"figure: {plot_report(folder, args.plot, sample)}")
    elif args.plot:
        print(f"--plot: empty corpus, no figure written to {args.plot}", file=sys.stderr)
    if args.out:
        from ..report.page import write_html_report

        page = write_html_report(folder, args.out, max(0, args.previews), stats=stats,
                                 sample=sample)
        print(f"report: {page}")
    return EXIT_OK


def cmd_preview(args: argparse.Namespace) -> int:
    from ..report.preview import check_output, load_clips, write_preview

    folder = Path(args.folder)
    if not is_corpus(folder):
        return EXIT_USAGE
    check_output(args.out)                  # suffix, matplotlib, ffmpeg: before any reading
    if args.frames is not None and args.frames < 1:
        print("error: --frames must be at least 1", file=sys.stderr)
        return EXIT_USAGE
    view = load_clips(folder, [args.clip])[args.clip]
    print(f"preview: {write_preview(view, args.out, args.frames)}")
    note_synthetic(folder)
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from ..export import export_corpus

    if not is_corpus(Path(args.folder)):
        return EXIT_USAGE
    for path in export_corpus(args.folder, args.format, args.output, args.split,
                              args.overwrite, args.name, args.h36m32):
        print(path)
    note_synthetic(args.folder)   # after the work: an error stays one line
    return EXIT_OK
