"""Loader throughput, integrity-check cost and shuffle quality on synthetic corpora.

Builds corpora from synthetic AMASS-format archives with the real pipeline, then prints:

- verify cost: Corpus opening time and time to first batch with and without
  ``verify`` (sha256 of every shard, Parquet page checksums);
- windows/s for N = 81 and N = 351 (batch 512, training, random flips) of
  ``PoseWindows.batch``, of a plain vectorised NumPy gather of the same windows from the
  same arrays (the baseline; our/gather is the figure of merit), of the per-sample path
  (``ds[i]``) and of ``make_loader`` with 0, 1 and 2 workers. Batch and gather are
  timed alternately, batch by batch, and each batch's best of ``--repeats`` is kept, so
  the ratio holds on a machine others share;
- fresh views (``views="fresh"``, ``loader.views``; the throughput corpus keeps its world
  joints): windows/s of fresh-view batches by each rule (in_view, authors) next to
  stored-view batches of the same windows, timed alternately in the same process with
  one torch thread, and their ratio; then the fresh rates with every core, and on the
  GPU when CUDA is present;
- distinct source sequences and subsets per batch of 512 on a corpus of many short
  sequences (``--div-*``, at least 50 shards) written in sorted and in mixed
  (``shard_order: mixed``) input order: ShardMixSampler (4 shards), ShardPoolSampler at
  several pool sizes (spread and plain within-shard order), and an ideal global shuffle.

    python benchmarks/bench_loader.py --keep /tmp/bench_loader    # reuses built corpora
"""

from __future__ import annotations

import argparse
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from mocap_pipeline.config import DATA_DIR, load_config
from mocap_pipeline.loader import (
    Corpus,
    PoseWindows,
    ShardMixSampler,
    ShardPoolSampler,
    WindowSpec,
    make_loader,
)
from mocap_pipeline.runner import run
from mocap_pipeline.shards import read_shard_data
from mocap_pipeline.synthetic import write_all, write_archive

SPECS = {81: WindowSpec(81, 2, (4, 10, 20)), 351: WindowSpec(351, 5, (5, 10, 20))}


def build(work: Path, sequences: int, seconds: float, shard_frames: int, views: int = 4,
          order: str = "sorted", keep_world: bool = False) -> Path:
    """A corpus of `sequences` synthetic sequences of `seconds` each (built once per
    setting under `work`, reused by later runs with the same --keep folder)."""
    out = work / f"corpus_{sequences}_{seconds}_{shard_frames}_{views}_{order}_{keep_world}"
    if (out / "manifest.json").is_file():
        return out
    write_all(work / "models")
    archive = work / f"amass_{sequences}_{seconds}"
    if not archive.exists():
        write_archive(archive, sequences, seconds, seed=0)
    text = (DATA_DIR / "demo.yaml").read_text() \
        .replace("shard_frames: 5000", f"shard_frames: {shard_frames}") \
        .replace("views_per_sequence: 4", f"views_per_sequence: {views}")
    text += f"shard_order: {order}\nkeep_world: {str(keep_world).lower()}\n"
    (work / "bench_loader.yaml").write_text(text)
    cfg = load_config(work / "bench_loader.yaml", input=str(archive),
                      body_models=str(work / "models"), output=str(out))
    run(cfg, workers=2, progress=False)
    return out


def gather_rate(ds: PoseWindows, batches: list[np.ndarray]) -> float:
    """Windows/s of the plain gather: clamped grid indices, then joints_2d[idx] and
    joints_3d_camera[idx] per shard (no normalisation, masks, flips or tensors)."""
    offsets, n = ds.spec.offsets(), 0
    t0 = time.perf_counter()
    for idx in batches:
        entry = np.searchsorted(ds._starts, idx, side="right") - 1
        centre = (idx - ds._starts[entry]) * ds.centre_stride
        frame = np.clip(centre[:, None] + offsets, 0, ds._e_len[entry][:, None] - 1)
        shard = ds._e_shard[entry]
        for s in np.unique(shard):
            a = ds.corpus.shard_arrays(int(s))
            sel = shard == s
            fidx = a["offsets"][ds._e_row[entry[sel]]][:, None] + frame[sel]
            a["joints_2d"][fidx], a["joints_3d_camera"][fidx]
        n += len(idx)
    return n / (time.perf_counter() - t0)


def loader_rate(loader, limit: int) -> tuple[float, float]:
    """(seconds to the first batch, windows/s after it) over at most `limit` batches."""
    t0 = time.perf_counter()
    it = iter(loader)
    first = next(it)
    t1 = time.perf_counter()
    n = 0
    for k, batch in enumerate(it):
        n += len(batch["frame"])
        if k + 2 >= limit:
            break
    del first
    return t1 - t0, n / max(time.perf_counter() - t1, 1e-9)


