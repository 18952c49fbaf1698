"""The ``mocap-pipeline`` command line.

Exit codes: 0 success; 1 a failed check, (with ``--strict``) a skipped input, or a run
the environment stopped (a killed worker process, a full disk: rerun to resume); 2 a
usage or config error. Every error is one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
from pathlib import Path

from .errors import PipelineError, RunFailure
from .files import write_bytes
from .options import RunOptions

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mocap-pipeline", description=(
        "Convert AMASS SMPL-family motion capture into sharded 2D-3D pose corpora."))
    sub = ap.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a pipeline YAML over an AMASS archive")
    run.add_argument("config", help="pipeline YAML (see pipelines/, or `init-config`)")
    _run_options(run)

    demo = sub.add_parser("demo", help="generate synthetic models + archive, run, validate")
    demo.add_argument("--output", default="demo_out", help="folder for everything (created)")
    demo.add_argument("--workers", type=int, default=1, help="joblib worker processes")
    demo.add_argument("--format", choices=["parquet", "hdf5"], default=None,
                      help="shard format (default parquet)")
    demo.add_argument("--force", action="store_true",
                      help="redo every task of the demo corpus (no resume)")
    demo.add_argument("--long", action="store_true",
                      help="the long-locomotion archive instead (8 walks, runs, circles and "
                      "wanders of 20-60 s) with view placement, and its padding figures")

    val = sub.add_parser("validate", help="check a corpus folder: schema, checksums, values")
    val.add_argument("folder")
    val.add_argument("--margin-px", type=float, default=None,
                     help="2D margin to enforce (default: the one the corpus was made with)")
    val.add_argument("--schema-only", action="store_true",
                     help="only the manifest and each shard's size, schema and metadata (no "
                     "frame data is read: seconds on a corpus of any size)")
    val.add_argument("--json", action="store_true",
                     help="print a machine-readable report (problems with file, check and "
                     "message; totals)")
    val.add_argument("--max-problems", type=int, default=20,
                     help="problems to list (0: all); the summary line always comes first")
    val.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                     help="tqdm bar over the shards (default: when stderr is a terminal)")
    val.add_argument("--inputs", metavar="ROOT",
                     help="also re-hash every ok input under the archive ROOT it was made "
                     "from (sizes and sha256 against the manifest)")

    sch = sub.add_parser("schema", help="write the shard schema and the manifest JSON Schema "
                         "as files a consumer can pin")
    sch.add_argument("--format", choices=["json", "arrow"], default="json",
                     help="json: both as JSON Schema / column tables; arrow: the Parquet "
                     "shards' Arrow schema (IPC) plus the manifest JSON Schema")
    sch.add_argument("--out", default=".", help="folder to write into (created)")
    sch.add_argument("--joints", type=int, default=17, help="joints J of the joint set")
    sch.add_argument("--world", action="store_true",
                     help="with the optional joints_3d_world column (keep_world: true)")

    ins = sub.add_parser("inspect", help="totals, per-split and per-subset table of a corpus")
    ins.add_argument("folder")
    ins.add_argument("--json", action="store_true", help="print the tables as JSON")

    rep = sub.add_parser("report", help="statistics (JSON), and with --plot a figure, with "
                         "--out an HTML page, of a corpus")
    rep.add_argument("folder")
    rep.add_argument("--plot", help="write an overview PNG figure here (needs the viz extra)")
    rep.add_argument("--out", metavar="DIR", help="write an HTML page DIR/index.html (figures, "
                     "tables, skip reasons, clip previews; PNGs beside it; needs the viz "
                     "extra)")
    rep.add_argument("--previews", type=int, default=4, metavar="N",
                     help="clips previewed on the --out page (default 4)")

    pre = sub.add_parser("preview", help="2D and 3D skeletons of one clip as PNG, GIF or MP4")
    pre.add_argument("folder")
    pre.add_argument("--clip", required=True, metavar="ID",
                     help="clip id (the clip_id column, e.g. 'CMU/01/01_01_poses.npz#0-250.0')")
    pre.add_argument("--out", required=True, metavar="FILE",
                     help="FILE.png: a few sampled frames; FILE.gif or FILE.mp4: an animation "
                     "(MP4 needs ffmpeg); needs the viz extra")
    pre.add_argument("--frames", type=int, metavar="N",
                     help="frames to sample (default 4 for a PNG, 40 for an animation)")

    h36m = sub.add_parser("h36m", help="convert the prepared Human3.6M files into a corpus")
    h36m.add_argument("--data-3d", required=True, help="data_3d_h36m.npz (positions_3d)")
    h36m.add_argument("--data-2d", help="2D detections, e.g. data_2d_h36m_cpn_ft_h36m_dbb.npz "
                      "(default: project the 3D joints)")
    h36m.add_argument("--output", required=True)
    h36m.add_argument("--format", choices=["parquet", "hdf5"], default="parquet")

    hp = sub.add_parser("3dhp-test", help="convert the MPI-INF-3DHP test set into a corpus")
    hp.add_argument("--root", required=True, help="folder with TS1..TS6/annot_data.mat")
    hp.add_argument("--output", required=True)
    hp.add_argument("--annot3", choices=["annot3", "univ_annot3"], default="annot3",
                    help="3D ground truth: camera-frame mm (default) or universal skeleton")
    hp.add_argument("--format", choices=["parquet", "hdf5"], default="parquet")

    ini = sub.add_parser("init-config", help="write a shipped pipeline config (amass_h36m, "
                         "amass_3dhp, demo) to edit")
    ini.add_argument("name", help="shipped config name")
    ini.add_argument("--output", required=True, help="the YAML to write (or a folder)")
    ini.add_argument("--overwrite", action="store_true", help="replace an existing file")

    chk = sub.add_parser("check-regressor", help="check a regressor file (e.g. a downloaded "
                         "J_regressor_h36m.npy) against body models: rows, sides, the fix")
    chk.add_argument("file", help="matrix .npy/.npz (YAML beside it optional) or regressor YAML")
    chk.add_argument("--body-models", required=True, help="folder with the model files")
    chk.add_argument("--joint-set", help="joint set of the rows (default: the YAML beside "
                     "the file, else h36m17)")

    comp = sub.add_parser("compose-regressor", help="a regressor for SMPL-X bodies: a fitted "
                          "SMPL matrix times smplx's SMPL-X -> SMPL deformation transfer")
    comp.add_argument("--regressor", required=True,
                      help="regressor on the SMPL mesh, e.g. J_regressor_h36m.npy")
    comp.add_argument("--transfer", required=True, help="smplx2smpl_deftrafo_setup.pkl")
    comp.add_argument("--body-models", required=True,
                      help="folder with an SMPL-H (or SMPL) and an SMPL-X model file")
    comp.add_argument("--output", required=True, help="the composed .npz (YAML beside it)")
    comp.add_argument("--joint-set", help="joint set of the rows (default as check-regressor)")
    ht = sub.add_parser("3dhp-train", help="convert the MPI-INF-3DHP training set (annot.mat, "
                        "camera.calibration) into a 25 Hz corpus")
    ht.add_argument("--root", required=True, help="folder with S1..S8/Seq1..Seq2/annot.mat")
    ht.add_argument("--output", required=True)
    ht.add_argument("--cameras", help="comma-separated camera indices (default 0,1,2,4,5,6,7,8)")
    ht.add_argument("--annot3", choices=["annot3", "univ_annot3"], default="annot3",
                    help="3D ground truth: camera-frame mm (default) or universal skeleton")
    ht.add_argument("--fps", type=float, default=25.0, help="output rate, Hz (default 25)")
    ht.add_argument("--format", choices=["parquet", "hdf5"], default="parquet")

    exp = sub.add_parser("export", help="write a corpus as files other training code reads "
                         "(VideoPose3D layout, plain NumPy)")
    exp.add_argument("folder", help="corpus folder (manifest.json + shards)")
    exp.add_argument("--format", required=True, choices=["videopose3d", "npz"],
                     help="videopose3d: data_3d / data_2d / cameras .npz (pickled dicts); "
                     "npz: plain NumPy arrays, one <split>.npz per split")
    exp.add_argument("--output", required=True, metavar="DIR", help="folder to write into")
    exp.add_argument("--split", default="all", choices=["train", "val", "test", "all"],
                     help="which clips (default all)")
    exp.add_argument("--name", help="dataset name in the VideoPose3D file names (default: "
                     "the corpus folder's name)")
    exp.add_argument("--overwrite", action="store_true",
                     help="write into a folder that is not empty (replaces an earlier export)")
    exp.add_argument("--h36m32", action="store_true",
                     help="videopose3d: 3D in Human3.6M's 32-joint layout, as VideoPose3D's "
                     "and the uplifting authors' Human3.6M loaders index it (h36m17 only)")

    fit = sub.add_parser("fit-regressor", add_help=False,
                         help="fit a sparse non-negative joint regressor (see --help)")
    fit.add_argument("rest", nargs=argparse.REMAINDER)
    return ap


def _run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--input", help="AMASS archive root (overrides the config)")
    p.add_argument("--output", help="output folder or URI (overrides the config)")
    p.add_argument("--body-models", help="body-model folder (overrides the config)")
    p.add_argument("--regressor", help="regressor: shipped name or matrix file, e.g. the "
                   "fitted J_regressor_h36m.npy (overrides the config)")
    p.add_argument("--workers", type=int, default=1, help="joblib worker processes")
    p.add_argument("--backend", choices=["joblib", "dask"], default="joblib")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--format", choices=["parquet", "hdf5"])
    p.add_argument("--force", action="store_true", help="redo every task (no resume)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a corpus made from another config in the output folder")
    p.add_argument("--strict", action="store_true", help="exit 1 if any input was skipped")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="tqdm bar (default: when stderr is a terminal)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for the Dask scheduler (default 10)")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["fit-regressor"]:
        from .regressors.fitting import main_fit

        return _guard(lambda: main_fit(argv[1:]))
    args = _parser().parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    handler = {"run": cmd_run, "demo": cmd_demo, "validate": cmd_validate,
               "inspect": cmd_inspect, "h36m": cmd_h36m, "report": cmd_report,
               "preview": cmd_preview, "3dhp-test": cmd_3dhp, "3dhp-train": cmd_3dhp_train,
               "schema": cmd_schema, "check-regressor": cmd_check_regressor,
               "init-config": cmd_init_config, "compose-regressor": cmd_compose_regressor,
               "export": cmd_export}[args.command]
    return _guard(lambda: handler(args))


def _guard(fn) -> int:
    try:
        code = int(fn() or 0)
        sys.stdout.flush()  # here, not at exit: a closed pipe is then caught below
        return code
    except BrokenPipeError:  # `... | head` closed the pipe: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except RunFailure as exc:  # the environment, not the user: a killed worker, a full disk
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except PipelineError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("interrupted; rerun the same command to resume", file=sys.stderr)
        return 130


# ---------------------------------------------------------------------- commands


def cmd_run(args: argparse.Namespace) -> int:
    from .config import load_config

    cfg = load_config(args.config, input=args.input, output=args.output,
                      body_models=args.body_models, format=args.format,
                      regressor=args.regressor)
    return _run_and_report(cfg, RunOptions(
        workers=args.workers, backend=args.backend, scheduler=args.scheduler,
        force=args.force, progress=args.progress, strict=args.strict,
        connect_timeout_s=args.connect_timeout, overwrite=args.overwrite))


def _run_and_report(cfg, options: RunOptions) -> int:
    """Run `cfg`, print the summary; the exit code (a failed run, or --strict skips: 1)."""
    from .runner import run, summary_table

    result = run(cfg, options)
    print(summary_table(result))
    print(f"manifest: {result.manifest_path}")
    failure = result.failure(cfg.max_skipped_fraction)
    if failure:
        print(f"error: {failure}", file=sys.stderr)
        return EXIT_FAILED
    if options.strict and result.skipped:
        print(f"--strict: {result.skipped} input(s) skipped", file=sys.stderr)
        return EXIT_FAILED
    return EXIT_OK


def cmd_demo(args: argparse.Namespace) -> int:
    from .config import load_config
    from .shards import validate_corpus
    from .synthetic import write_all, write_demo_archive, write_long_archive

    out = Path(args.output)
    _make_output(out)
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
    cfg_path = out / ("demo_long.yaml" if args.long else "demo.yaml")
    write_bytes(cfg_path, demo_config_text(args.format or "parquet", args.long).encode())
    cfg = load_config(cfg_path)
    # the demo's corpus folder is its own: another --format simply replaces it
    code = _run_and_report(cfg, RunOptions(workers=args.workers, force=args.force,
                                           overwrite=True))
    problems = validate_corpus(cfg.output)
    for p in problems:
        print(p)
    print(f"validate {cfg.output}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
    print(inspect_text(Path(cfg.output)))
    if args.long and not problems:
        print(_padding_text(Path(cfg.output)))
    print("this corpus was made with SYNTHETIC body models (not SMPL): for trying the tool "
          "only. For real AMASS, use the real SMPL-H / SMPL-X downloads, e.g. "
          "`mocap-pipeline run pipelines/amass_h36m.yaml --input AMASS_ROOT --body-models "
          "MODELS_DIR --regressor J_regressor_h36m.npy --output DIR` (README: Real data)")
    return code if not problems else EXIT_FAILED


def demo_config_text(fmt: str, long: bool = False) -> str:
    """The demo's pipeline YAML; paths are relative to the file's folder. long: the long
    archive (``amass_long``) into ``corpus_long``, placed by the ``view`` rule."""
    from .config import DATA_DIR

    text = (DATA_DIR / "demo.yaml").read_text().replace("format: parquet", f"format: {fmt}")
    if long:
        text = (text.replace("input: amass\n", "input: amass_long\n")
                .replace("output: corpus\n", "output: corpus_long\n")
                .replace("placement:\n", "placement:\n  method: view\n"))
    return text


def _padding_text(folder: Path) -> str:
    """The report's edge-padding and root-depth figures, as lines."""
    from .report import corpus_statistics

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


