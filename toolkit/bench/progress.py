"""A small progress line on standard error for long jobs (bench, batch preparation).

Drawn only when standard error is a terminal and logging is not quietened; otherwise each
step is logged at INFO level, so CI logs stay readable.
"""

from __future__ import annotations

import logging
import sys
import time
from types import TracebackType

__all__ = ["Progress"]

log = logging.getLogger(__name__)


class Progress:
    """Count finished steps of a job of known size.

    Parameters
    ----------
    total : int
        Number of steps.
    label : str
        What is being done ("matching", "preparing").
    enabled : bool, optional
        Draw the bar; by default when standard error is a terminal.
    """

    def __init__(self, total: int, label: str, enabled: bool | None = None) -> None:
        self.total = max(int(total), 0)
        self.label = label
        self.done = 0
        self.start = time.perf_counter()
        quiet = logging.getLogger("hiercorr").getEffectiveLevel() > logging.WARNING
        self.enabled = (sys.stderr.isatty() and not quiet) if enabled is None else enabled

    def __enter__(self) -> "Progress":
        self._draw()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()

    def advance(self, what: str = "") -> None:
        """Record one finished step (``what`` names it in the log)."""
        self.done += 1
        log.info("%s %d/%d %s", self.label, self.done, self.total, what)
        self._draw()

    def _draw(self) -> None:
        if not self.enabled or self.total == 0:
            return
        width = 30
        filled = int(width * self.done / self.total)
        elapsed = time.perf_counter() - self.start
        eta = elapsed / self.done * (self.total - self.done) if self.done else float("nan")
        sys.stderr.write(
            f"\r{self.label:12s} [{'#' * filled}{'.' * (width - filled)}] {self.done}/{self.total}"
            f"  {elapsed:6.0f} s elapsed, ~{eta:4.0f} s left"
        )
        sys.stderr.flush()
