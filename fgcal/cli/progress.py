"""Progress of long CLI steps on stderr (unless --quiet): a tqdm bar when stderr is a terminal, else plain log
lines (``fgcal: detect 40/100 (40 %), 3.1 s``) for CI logs and pipes: the first after a stage has run for
:data:`FIRST_LINE_S`, then at most one every :data:`LINE_INTERVAL_S`, and a last one when a logged stage ends."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

#: a stage shorter than this [s] prints no log line; then one line at most every LINE_INTERVAL_S [s]
FIRST_LINE_S = 2.0
LINE_INTERVAL_S = 5.0


class StageProgress:
    """A callable ``(stage, done, total)`` that keeps one tqdm bar (or log-line state) per stage (detect, render,
    solve, ...)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.tty = sys.stderr.isatty()
        self._bars: dict = {}
        self._lines: dict[str, list[float]] = {}        # stage -> [start, last line] [s, perf_counter]

    def __call__(self, stage: str, done: int, total: int) -> None:
        if not self.enabled:
            return
        if not self.tty:
            self._log_line(stage, done, total)
            return
        from tqdm import tqdm

        bar = self._bars.get(stage)
        if bar is None:
            bar = self._bars[stage] = tqdm(total=total, desc=stage, unit="it", file=sys.stderr, leave=False)
        bar.total = max(bar.total or 0, total)
        bar.update(max(0, done - bar.n))

    def _log_line(self, stage: str, done: int, total: int) -> None:
        now = time.perf_counter()
        start, last = self._lines.setdefault(stage, [now, -1.0])
        finished = total > 0 and done >= total
        due = now - start >= FIRST_LINE_S and (last < 0 or now - last >= LINE_INTERVAL_S)
        if due or (finished and last >= 0):
            pct = f" ({100 * done / total:.0f} %)" if total else ""
            print(f"fgcal: {stage} {done}/{total}{pct}, {now - start:.1f} s", file=sys.stderr, flush=True)
            self._lines[stage][1] = now
        if finished:
            del self._lines[stage]

    def stage(self, name: str) -> Callable[[int, int], None]:
        return lambda done, total: self(name, done, total)

    def close(self) -> None:
        for bar in self._bars.values():
            bar.close()
        self._bars.clear()
        self._lines.clear()


def progress_for(args) -> StageProgress:  # noqa: ANN001 - argparse namespace
    return StageProgress(not getattr(args, "quiet", False))
