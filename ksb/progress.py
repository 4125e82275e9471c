"""Messages and progress for people, on stderr (stdout stays clean for data).

On a terminal: a progress line that overwrites itself, and the tools'
messages as ``TOOL: message``.  Off a terminal (a batch job's log, a pipe):
no progress bar but timestamped start and end lines,
``2026-01-31T12:00:00 TOOL: end 4.2 s: ...``, so that a task's log says
what ran when (:class:`RunLog`).  ``quiet``
silences everything; ``verbose`` adds progress lines off a terminal.
"""

import sys
import time

#: seconds between progress lines off a terminal (verbose only)
BATCH_INTERVAL = 30.0

_state = {"verbose": False}


def set_verbose(verbose):
    """Whether :class:`Progress` writes timestamped lines off a terminal."""
    _state["verbose"] = bool(verbose)


def is_terminal(stream=None):
    """Whether ``stream`` (default stderr) is a terminal."""
    stream = sys.stderr if stream is None else stream
    return bool(getattr(stream, "isatty", lambda: False)())


def timestamp(t=None):
    """Local time in ISO 8601 to the second: ``2026-01-31T12:00:00``."""
    return time.strftime("%Y-%m-%dT%H:%M:%S", time.localtime(t))


class Progress:
    """``with Progress(n, "measure") as p: ... p.update(k)``.

    On a terminal, prints ``measure: 1200/5000 (24%) 3.1 s, ~9.8 s left`` at
    most every ``interval`` seconds, overwriting the line.  Off a terminal,
    with :func:`set_verbose`, the same as a timestamped line every
    :data:`BATCH_INTERVAL` seconds; otherwise nothing.
    """

    def __init__(self, total, label, quiet=False, interval=0.5, stream=None):
        self.total = int(total)
        self.label = label
        self.stream = stream if stream is not None else sys.stderr
        tty = is_terminal(self.stream)
        self.enabled = (not quiet) and tty
        self.lines = (not quiet) and (not tty) and _state["verbose"]
        self.interval = interval if tty else BATCH_INTERVAL
        self.done = 0
        self._t0 = time.monotonic()
        self._last = self._t0 if self.lines else 0.0

    def __enter__(self):
        return self

    def _text(self, now):
        el = now - self._t0
        frac = self.done / self.total if self.total else 1.0
        left = el / frac - el if frac > 0 else float("nan")
        return (f"{self.label}: {self.done}/{self.total} ({100 * frac:.0f}%) "
                f"{el:.1f} s, ~{left:.1f} s left")

    def update(self, n=1):
        self.done += n
        now = time.monotonic()
        if self.enabled and (now - self._last >= self.interval or self.done >= self.total):
            self._last = now
            self.stream.write(f"\r{self._text(now)}  ")
            self.stream.flush()
        elif self.lines and now - self._last >= self.interval:
            self._last = now
            self.stream.write(f"{timestamp()} {self._text(now)}\n")
            self.stream.flush()

    def __exit__(self, *exc):
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()
        return False


class RunLog:
    """The messages of one run of a tool: a start line, messages, an end line.

    ``quiet``: nothing.  On a terminal: each message as ``TOOL: message``
    when it comes (with ``verbose`` also the start and end lines).  Off a
    terminal, when the run ends: a timestamped start line (at its own time:
    what was read and written, the threads) and an end line that gives the
    wall time and the messages (the tool's counts),
    ``TOOL: end 4.2 s: 1234 objects measured ...``.  With ``verbose`` the
    start line and each message are written as they come.

    A run that fails on bad input writes only its one-line error: bad
    input is one line (with ``verbose`` the messages came before it); a
    run that fails otherwise (a bug) also writes the messages held.  One
    that is interrupted (Ctrl-C, SIGTERM from a batch system) also writes
    its start line, so that a
    cancelled task's log says what it was doing.

    Parameters
    ----------
    name : str
        The tool's name, the prefix of every line.
    quiet, verbose : bool
    stream : file, optional
        Default stderr.
    """

    def __init__(self, name, quiet=False, verbose=False, stream=None):
        self.name = name
        self.stream = stream if stream is not None else sys.stderr
        self.quiet = quiet
        self.verbose = verbose and not quiet
        self.batch = not is_terminal(self.stream)
        self.held = []
        self._start = None   # (time, text) of a start line not yet written
        self._t0 = time.monotonic()

    def _write(self, message, t=None):
        prefix = f"{timestamp(t)} " if self.batch else ""
        print(f"{prefix}{self.name}: {message}", file=self.stream)
        self.stream.flush()

    def start(self, message):
        """The start line: what the run reads and writes."""
        self._t0 = time.monotonic()
        if self.quiet or not (self.batch or self.verbose):
            return
        if self.verbose:
            self._write(f"start {message}")
        else:
            self._start = (time.time(), f"start {message}")

    def _write_start(self):
        if self._start is not None:
            t, text = self._start
            self._start = None
            self._write(text, t)

    def message(self, message):
        """A message: its counts, a warning."""
        if self.quiet:
            return
        if self.batch and not self.verbose:
            self.held.append(message)
        else:
            self._write(message)

    def flush(self, start=False):
        """Write the held messages (before an error line); with ``start``
        (an interrupted run) the start line first."""
        if start:
            self._write_start()
        self._start = None
        held, self.held = self.held, []
        for m in held:
            self._write(m)

    def end(self):
        """The start line if not yet written, and the end line: wall time and
        the held messages."""
        if self.quiet or not (self.batch or self.verbose):
            return
        self._write_start()
        text = f"end {time.monotonic() - self._t0:.1f} s"
        if self.held:
            text += ": " + "; ".join(self.held)
            self.held = []
        self._write(text)


def log(message, quiet=False):
    """One line for people on stderr (never stdout)."""
    if not quiet:
        print(message, file=sys.stderr)
