"""The ``mocap-pipeline`` argument parser: one subcommand per command module's ``cmd_*``."""

from __future__ import annotations

import argparse

from .. import __version__
from .common import input_limit_options


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="mocap-pipeline", description=(
        "Convert AMASS SMPL-family motion capture into sharded 2D-3D pose corpora."))
    ap.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = ap.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run a pipeline YAML over an AMASS archive")
    run.add_argument("config", help="pipeline YAML (see pipelines/, or `init-config`)")
    add_run_options(run)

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
    demo.add_argument("--h36m", action="store_true",
                      help="also a Human3.6M-format corpus (corpus_h36m) from synthetic "
                      "prepared files of other motions seen through the Human3.6M cameras, "
                      "with detector-like 2D noise: the fine-tuning side of the demo")
    demo.add_argument("--world", action="store_true",
                      help="make a world corpus (store: world): every sequence once, whole, "
                      "in the world frame, views drawn at training time; with --long its "
                      "padding figures against the view corpora's")

    val = sub.add_parser("validate", help="check a corpus folder: schema, checksums, values")
    val.add_argument("folder", help="corpus folder (manifest.json + shards)")
    val.add_argument("--margin-px", type=float, default=None,
                     help="2D margin to enforce (default: the one the corpus was made with)")
    val.add_argument("--schema-only", action="store_true",
                     help="only the manifest and each shard's size, schema and metadata (no "
                     "frame data is read: seconds on a corpus of any size; no plausibility "
                     "check)")
    val.add_argument("--bounds", metavar="FILE",
                     help="YAML file of physical plausibility bounds replacing the defaults "
                     "key by key (stature_m [1.4, 2.1], limb_slack 0.3, bone_m [0.01, 0.75], "
                     "bone_spread 0.25, bone_asymmetry_m 0.08, root_speed_m_s 15, "
                     "depth_slack_m 2, root_depth_m [0.5, 30], world_root_height_m [-1, 4], "
                     "world_radius_m 100; their sources: mocap_pipeline/shards/bounds.py)")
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
                     help="views: with the optional joints_3d_world column (keep_world: true)")
    sch.add_argument("--kind", choices=["views", "world"], default="views",
                     help="the corpus kind's shard schema: views (schema 1.0, default) or "
                     "world (store: world, schema 1.1: ids and joints_3d_world only)")

    ins = sub.add_parser("inspect", help="totals, per-split and per-subset table of a corpus")
    ins.add_argument("folder", help="corpus folder (manifest.json + shards)")
    ins.add_argument("--json", action="store_true", help="print the tables as JSON")

    rep = sub.add_parser("report", help="statistics (JSON), and with --plot a figure, with "
                         "--out an HTML page, of a corpus")
    rep.add_argument("folder", help="corpus folder (manifest.json + shards)")
    rep.add_argument("--plot", help="write an overview PNG figure here (needs the viz extra)")
    rep.add_argument("--out", metavar="DIR", help="write an HTML page DIR/index.html (figures, "
                     "tables, skip reasons, clip previews; PNGs beside it; needs the viz "
                     "extra)")
    rep.add_argument("--previews", type=int, default=4, metavar="N",
                     help="clips previewed on the --out page (default 4)")
    rep.add_argument("--fresh-windows", type=int, default=2000, metavar="N",
                     help="world corpora: training windows (N = 351) a view is drawn for by "
                     "each rule, to show unplaced windows, root depths and off-image joints "
                     "(default 2000; 0: skip)")
    rep.add_argument("--sample-frames", type=int, default=None, metavar="N",
                     help="frames whose per-frame values (root depth or height, image "
                     "position, 2D box) are kept for the percentiles and histograms, drawn "
                     "uniformly; a corpus of at most N frames is kept whole, every number "
                     "exact (default 200,000: memory does not grow with the corpus)")

    pre = sub.add_parser("preview", help="2D and 3D skeletons of one clip as PNG, GIF or MP4")
    pre.add_argument("folder", help="corpus folder (manifest.json + shards)")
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
    h36m.add_argument("--output", required=True, help="corpus folder to write (created)")
    h36m.add_argument("--format", choices=["parquet", "hdf5"], default="parquet",
                      help="shard format (default parquet)")
    input_limit_options(h36m)

    hp = sub.add_parser("3dhp-test", help="convert the MPI-INF-3DHP test set into a corpus")
    hp.add_argument("--root", required=True, help="folder with TS1..TS6/annot_data.mat")
    hp.add_argument("--output", required=True, help="corpus folder to write (created)")
    hp.add_argument("--annot3", choices=["annot3", "univ_annot3"], default="annot3",
                    help="3D ground truth: camera-frame mm (default) or universal skeleton")
    hp.add_argument("--format", choices=["parquet", "hdf5"], default="parquet",
                    help="shard format (default parquet)")

    ini = sub.add_parser("init-config", help="write a shipped pipeline config (amass_h36m, "
                         "amass_h36m_world, amass_3dhp, demo) to edit")
    ini.add_argument("name", help="shipped config name: amass_h36m, amass_h36m_world, "
                     "amass_3dhp or demo")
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
    ht.add_argument("--output", required=True, help="corpus folder to write (created)")
    ht.add_argument("--cameras", help="comma-separated camera indices (default 0,1,2,4,5,6,7,8)")
    ht.add_argument("--annot3", choices=["annot3", "univ_annot3"], default="annot3",
                    help="3D ground truth: camera-frame mm (default) or universal skeleton")
    ht.add_argument("--fps", type=float, default=25.0, help="output rate, Hz (default 25)")
    ht.add_argument("--format", choices=["parquet", "hdf5"], default="parquet",
                    help="shard format (default parquet)")

    exp = sub.add_parser("export", help="write a corpus as files other training code reads "
                         "(VideoPose3D layout, the authors' AMASS layout, plain NumPy)")
    exp.add_argument("folder", help="corpus folder (manifest.json + shards)")
    exp.add_argument("--format", required=True, choices=["videopose3d", "amass", "npz"],
                     help="videopose3d (view corpora): data_3d / data_2d / cameras .npz "
                     "(pickled dicts); amass (world corpora): one <SUBSET>.npz per subset as "
                     "the uplifting authors' AMASS converter writes it; npz: plain NumPy "
                     "arrays, one <split>.npz per split")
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
    fit.add_argument("rest", nargs=argparse.REMAINDER,
                     help="the fit's own arguments (mocap-pipeline fit-regressor --help)")
    return ap