def batch_rates(ds: PoseWindows, batches: list[np.ndarray], repeats: int
                ) -> tuple[float, float]:
    """(gather windows/s, PoseWindows.batch windows/s): each batch timed alternately,
    best of `repeats` per batch (load from other processes only ever slows a run)."""
    t_gather = t_ours = 0.0
    for b in batches:
        best_g = best_o = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            gather_rate(ds, [b])
            t1 = time.perf_counter()
            ds.batch(b)
            t2 = time.perf_counter()
            best_g, best_o = min(best_g, t1 - t0), min(best_o, t2 - t1)
        t_gather, t_ours = t_gather + best_g, t_ours + best_o
    n = sum(len(b) for b in batches)
    return n / t_gather, n / t_ours


def throughput(folder: Path, batches: int, repeats: int) -> None:
    torch.set_num_threads(1)
    print(f"threads: torch {torch.get_num_threads()}, OMP_NUM_THREADS="
          f"{os.environ.get('OMP_NUM_THREADS', 'unset')}; batch 512, train, flip random")
    for n, spec in SPECS.items():
        corpus = Corpus(folder, "train", cache_shards=64, world=True)
        ds = PoseWindows(corpus, spec, train=True, flip="random")
        sampler = ShardPoolSampler(ds, 512, pool_shards=32)
        order = list(sampler.batches())[:batches]
        for b in order:  # warm: every shard read and prepared, as in a training epoch
            ds.batch(b)
        gather, ours = batch_rates(ds, order, repeats)
        t0 = time.perf_counter()
        single = order[0][:256]
        for i in single:
            ds[int(i)]
        per_sample = len(single) / (time.perf_counter() - t0)
        print(f"N={n}: gather {gather:,.0f} windows/s; PoseWindows.batch {ours:,.0f} "
              f"(ratio {ours / gather:.2f}); per-sample ds[i] {per_sample:,.0f} "
              f"(ratio {per_sample / gather:.3f})")
        for workers in (0, 1, 2):
            loader = make_loader(folder, "train", spec, 512, flip="random",
                                 num_workers=workers, pool_shards=32)
            first, rate = loader_rate(loader, batches)
            print(f"  make_loader, {workers} worker(s): first batch {first:.2f} s, then "
                  f"{rate:,.0f} windows/s (ratio to the in-process gather {rate / gather:.2f})")


def fresh_rates(folder: Path, n: int, batches: int, repeats: int) -> None:
    """Fresh-view batches (both rules) against stored-view batches of the same windows."""
    spec = SPECS[n]
    corpus = Corpus(folder, "train", cache_shards=64, world=True)
    stored = PoseWindows(corpus, spec, train=True, flip="random")
    order = list(ShardPoolSampler(stored, 512, pool_shards=32).batches())[:batches]

    def kinds(device: str = "cpu") -> dict[str, PoseWindows]:
        return {rule: PoseWindows(corpus, spec, train=True, flip="random", views="fresh",
                                  view_rule=rule, view_device=device)
                for rule in ("in_view", "authors")}

    def timed(sets: dict[str, PoseWindows], sync=lambda: None) -> dict[str, float]:
        for ds in sets.values():        # warm: shards read and prepared, buffers made
            for b in order:
                ds.batch(b)
        best = {name: [float("inf")] * len(order) for name in sets}
        for k, b in enumerate(order):   # alternately, best of `repeats` per batch
            for _ in range(repeats):
                for name, ds in sets.items():
                    t0 = time.perf_counter()
                    ds.batch(b)
                    sync()
                    best[name][k] = min(best[name][k], time.perf_counter() - t0)
        count = sum(len(b) for b in order)
        return {name: count / sum(times) for name, times in best.items()}

    torch.set_num_threads(1)
    fresh = kinds()
    rates = timed({"stored": stored, **fresh})
    unplaced = float(np.mean([fresh["in_view"].batch(b)["view_unplaced"].float().mean()
                              for b in order]))
    print(f"N={n} ({spec.tokens} tokens), batch 512, train, flip random, 1 torch thread: "
          f"stored-view batches {rates['stored']:,.0f} windows/s; fresh in_view "
          f"{rates['in_view']:,.0f} (ratio {rates['in_view'] / rates['stored']:.2f}, "
          f"{unplaced:.1%} unplaced); fresh authors {rates['authors']:,.0f} (ratio "
          f"{rates['authors'] / rates['stored']:.2f})")
    threads = os.cpu_count() or 1
    if threads > 1:
        torch.set_num_threads(threads)
        wide = timed(fresh)
        torch.set_num_threads(1)
        print(f"  fresh with {threads} torch threads: in_view {wide['in_view']:,.0f}, "
              f"authors {wide['authors']:,.0f} windows/s (ratio to the 1-thread stored "
              f"batches {wide['in_view'] / rates['stored']:.2f}, "
              f"{wide['authors'] / rates['stored']:.2f})")
    if torch.cuda.is_available():
        gpu = timed(kinds("cuda"), torch.cuda.synchronize)
        print(f"  fresh on {torch.cuda.get_device_name()}: in_view {gpu['in_view']:,.0f}, "
              f"authors {gpu['authors']:,.0f} windows/s (world joints gathered on the CPU, "
              "views and tensors on the GPU)")