def cmd_report(args: argparse.Namespace) -> int:
    from .report import collect, corpus_statistics

    folder = Path(args.folder)
    if not _is_corpus(folder):
        return EXIT_USAGE
    _warn_unfinished(folder)
    sample = collect(folder)
    print(json.dumps(corpus_statistics(folder, sample), indent=1))
    if not sample.num_clips:
        print(f"{folder}: empty corpus (no clips)", file=sys.stderr)
    if args.plot and sample.num_clips:
        from .report.figures import plot_report

        print(f"figure: {plot_report(folder, args.plot, sample)}")
    elif args.plot:
        print(f"--plot: empty corpus, no figure written to {args.plot}", file=sys.stderr)
    if args.out:
        from .report.page import write_html_report

        print(f"report: {write_html_report(folder, args.out, max(0, args.previews))}")
    return EXIT_OK


def cmd_preview(args: argparse.Namespace) -> int:
    from .report.preview import check_output, load_clips, write_preview

    folder = Path(args.folder)
    if not _is_corpus(folder):
        return EXIT_USAGE
    check_output(args.out)                  # suffix, matplotlib, ffmpeg: before any reading
    if args.frames is not None and args.frames < 1:
        print("error: --frames must be at least 1", file=sys.stderr)
        return EXIT_USAGE
    view = load_clips(folder, [args.clip])[args.clip]
    print(f"preview: {write_preview(view, args.out, args.frames)}")
    return EXIT_OK


