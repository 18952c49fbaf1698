"""Commands that make corpora: run, demo, h36m, 3dhp-test, 3dhp-train, init-config."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..files import write_bytes
from ..options import RunOptions
from .common import EXIT_FAILED, EXIT_OK, make_output, note_synthetic, read_limits
from .reading import inspect_text


def cmd_run(args: argparse.Namespace) -> int:
    from ..config import load_config

    cfg = load_config(args.config, input=args.input, output=args.output,
                      body_models=args.body_models, format=args.format,
                      regressor=args.regressor)
    return _run_and_report(cfg, RunOptions(
        workers=args.workers, backend=args.backend, scheduler=args.scheduler,
        force=args.force, progress=args.progress, strict=args.strict,
        connect_timeout_s=args.connect_timeout, overwrite=args.overwrite,
        no_worker_timeout_s=args.no_worker_timeout))


def _run_and_report(cfg, options: RunOptions) -> int:
    """Run `cfg`, print the summary; the exit code (a failed run, or --strict skips: 1)."""
    from ..runner import run, summary_table

    result = run(cfg, options)
    print(summary_table(result))
    print(f"manifest: {result.manifest_path}")
    note_synthetic(Path(result.manifest_path).parent)
    failure = result.failure(cfg.max_skipped_fraction)
    if failure:
        print(f"error: {failure}", file=sys.stderr)
        return EXIT_FAILED
    if options.strict and result.skipped:
        print(f"--strict: {result.skipped} input(s) skipped", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from ..convert import load_pipeline_rig
    from ..shards import validate_corpus
    from ..synthetic import write_all, write_demo_archive, write_long_archive

    out = Path(args.output)
    make_output(out)
    models = write_all(out / "models")
    print(f"synthetic body models (NOT SMPL, for demos and tests): {out / 'models'} "
          f"({len(models)} files)")
    if args.long:
        write_long_archive(out / "amass_long")
        print(f"synthetic long-locomotion archive: {out / 'amass_long'} (8 sequences of 20 "
              "to 60 s: straight walks and runs, circles, walks with turns and stops)")
    else:
        write_demo_archive(out / "amass")
        print(f"synthetic AMASS-format archive: {out / 'amass'} (it holds 3 deliberately "
              "broken files, a truncated zip and two shape-only files, to show how skips "
              "are reported)")
    fmt = args.format or "parquet"
    cfg = _demo_config(out, fmt, args.long, args.world)
    # the demo's corpus folder is its own: another --format simply replaces it
    options = RunOptions(workers=args.workers, force=args.force, overwrite=True)
    code = _run_and_report(cfg, options)
    problems = validate_corpus(cfg.output, rig_loader=load_pipeline_rig)
    for p in problems:
        print(p)
    print(f"validate {cfg.output}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
    print(inspect_text(Path(cfg.output)))
    if args.long and args.world and not problems:
        print(_padding_comparison(out, fmt, Path(cfg.output), options))
    elif args.long and not problems:
        print(_padding_text(Path(cfg.output)))
    h36m_failed = False
    if args.h36m and not problems:
        from .h36m_demo import h36m_demo

        h36m_failed = _report_target(*h36m_demo(out, fmt, options)) != EXIT_OK
    print("for real AMASS (the note above: these are synthetic), use the real SMPL-H / "
          "SMPL-X downloads, e.g. "
          "`mocap-pipeline run pipelines/amass_h36m.yaml --input AMASS_ROOT --body-models "
          "MODELS_DIR --regressor J_regressor_h36m.npy --output DIR` (README: Real data)")
    return code if not problems and not h36m_failed else EXIT_FAILED


def _demo_config(out: Path, fmt: str, long: bool, world: bool, method: str = "view"):
    """The demo's config (written as a YAML beside the data, then loaded)."""
    from ..config import load_config

    stem = "demo" + "_long" * long + "_world" * world + f"_{method}" * (method != "view")
    path = out / f"{stem}.yaml"
    write_bytes(path, demo_config_text(fmt, long, world, method).encode())
    return load_config(path)


def demo_config_text(fmt: str, long: bool = False, world: bool = False,
                     method: str = "view") -> str:
    """The demo's pipeline YAML; paths are relative to the file's folder. long: the long
    archive (``amass_long``) into ``corpus_long``, placed by the ``method`` rule (``view``;
    ``region`` into ``corpus_long_region``). world: a world corpus (``store: world``) into
    ``corpus_world`` / ``corpus_long_world``."""
    from ..config import DATA_DIR

    text = (DATA_DIR / "demo.yaml").read_text().replace("format: parquet", f"format: {fmt}")
    folder = "corpus" + "_long" * long + "_world" * world + f"_{method}" * (method != "view")
    text = text.replace("output: corpus\n", f"output: {folder}\n")
    if long:
        text = (text.replace("input: amass\n", "input: amass_long\n")
                .replace("placement:\n", f"placement:\n  method: {method}\n"))
    if world:
        text += "store: world\n"
    return text