def add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--input", help="AMASS archive root (overrides the config)")
    p.add_argument("--output", help="output folder or URI (overrides the config)")
    p.add_argument("--body-models", help="body-model folder (overrides the config)")
    p.add_argument("--regressor", help="regressor: shipped name or matrix file, e.g. the "
                   "fitted J_regressor_h36m.npy (overrides the config)")
    p.add_argument("--workers", type=int, default=1, help="joblib worker processes")
    p.add_argument("--backend", choices=["joblib", "dask"], default="joblib",
                   help="joblib: processes on this machine; dask: an existing cluster "
                   "(--scheduler)")
    p.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://10.0.0.5:8786")
    p.add_argument("--format", choices=["parquet", "hdf5"],
                   help="shard format (overrides the config's format)")
    p.add_argument("--force", action="store_true", help="redo every task (no resume)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace a corpus made from another config in the output folder")
    p.add_argument("--strict", action="store_true", help="exit 1 if any input was skipped")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="tqdm bar (default: when stderr is a terminal)")
    p.add_argument("--connect-timeout", type=float, default=10.0, metavar="SECONDS",
                   help="how long to wait for the Dask scheduler (default 10)")
    p.add_argument("--no-worker-timeout", type=float, default=600.0, metavar="SECONDS",
                   help="with --backend dask: how long to wait with no worker connected "
                   "before stopping (exit 1; finished shards are kept and a rerun resumes; "
                   "default 600)")