def _make_output(folder: str | Path) -> None:
    """Create an --output folder before any work; ConfigError (exit 2) when it is a file."""
    from .storage import make_output_folder

    make_output_folder(Path(folder))


def cmd_h36m(args: argparse.Namespace) -> int:
    from .targets import write_h36m_corpus

    _make_output(args.output)
    return _report_target(write_h36m_corpus(args.data_3d, args.output, args.data_2d,
                                            args.format), args.output)


def cmd_3dhp(args: argparse.Namespace) -> int:
    from .targets import write_3dhp_test_corpus

    _make_output(args.output)
    return _report_target(write_3dhp_test_corpus(args.root, args.output, args.format,
                                                 args.annot3), args.output)


def cmd_3dhp_train(args: argparse.Namespace) -> int:
    from .sources.mpi_inf_3dhp import parse_cameras
    from .targets import write_3dhp_train_corpus

    m = write_3dhp_train_corpus(args.root, args.output, args.format,
                                parse_cameras(args.cameras), args.annot3, args.fps)
    for i in m["inputs"]:
        if i["status"] != "ok":
            print(f"skipped {i['relpath']}: {i['reason']}", file=sys.stderr)
    code = _report_target(m, args.output)
    if not m["totals"]["clips"]:
        print(f"error: {args.root}: no sequence gave a clip (reasons above)", file=sys.stderr)
        return EXIT_FAILED
    return code