def verify_cost(folder: Path, label: str) -> None:
    for verify in (False, True):
        t0 = time.perf_counter()
        Corpus(folder, "train", verify=verify)
        opened = time.perf_counter() - t0
        loader = make_loader(folder, "train", SPECS[81], 512, flip="random", verify=verify)
        t0 = time.perf_counter()
        first, rate = loader_rate(make_loader(folder, "train", SPECS[81], 512, flip="random",
                                              verify=verify), 20)
        total = time.perf_counter() - t0
        del loader
        print(f"{label}, verify={verify}: Corpus open {opened:.2f} s; make_loader + first batch "
              f"{first:.2f} s; then {rate:,.0f} windows/s; 20 batches {total:.2f} s")


def diversity(folder: Path, pools: list[int], label: str) -> None:
    corpus = Corpus(folder, "train", cache_shards=max(pools), verify=False)
    ds = PoseWindows(corpus, SPECS[81])
    source, subset = [], []
    for shard in corpus.shards:
        cols = read_shard_data(shard.path, only=("relpath", "subset")).columns
        source += [str(cols["relpath"][c]) for c in shard.clip_ids]
        subset += [str(cols["subset"][c]) for c in shard.clip_ids]
    src_id = np.unique(source, return_inverse=True)[1]
    sub_id = np.unique(subset, return_inverse=True)[1]

    def score(batches: list[np.ndarray]) -> tuple[float, float]:
        full = [b for b in batches if len(b) == 512]
        clips = [ds._e_clip[np.searchsorted(ds._starts, b, side="right") - 1] for b in full]
        return (float(np.mean([len(np.unique(src_id[c])) for c in clips])),
                float(np.mean([len(np.unique(sub_id[c])) for c in clips])))

    rng = np.random.default_rng(0)
    perm = rng.permutation(len(ds))
    g_src, g_sub = score([perm[a:a + 512] for a in range(0, len(perm), 512)])
    print(f"diversity, {label} input order: {len(corpus.shards)} train shards, "
          f"{len(set(source))} sequences, {len(set(subset))} subsets, {len(ds):,} windows; "
          "per batch of 512 (mean):")
    print(f"  global shuffle: {g_src:.1f} sequences, {g_sub:.2f} subsets")
    mix = ShardMixSampler(ds, 4)
    order = np.fromiter(iter(mix), np.int64)
    src, sub = score([order[a:a + 512] for a in range(0, len(order), 512)])
    print(f"  ShardMixSampler (4 shards): {src:.1f} sequences ({src / g_src:.0%}), "
          f"{sub:.2f} subsets ({sub / g_sub:.0%})")
    for pool in pools:
        for spread in (False, True):
            src, sub = score(list(ShardPoolSampler(ds, 512, pool, spread=spread).batches()))
            print(f"  ShardPoolSampler (pool {pool}, {'spread' if spread else 'plain'}): "
                  f"{src:.1f} sequences ({src / g_src:.0%}), {sub:.2f} subsets "
                  f"({sub / g_sub:.0%})")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sequences", type=int, default=120, help="throughput corpus")
    ap.add_argument("--seconds", type=float, default=6.0)
    ap.add_argument("--shard-frames", type=int, default=1500)
    ap.add_argument("--div-sequences", type=int, default=2000, help="diversity corpus")
    ap.add_argument("--div-seconds", type=float, default=1.0)
    ap.add_argument("--div-shard-frames", type=int, default=1000)
    ap.add_argument("--batches", type=int, default=30, help="batches timed per setting")
    ap.add_argument("--repeats", type=int, default=5, help="timings per batch (best kept)")
    ap.add_argument("--pools", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--fresh-batches", type=int, default=12, help="batches timed per rule")
    ap.add_argument("--skip", nargs="*", default=[],
                    choices=["verify", "speed", "fresh", "diversity"])
    ap.add_argument("--demo", help="also measure verify cost on this (demo) corpus folder")
    ap.add_argument("--keep", help="work folder to keep (and reuse) instead of a temporary one")
    args = ap.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench_loader_"))
    t0 = time.perf_counter()
    folder = build(work, args.sequences, args.seconds, args.shard_frames, keep_world=True)
    size = sum(p.stat().st_size for p in folder.glob("shard-*"))
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"torch {torch.__version__}; corpus {folder} ({len(list(folder.glob('shard-*')))} "
          f"shards, {size / 1e6:.1f} MB) ready in {time.perf_counter() - t0:.1f} s")
    if "verify" not in args.skip:
        if args.demo:
            verify_cost(Path(args.demo), "demo corpus")
        verify_cost(folder, "bench corpus")
    if "speed" not in args.skip:
        throughput(folder, args.batches, args.repeats)
    if "fresh" not in args.skip:
        for n in (351, 81):
            fresh_rates(folder, n, args.fresh_batches, args.repeats)
    if "diversity" not in args.skip:
        for order in ("sorted", "mixed"):
            t0 = time.perf_counter()
            div = build(work, args.div_sequences, args.div_seconds, args.div_shard_frames,
                        views=1, order=order)
            print(f"diversity corpus ({order}) ready in {time.perf_counter() - t0:.1f} s")
            diversity(div, args.pools, order)


if __name__ == "__main__":
    main()
