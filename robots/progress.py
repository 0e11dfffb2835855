"""Progress that suits where it runs: a tqdm bar on a terminal; elsewhere (stderr redirected
to a log file, CI) a plain line at each tenth of the work, never carriage-return updates."""

from __future__ import annotations

import sys
import time

#: off a terminal, a line at each 1/LINES of the work
LINES = 10


class LineProgress:
    """The part of tqdm's interface the jobs use (``update``, ``set_postfix_str``,
    ``close``), written as whole lines to ``stream``: one at each tenth of ``total``."""

    def __init__(self, total: int, unit: str, desc: str, stream=None):
        self.total, self.unit, self.desc = max(int(total), 0), unit, desc
        self.stream = sys.stderr if stream is None else stream
        self.n, self.postfix = 0, ""
        self._next = 1
        self._t0 = time.perf_counter()

    def update(self, n: int = 1) -> None:
        self.n += n
        if not self.total:
            return
        while self._next <= LINES and self.n * LINES >= self._next * self.total:
            self._next += 1
            self._line()

    def set_postfix_str(self, text: str, refresh: bool = True) -> None:
        self.postfix = text

    def _line(self) -> None:
        wall = time.perf_counter() - self._t0
        tail = f", {self.postfix}" if self.postfix else ""
        print(f"{self.desc}: {self.n}/{self.total} {self.unit}s, {wall:.1f} s{tail}",
              file=self.stream, flush=True)

    def close(self) -> None:
        """Nothing to clear: every line written is whole."""


def progress_bar(total: int, unit: str, desc: str, stream=None, **tqdm_options):
    """A tqdm bar when ``stream`` (default stderr) is a terminal, else a
    :class:`LineProgress`."""
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm import tqdm

        return tqdm(total=total, unit=unit, desc=desc, file=stream, **tqdm_options)
    return LineProgress(total, unit, desc, stream)