def _padding_comparison(out: Path, fmt: str, world: Path, options: RunOptions) -> str:
    """The edge padding of N = 81 and 351 windows on the long archive: the world corpus
    (whole sequences: its padding is what their ends force) against view corpora of the
    same archive by the ``view`` and ``region`` rules (made, or resumed, here)."""
    from ..report import corpus_statistics
    from ..runner import run

    rows = [("world corpus", corpus_statistics(world))]
    for method in ("view", "region"):
        cfg = _demo_config(out, fmt, True, False, method)
        print(f"making the view corpus of the same archive, placement.method {method}: "
              f"{cfg.output}")
        run(cfg, options)
        rows.append((f"views, {method} rule", corpus_statistics(cfg.output)))
    lines = ["edge padding of training windows on the long archive (share of window frames; "
             "cuts: inside the sequence, beyond a clip cut; ends: beyond the sequence's own "
             "ends)"]
    for name, stats in rows:
        pad = stats["window_padding"]
        lines.append(f"  {name:<20}" + "  ".join(
            f"N = {n}: cuts {100 * p['clip_cuts']:4.1f} %, ends {100 * p['sequence_ends']:4.1f} %"
            for n, p in pad.items()))
    return "\n".join(lines)


def _padding_text(folder: Path) -> str:
    """The report's edge-padding and root-depth figures, as lines."""
    from ..report import corpus_statistics

    stats = corpus_statistics(folder)
    lines = [f"windows of N = {n}: {100 * p['clip_cuts']:.1f} % of window frames are padding "
             f"at clip cuts, {100 * p['sequence_ends']:.1f} % beyond the sequences' ends"
             for n, p in stats["window_padding"].items()]
    for name, d in stats["root_depth_vs_rig"].items():
        if "range_m" in d:
            what = "the rig's own range" if name == "rig" else "the configured range"
            lines.append(f"root depths: {100 * d['inside']:.1f} % inside {what} "
                         f"{d['range_m'][0]:.1f}-{d['range_m'][1]:.1f} m")
    return "\n".join(lines)


def cmd_h36m(args: argparse.Namespace) -> int:
    from ..targets import write_h36m_corpus

    make_output(args.output)
    return _report_target(write_h36m_corpus(args.data_3d, args.output, args.data_2d,
                                            args.format, limits=read_limits(args)),
                          args.output)


def cmd_3dhp(args: argparse.Namespace) -> int:
    from ..targets import write_3dhp_test_corpus

    make_output(args.output)
    return _report_target(write_3dhp_test_corpus(args.root, args.output, args.format,
                                                 args.annot3), args.output)


def cmd_3dhp_train(args: argparse.Namespace) -> int:
    from ..sources.mpi_inf_3dhp import parse_cameras
    from ..targets import write_3dhp_train_corpus

    m = write_3dhp_train_corpus(args.root, args.output, args.format,
                                parse_cameras(args.cameras), args.annot3, args.fps)
    code = _report_target(m, args.output)
    if not m["totals"]["clips"]:
        print(f"error: {args.root}: no sequence gave a clip (reasons above)", file=sys.stderr)
        return EXIT_FAILED
    return code


def _report_target(m: dict, output: str | Path) -> int:
    from ..convert import load_pipeline_rig
    from ..shards import validate_corpus

    for i in m["inputs"]:
        if i["status"] != "ok":
            print(f"skipped {i['relpath']}: {i['reason']}", file=sys.stderr)
    t = m["totals"]
    splits = ", ".join(f"{k} {v['clips']} clips" for k, v in t["per_split"].items())
    print(f"{output}: {len(m['shards'])} shards, {t['clips']} clips, {t['frames']} frames "
          f"({splits})")
    problems = validate_corpus(output, rig_loader=load_pipeline_rig)
    for p in problems:
        print(p)
    return EXIT_OK if not problems else EXIT_FAILED


def cmd_init_config(args: argparse.Namespace) -> int:
    from ..shipped_configs import init_config

    path = init_config(args.name, args.output, args.overwrite)
    print(f"{path}: written; edit it, then `mocap-pipeline run {path}`")
    return EXIT_OK
