"""A small on-disk cache of derived tables.

Building the cosmology grid and the K-correction tables of a Stuff model
takes ~1.5 s, most of it importing astropy.cosmology and GalSim; the tables
depend only on a handful of model parameters, which a grid of catalogues
shares.  Entries are ``.npz`` files named by a hash of their key, in
``$KSB_CACHE`` (default ``~/.cache/ksb``); ``KSB_CACHE=off`` disables the
cache.  An entry is written atomically; one that cannot be read is rebuilt;
nothing here ever fails a run.
"""

import hashlib
import json
import os

import numpy as np

from .fits import atomic_output


def _directory():
    d = os.environ.get("KSB_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "ksb"))
    return None if d.lower() in ("off", "0", "no", "") else d


def source(name):
    """A key part for a named input: the name, plus size and mtime if it is a file."""
    if isinstance(name, str) and os.path.isfile(name):
        st = os.stat(name)
        return [os.path.abspath(name), st.st_size, st.st_mtime_ns]
    return name


def versions():
    """numpy's and scipy's versions: a key part for tables their routines compute
    (another version may round them differently)."""
    import scipy
    return [np.__version__, scipy.__version__]


def arrays(kind, key, build):
    """The arrays built by ``build()`` for ``key``, from the cache when present.

    Parameters
    ----------
    kind : str
        Family of entries (part of the file name).
    key : JSON-serialisable
        Everything the arrays depend on (include a version number).
    build : callable() -> dict of str -> ndarray

    Returns
    -------
    dict of str -> ndarray
    """
    d = _directory()
    digest = hashlib.sha256(json.dumps([kind, key], sort_keys=True,
                                       default=str).encode()).hexdigest()[:20]
    path = os.path.join(d, f"{kind}-{digest}.npz") if d else None
    if path and os.path.exists(path):
        try:
            with np.load(path, allow_pickle=False) as f:
                return {k: f[k] for k in f.files}
        except (OSError, ValueError, KeyError):
            pass  # unreadable: rebuild below
    out = build()
    if path:
        try:
            os.makedirs(d, exist_ok=True)
            with atomic_output(path) as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **out)  # a file handle: savez would append .npz to a name
        except OSError:
            pass  # a read-only home: no cache, no failure
    return out
