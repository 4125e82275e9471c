"""Progress on stderr for long runs: only when stderr is a terminal.

stdout stays clean for data; ``-q`` (``quiet=True``) silences everything.
"""

import sys
import time


class Progress:
    """``with Progress(n, "measure") as p: ... p.update(k)``.

    Prints ``measure: 1200/5000 (24%) 3.1 s, ~9.8 s left`` at most every
    ``interval`` seconds, overwriting the line.
    """

    def __init__(self, total, label, quiet=False, interval=0.5, stream=None):
        self.total = int(total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = (not quiet) and getattr(self.stream, "isatty", lambda: False)()
        self.interval = interval
        self.done = 0
        self._t0 = time.monotonic()
        self._last = 0.0

    def __enter__(self):
        return self

    def update(self, n=1):
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last >= self.interval or self.done >= self.total):
            self._last = now
            el = now - self._t0
            frac = self.done / self.total if self.total else 1.0
            left = el / frac - el if frac > 0 else float("nan")
            self.stream.write(f"\r{self.label}: {self.done}/{self.total} ({100 * frac:.0f}%) "
                              f"{el:.1f} s, ~{left:.1f} s left  ")
            self.stream.flush()

    def __exit__(self, *exc):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        return False


def log(message, quiet=False):
    """One line for people on stderr (never stdout)."""
    if not quiet:
        print(message, file=sys.stderr)
