"""Memory of ``mocap-pipeline report`` against a corpus's size: the same corpus listed 1,
8 and 32 times over (links to its shards, new names: as many more frames, the same
values), each measured in a fresh process.

Prints per size: frames, the peak of Python and NumPy allocations while ``collect`` and
``corpus_statistics`` run (tracemalloc), the process's peak resident memory (after
imports, rigs and the reader's pools, which do not grow with the corpus) and the seconds
taken; then the bytes added per added frame. Before issue 20 the report kept each
shard's joints alive through views (about 520 bytes a frame); the streamed summaries
keep a few bytes a clip.

    python benchmarks/bench_report_memory.py CORPUS [--copies 1 8 32] [--sample-frames N]

CORPUS: any corpus folder (e.g. ``mocap-pipeline demo --output D``'s ``D/corpus``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

_MEASURE = """
import json, resource, sys, time, tracemalloc
from mocap_pipeline.report import collect, corpus_statistics
folder, size = sys.argv[1], int(sys.argv[2])
tracemalloc.start()
start = time.perf_counter()
sample = collect(folder, sample_frames=size)
corpus_statistics(folder, sample, fresh_windows=0)
seconds = time.perf_counter() - start
peak = tracemalloc.get_traced_memory()[1]
print(json.dumps({"frames": sample.num_frames, "traced_peak_mb": peak / 1e6,
                  "maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "seconds": seconds}))
"""


def tile(folder: Path, copies: int, out: Path) -> Path:
    """`out`: a corpus folder listing every shard of `folder` `copies` times."""
    out.mkdir()
    manifest = json.loads((folder / "manifest.json").read_text())
    shards = []
    for _ in range(copies):
        for shard in manifest["shards"]:
            name = f"shard-{len(shards):05d}{Path(shard['path']).suffix}"
            (out / name).symlink_to((folder / shard["path"]).resolve())
            shards.append({**shard, "path": name})
    (out / "manifest.json").write_text(json.dumps({**manifest, "shards": shards}))
    return out


def measure(folder: Path, sample_frames: int) -> dict:
    done = subprocess.run([sys.executable, "-c", _MEASURE, str(folder), str(sample_frames)],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("corpus", type=Path, help="a corpus folder")
    parser.add_argument("--copies", type=int, nargs="+", default=[1, 8, 32])
    parser.add_argument("--sample-frames", type=int, default=200_000,
                        help="collect's sample size (the report's default 200,000)")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for k in args.copies:
            row = measure(tile(args.corpus, k, Path(tmp) / f"x{k}"), args.sample_frames)
            rows.append(row)
            print(f"x{k:<3} {row['frames']:>9,} frames  traced peak "
                  f"{row['traced_peak_mb']:7.1f} MB  max RSS {row['maxrss_mib']:7.1f} MiB  "
                  f"{row['seconds']:6.1f} s")
    first, last = rows[0], rows[-1]
    added = last["frames"] - first["frames"]
    if added:
        per = (last["traced_peak_mb"] - first["traced_peak_mb"]) * 1e6 / added
        print(f"traced peak: {per:.1f} bytes per added frame (a corpus smaller than "
              "--sample-frames is kept whole; the sample stops growing at that size)")


if __name__ == "__main__":
    main()
