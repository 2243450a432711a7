"""A progress bar on stderr for long commands (stdout carries data only).

On a terminal the bar is redrawn in place; elsewhere (logs, CI) a line is
written at most every ``interval`` seconds and at the end, so a log stays
short.  ``-q`` turns it off.
"""

import sys
import time

__all__ = ["Progress"]


class Progress:
    """Draw ``label [#####-----] done/total rate ETA`` on stderr.

    Parameters
    ----------
    total : int
    label : str
    enabled : bool
    stream : file, optional
        Default ``sys.stderr``.
    interval : float
        Seconds between lines when the stream is not a terminal.
    """

    def __init__(self, total, label="", *, enabled=True, stream=None, interval=5.0):
        self.total = max(int(total), 0)
        self.label = label
        self.enabled = enabled and self.total > 0
        self.stream = stream or sys.stderr
        self.interval = interval
        self.t0 = time.perf_counter()
        self._last = -1e9
        self._start_done = None
        self._done = 0
        try:
            self.tty = self.stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False

    def text(self, done):
        """The bar's text for ``done`` items."""
        width = 24
        frac = min(max(done / self.total, 0.0), 1.0) if self.total else 1.0
        fill = int(round(frac * width))
        elapsed = time.perf_counter() - self.t0
        first = self._start_done or 0
        rate = (done - first) / elapsed if elapsed > 0 else 0.0
        eta = (self.total - done) / rate if rate > 0 else float("nan")
        eta_txt = f"ETA {eta:4.0f} s" if eta == eta else "ETA    ? s"
        return (f"{self.label} [{'#' * fill}{'-' * (width - fill)}] {done}/{self.total} "
                f"{rate:5.1f}/s {eta_txt}")

    def write(self, message):
        """Print a message line on the stream without breaking the bar."""
        if self.tty and self.enabled and self._start_done is not None:
            self.stream.write("\r\033[K" + message + "\n")
            self.stream.write(self.text(self._done))
        else:
            self.stream.write(message + "\n")
        self.stream.flush()

    def update(self, done):
        """Show that ``done`` items are finished."""
        self._done = done
        if not self.enabled:
            return
        if self._start_done is None:
            self._start_done = done if done < self.total else 0
        now = time.perf_counter()
        final = done >= self.total
        if self.tty:
            self.stream.write("\r" + self.text(done) + ("\n" if final else ""))
            self.stream.flush()
        elif final or now - self._last >= self.interval:
            self.stream.write(self.text(done) + "\n")
            self.stream.flush()
            self._last = now
