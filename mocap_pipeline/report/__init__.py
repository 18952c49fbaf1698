"""What a person looks at to judge a corpus: tables, statistics, figures, an HTML page and
clip previews.

- ``tables``: totals, per split, per subset and skip reasons from ``manifest.json`` (what
  ``mocap-pipeline inspect`` prints);
- ``stats``: numbers read from the shards (``collect``, ``corpus_statistics``), streamed
  shard by shard into fixed-size summaries (``sampling``: memory does not grow with the
  corpus's frames), with warnings for statistics no real capture gives;
- ``figures``: matplotlib figures of those numbers (``plot_report``, ``write_figures``);
- ``preview``: one clip's 2D and 3D skeletons as PNG, GIF or MP4 (``write_preview``);
- ``page``: the HTML page of ``mocap-pipeline report --out`` (``write_html_report``).

``tables`` and ``stats`` need only this package. The others import matplotlib (the ``viz``
extra) when they draw, and raise ``VizMissing`` (a PipelineError and an ImportError that
names ``pip install 'mocap-pipeline[viz]'``) without it; importing them needs no matplotlib.
"""

from .figures import plot_report, write_figures
from .page import write_html_report
from .preview import ClipView, PreviewError, clip_ids, load_clips, sample_clip_ids, write_preview
from .stats import CorpusSample, collect, corpus_statistics
from .tables import corpus_tables, read_manifest, skip_reasons
from .viz import VIZ_INSTALL, VizMissing

__all__ = [
    "VIZ_INSTALL", "ClipView", "CorpusSample", "PreviewError", "VizMissing", "clip_ids",
    "collect", "corpus_statistics", "corpus_tables", "load_clips", "plot_report",
    "read_manifest", "sample_clip_ids", "skip_reasons", "write_figures", "write_html_report",
    "write_preview",
]