def _report_target(m: dict, output: str) -> int:
    from .shards import validate_corpus

    t = m["totals"]
    splits = ", ".join(f"{k} {v['clips']} clips" for k, v in t["per_split"].items())
    print(f"{output}: {len(m['shards'])} shards, {t['clips']} clips, {t['frames']} frames "
          f"({splits})")
    problems = validate_corpus(output)
    for p in problems:
        print(p)
    return EXIT_OK if not problems else EXIT_FAILED


def cmd_init_config(args: argparse.Namespace) -> int:
    from .shipped_configs import init_config

    path = init_config(args.name, args.output, args.overwrite)
    print(f"{path}: written; edit it, then `mocap-pipeline run {path}`")
    return EXIT_OK


def cmd_check_regressor(args: argparse.Namespace) -> int:
    from .regressor_choice import check_regressor_file

    lines, ok = check_regressor_file(args.file, args.body_models, args.joint_set)
    print("\n".join(lines))
    return EXIT_OK if ok else EXIT_USAGE


def cmd_compose_regressor(args: argparse.Namespace) -> int:
    from .regressor_choice import compose_regressor_file

    print("\n".join(compose_regressor_file(args.regressor, args.transfer, args.body_models,
                                           args.output, args.joint_set)))
    return EXIT_OK


