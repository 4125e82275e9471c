"""Memory: how much a run may take (refusing one that would take more), and giving
the allocator's free pages back between stages.

**Limits.**  A run that needs more memory than the machine has does not
fail at once: it works for seconds or minutes, then dies with
``MemoryError`` (exit 1) or is killed by the kernel, leaving the user to
guess why.  Each tool instead
estimates what it will need from its inputs *before* allocating (the image
size from its header, the rows of a table, the options) and refuses, with
exit status 2, a run whose estimate exceeds the limit:

    ksb-skymaker: error: --nx, --ny: a 200000 x 200000 image needs about
    2.2e+03 GB of memory, more than the limit 24 GB (--max-memory)

The limit is the tool frame's ``--max-memory GB`` (:mod:`ksb.cli.common`),
by default the memory of this machine or of the process's control group (a
batch job's allocation), whichever is smaller.  The estimates are a little
generous (measured peak use plus a margin); they guard against the
impossible, not against a run that merely fills the machine.

The library functions call :func:`require` at the same points, so the
Python API refuses the impossible too (under the default limit, or the one
:func:`limit` sets).

**Housekeeping.**  numpy takes arrays of up to 32 MB from the C heap once a large array has
been freed (glibc raises its mmap threshold, and its trim threshold with
it), so the temporaries of one stage -- the PSF tables, the stamp batches
-- stay resident after they are freed, under the arrays of the next stage.
:func:`release` hands those pages back (glibc's ``malloc_trim``); it frees
nothing that is in use and is a no-op where the C library has no such call.
The peak resident memory of a tool is then the largest stage's, not the
sum of its stages' scratch (ksb-skymaker at 2048^2: 20-30 MB less).
"""

import contextlib
import os

from .errors import InputError

GB = 1e9

_limit = None  # bytes, or None: the machine's memory


def _cgroup_limit():
    """The control group's memory limit in bytes (cgroup v2 or v1), or None."""
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path) as fh:
                text = fh.read().strip()
        except OSError:
            continue
        if text.isdigit() and int(text) < 1 << 60:
            return int(text)
    return None


def available():
    """The memory this process may use, in bytes: the machine's physical memory,
    or its control group's limit when that is smaller."""
    try:
        phys = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, AttributeError):
        phys = 16 * 1024**3
    cg = _cgroup_limit()
    return min(phys, cg) if cg else phys


def current():
    """The limit in force, in bytes."""
    return available() if _limit is None else _limit


@contextlib.contextmanager
def limit(nbytes):
    """Set the limit (bytes; None: the machine's memory) inside the block."""
    global _limit
    old, _limit = _limit, (None if nbytes is None else float(nbytes))
    try:
        yield
    finally:
        _limit = old


# Bytes per unit of each tool's work, measured as peak resident memory on
# 2048^2 and 4096^2 fields (ksb 2026-12; a margin of ~1.3 added), for the
# estimates the tools check before they start:
#: ksb-findpeaks: per image pixel (the filter levels' FFTs); measured 47-61
FINDPEAKS_PER_PIXEL = 80
#: ksb-measure, ksb-psffit: per image pixel (image, padded copy, status, maps)
MEASURE_PER_PIXEL = 24
#: ksb-measure: per stamp pixel of one processing chunk (~25 float64 arrays)
MEASURE_PER_STAMP_PIXEL = 200
#: ksb-skymaker: per pixel of the image and its aureole margin; measured 45-66
SKYMAKER_PER_PIXEL = 80
#: ksb-skymaker: per cell of the pupil grid of the optical PSF (complex arrays);
#: measured 73 at psf.optics_size 1024
OPTICS_PER_CELL = 100
#: ksb-skymaker: per object drawn (catalogue rows and internal stars)
SKYMAKER_PER_OBJECT = 400
#: ksb-stuff: per galaxy drawn (before the magnitude cut); measured ~670
STUFF_PER_GALAXY = 1000
#: ksb-shear: per galaxy and neighbour of the k-nearest-neighbour weights
SHEAR_PER_NEIGHBOUR = 16
#: any table: per row read (all columns, float64)
PER_ROW = 2000
#: a Python process with numpy, scipy and fitsio loaded
BASE = 100e6


def text(nbytes):
    """``nbytes`` as GB for messages (two significant digits)."""
    return f"{nbytes / GB:.2g} GB"


def require(nbytes, what, source=None):
    """Raise :class:`~ksb.errors.InputError` naming ``source`` when ``what``
    (e.g. "a 200000 x 200000 image") needs more than the limit."""
    lim = current()
    if nbytes > lim:
        raise InputError(f"{what} needs about {text(nbytes)} of memory, more than the limit "
                         f"{text(lim)} (--max-memory GB)", source)


# -- housekeeping -------------------------------------------------------------------

_TRIM = None


def _trim():
    global _TRIM
    if _TRIM is None:
        import ctypes
        try:
            # the symbols already loaded into the process (the C library's)
            _TRIM = ctypes.CDLL(None).malloc_trim
            _TRIM.argtypes = [ctypes.c_size_t]
            _TRIM.restype = ctypes.c_int
        except (OSError, AttributeError):
            _TRIM = False
    return _TRIM


def release():
    """Return free heap memory to the operating system (best effort).

    Returns
    -------
    bool
        Whether the C library could do it.
    """
    trim = _trim()
    if not trim:
        return False
    trim(0)
    return True
