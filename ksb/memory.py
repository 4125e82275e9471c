"""Memory housekeeping: give the allocator's free pages back between stages.

numpy takes arrays of up to 32 MB from the C heap once a large array has
been freed (glibc raises its mmap threshold, and its trim threshold with
it), so the temporaries of one stage -- the PSF tables, the stamp batches
-- stay resident after they are freed, under the arrays of the next stage.
:func:`release` hands those pages back (glibc's ``malloc_trim``); it frees
nothing that is in use and is a no-op where the C library has no such call.
The peak resident memory of a tool is then the largest stage's, not the
sum of its stages' scratch (ksb-skymaker at 2048^2: 20-30 MB less).
"""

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