def cmd_validate(args: argparse.Namespace) -> int:
    from .shards import validate_corpus

    progress = sys.stderr.isatty() if args.progress is None else args.progress
    problems = validate_corpus(args.folder, margin_px=args.margin_px,
                               schema_only=args.schema_only, progress=progress and not args.json,
                               inputs_root=args.inputs)
    what = "schema-only" if args.schema_only else "full"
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
    from .shards import FRAME_ARRAYS, META_KEY, SCHEMA_VERSION, arrow_schema, manifest_schema
    from .shards.schema import CLIP_COLUMNS

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    write_bytes(out / "manifest.schema.json",
                (json.dumps(manifest_schema(), indent=1) + "\n").encode())
    written = [out / "manifest.schema.json"]
    if args.format == "json":
        shard = {"schema_version": SCHEMA_VERSION, "metadata_key": META_KEY,
                 "num_joints": args.joints,
                 "clip_columns": [{"name": c.name, "dtype": c.dtype, "size": c.size,
                                   "unit": c.unit} for c in CLIP_COLUMNS],
                 "frame_arrays": [{"name": n, "shape": ["T", args.joints, ch], "unit": unit,
                                   "optional": n == "joints_3d_world"}
                                  for n, (ch, unit) in FRAME_ARRAYS.items()]}
        path = out / "shard.schema.json"
        write_bytes(path, (json.dumps(shard, indent=1) + "\n").encode())
    else:
        path = out / "shard.arrow-schema"
        schema = arrow_schema(args.joints, args.world)
        write_bytes(path, schema.serialize().to_pybytes())
    written.append(path)
    for p in written:
        print(p)
    return EXIT_OK


