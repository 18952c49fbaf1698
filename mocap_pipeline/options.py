"""How a pipeline run is carried out, as opposed to what it makes (``config.PipelineConfig``).

None of these settings enters the config hash or the corpus: the same config gives the
same shards however many workers, whichever backend, with or without a bar.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class RunOptions:
    """The settings of one ``runner.run``.

    Parameters
    ----------
    workers : int
        Worker processes of the joblib backend (1: in this process); with Dask, the
        cluster's worker count is used when it reports one.
    backend : str
        ``"joblib"`` (this machine) or ``"dask"`` (a cluster at `scheduler`).
    scheduler : str or None
        Dask scheduler address, e.g. ``tcp://10.0.0.5:8786`` (needed with Dask).
    force : bool
        Redo every task (no resume from part-manifests).
    progress : bool or None
        A tqdm bar over the input files; None: when stderr is a terminal.
    strict : bool
        An input that does not look like an archive's top level
        (``sources.splits.split_problems``) is a ConfigError instead of a warning.
    connect_timeout_s : float
        Seconds to wait for the Dask scheduler.
    no_worker_timeout_s : float
        Seconds a Dask run waits with no worker connected (and no task finishing) before
        it stops (RunFailure, exit 1; the finished shards are kept, a rerun resumes).
    overwrite : bool
        Replace a corpus of another config in the output folder (refused otherwise).
    """

    workers: int = 1
    backend: str = "joblib"
    scheduler: str | None = None
    force: bool = False
    progress: bool | None = None
    strict: bool = False
    connect_timeout_s: float = 10.0
    no_worker_timeout_s: float = 600.0
    overwrite: bool = False
