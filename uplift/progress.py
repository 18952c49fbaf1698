"""How far a run is, as it goes: a tqdm bar on a terminal, else a line every few seconds.

A run whose stderr is a file or a pipe (a cluster's log, ``nohup``) gets no bar, so it
would say nothing for a whole epoch; ``Progress`` then writes one plain line every
``interval_s`` seconds instead (``epoch 2/6: step 140/200, loss 0.1832, 1.43 steps/s``).
"""

from __future__ import annotations

import time
from collections.abc import Callable

from tqdm import tqdm

#: seconds between two progress lines when there is no bar
LINE_INTERVAL_S = 10.0


class Progress:
    """One task at a time (an epoch's steps, a validation's windows): ``start``, ``update``
    as it advances, ``close``.

    Parameters
    ----------
    bar : bool, draw a tqdm bar (a terminal)
    say : called with a progress line every `interval_s` seconds when there is no bar
        (None: silent)
    interval_s : float, seconds between lines (None: ``LINE_INTERVAL_S``)
    clock : the time source (seconds; tests pass their own)
    """

    def __init__(self, *, bar: bool, say: Callable[[str], None] | None = None,
                 interval_s: float | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.bar_enabled, self.say, self.clock = bar, say, clock
        self.interval_s = LINE_INTERVAL_S if interval_s is None else interval_s
        self.bar: tqdm | None = None
        self.desc, self.unit, self.total, self.done, self.initial = "", "", 0, 0, 0
        self.started = self.last_line = 0.0
        self.postfix = ""

    @property
    def active(self) -> bool:
        return bool(self.desc)

    def start(self, desc: str, total: int, unit: str = "step", initial: int = 0) -> None:
        """A new task of `total` units, `initial` of them done already."""
        self.close()
        self.desc, self.unit, self.total, self.done = desc, unit, total, initial
        self.initial = initial
        self.started = self.last_line = self.clock()
        self.postfix = ""
        if self.bar_enabled:
            self.bar = tqdm(total=total, initial=initial, desc=desc, unit=unit,
                            dynamic_ncols=True, leave=False)

    def update(self, n: int = 1, postfix: str = "") -> None:
        """`n` more units done; `postfix` (e.g. ``loss 0.1832``) shown beside them."""
        self.done += n
        self.postfix = postfix or self.postfix
        if self.bar is not None:
            self.bar.update(n)
            if postfix:
                self.bar.set_postfix_str(postfix)
            return
        now = self.clock()
        if self.say is not None and now - self.last_line >= self.interval_s:
            self.last_line = now
            self.say(self.line(now))

    def line(self, now: float) -> str:
        """``<desc>: <done>/<total> <unit>s[, <postfix>], <rate> <unit>s/s``."""
        rate = (self.done - self.initial) / (now - self.started) if now > self.started else 0.0
        extra = f", {self.postfix}" if self.postfix else ""
        return (f"{self.desc}: {self.done}/{self.total} {self.unit}s{extra}, "
                f"{rate:.2f} {self.unit}s/s")

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None
        self.desc = ""