def inspect_tables(folder: Path) -> dict:
    from .report.tables import corpus_tables

    return corpus_tables(folder)


def inspect_text(folder: Path) -> str:
    t = inspect_tables(folder)
    tot = t["totals"]
    lines = [f"{folder}: {t['shards']} shards, {tot['clips']} clips, {tot['frames']} frames "
             f"({t['hours']:.3f} h at {t['fps']:g} Hz), joint set {t['joint_set']}, "
             f"{tot['inputs_ok']}/{tot['inputs']} inputs ok",
             *([f"empty corpus: no clip ({tot['inputs']} input(s), all skipped; see "
                "`skipped_by_reason` in manifest.json)"] if tot["clips"] == 0 else []),
             f"{'split':<12}{'inputs':>8}{'clips':>8}{'frames':>10}"]
    for split, s in tot["per_split"].items():
        lines.append(f"{split:<12}{s['inputs']:>8}{s['clips']:>8}{s['frames']:>10}")
    lines.append(f"{'subset':<20}{'inputs':>8}{'skipped':>8}{'clips':>8}{'frames':>10}")
    for subset, s in t["per_subset"].items():
        lines.append(f"{subset:<20}{s['inputs']:>8}{s['skipped']:>8}{s['clips']:>8}"
                     f"{s['frames']:>10}")
    return "\n".join(lines)


def _is_corpus(folder: Path) -> bool:
    """True when `folder` has a readable manifest that matches its JSON Schema; else says
    what is wrong on stderr (the caller exits 2)."""
    from .shards import schema_errors

    path = folder / "manifest.json"
    if not path.is_file():
        print(f"error: {path} not found (not a corpus folder)", file=sys.stderr)
        return False
    try:
        problems = schema_errors(json.loads(path.read_text()))
    except (OSError, ValueError) as exc:
        problems = [f"not valid JSON ({exc})"]
    if problems:
        print(f"error: {path} is damaged: {problems[0]}"
              f"{f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''}; run "
              f"`mocap-pipeline validate {folder}`, or rerun the `mocap-pipeline run` that made "
              "it", file=sys.stderr)
        return False
    return True


def _warn_unfinished(folder: Path) -> None:
    """A warning on stderr when a run is writing `folder` or was interrupted."""
    from .shards import unfinished_run

    unfinished = unfinished_run(folder)
    if unfinished:
        print(f"warning: {unfinished}; what follows describes the last finished run",
              file=sys.stderr)


def cmd_export(args: argparse.Namespace) -> int:
    from .export import export_corpus

    if not _is_corpus(Path(args.folder)):
        return EXIT_USAGE
    for path in export_corpus(args.folder, args.format, args.output, args.split,
                              args.overwrite, args.name, args.h36m32):
        print(path)
    return EXIT_OK


def cmd_inspect(args: argparse.Namespace) -> int:
    folder = Path(args.folder)
    if not _is_corpus(folder):
        return EXIT_USAGE
    _warn_unfinished(folder)
    if args.json:
        print(json.dumps(inspect_tables(folder), indent=1))
    else:
        print(inspect_text(folder))
    return EXIT_OK


if __name__ == "__main__":
    sys.exit(main())

