"""The layout of the SkyMaker grid (Erben et al. 2001, sect. 6; ``make grid``).

A field is a directory ``GRID/psf<P>/s<K>/<I>/`` (image.fits, peaks.fits,
shapes.fits, psf.fits, shear.fits, shear.json), made from the catalogue
``GRID/cat/s<K>/<I>/cat.fits``, which all PSFs share.  P = 1..8, K = 1..7
(the shears of Erben et al. 2001, table 3), I = 1..N and, for ring pairs,
``<I>r``.  The catalogue's header holds the applied shear (G1, G2, written by
ksb-stuff): the one record of the true shear that the table reads.

A step of the grid that fails writes its directory's ``failed.json`` (one
JSON line: the tool, its exit status, its one-line error; the tool frame
writes it, ``KSB_FAILURE_FILE``), and every step that runs first removes
it: a field has *finished* when it has its ``shear.json`` and no failure
record, *failed* when it (or its catalogue) has a record, and is *missing*
otherwise (not run yet, or stopped: interrupted, cancelled, killed).
:func:`field_status` says which; make table and the cluster front end
(:mod:`ksb.experiments.slurm`) use it to leave out, and to rerun, exactly
the fields that did not finish.
"""

import glob
import json
import os
import sys
import time
from dataclasses import dataclass

import fitsio

from ..errors import InputError


def field_dir(grid, p, k, i):
    """The directory of field I of PSF P and shear K."""
    return os.path.join(grid, f"psf{p}", f"s{k}", str(i))


def field_name(p, k, i):
    """A field's name, its path in the grid: ``psf<P>/s<K>/<I>``."""
    return f"psf{p}/s{k}/{i}"


def catalogue_path(grid, k, i):
    """The ksb-stuff catalogue of realisation I of shear K (shared by all PSFs)."""
    return os.path.join(grid, "cat", f"s{k}", str(i), "cat.fits")


def catalogue_shear(path):
    """(g1, g2) applied to a ksb-stuff catalogue: its header cards G1, G2."""
    if not os.path.exists(path):
        raise InputError("no such file (the catalogue holds the true shear)", path)
    try:
        header = fitsio.read_header(path, 1)
    except (OSError, ValueError):
        raise InputError("has no table in HDU 1: not a ksb-stuff catalogue", path) from None
    if "G1" not in header or "G2" not in header:
        raise InputError("no G1/G2 header cards: not a ksb-stuff catalogue", path)
    return float(header["G1"]), float(header["G2"])


@dataclass
class FieldStatus:
    """Where a field of the grid stands (:func:`field_status`).

    Attributes
    ----------
    p, k, i : str
        Its PSF, shear and realisation.
    state : str
        "finished", "failed" or "missing".
    step, status, error : str, int, str
        Of a failed field: the tool that failed, its exit status, its one-line
        error ("" and 0 otherwise).
    """

    p: str
    k: str
    i: str
    state: str
    step: str = ""
    status: int = 0
    error: str = ""

    @property
    def name(self):
        return field_name(self.p, self.k, self.i)

    @property
    def reason(self):
        """The error without its leading file name (the same problem reads the
        same in every field)."""
        head, sep, rest = self.error.partition(": ")
        return rest if sep and ("/" in head or head.endswith(".fits")) else self.error


def read_failure(directory, name="failed.json"):
    """The failure record in ``directory`` as a dict (step, status, error), or None."""
    try:
        with open(os.path.join(directory, name)) as fh:
            text = fh.read().strip()
    except OSError:
        return None
    try:
        rec = json.loads(text.splitlines()[-1])
        return {"step": str(rec["step"]), "status": int(rec["status"]),
                "error": str(rec["error"])}
    except (ValueError, IndexError, KeyError, TypeError):
        return {"step": "?", "status": 0, "error": f"unreadable failure record: {text[:80]}"}


def field_status(grid, p, k, i, tag=""):
    """The :class:`FieldStatus` of field (P, K, I); ``tag`` a ksb-shear variant.

    A variant's field finishes with its ``shear_TAG.json``; it fails by its
    own record ``failed_TAG.json`` or by any of the field's chain.
    """
    d = field_dir(grid, p, k, i)
    sfx = f"_{tag}" if tag else ""
    records = [(d, f"failed{sfx}.json")] if tag else []
    records += [(d, "failed.json"), (os.path.dirname(catalogue_path(grid, k, i)), "failed.json")]
    for where, name in records:
        rec = read_failure(where, name)
        if rec is not None:
            return FieldStatus(str(p), str(k), str(i), "failed", **rec)
    if os.path.exists(os.path.join(d, f"shear{sfx}.json")):
        return FieldStatus(str(p), str(k), str(i), "finished")
    return FieldStatus(str(p), str(k), str(i), "missing")


def grid_status(grid, psfs, shears, reals, tag=""):
    """[:class:`FieldStatus`] of every field, PSFs outermost, then shears, then images."""
    return [field_status(grid, p, k, i, tag) for p in psfs for k in shears for i in reals]


def summarize(statuses, limit=10):
    """What was left out of a grid, in one line: how many fields failed at
    which step and why, how many did not finish, and up to ``limit`` of
    their names.  "" when every field finished.

    Parameters
    ----------
    statuses : list of FieldStatus
        Every field of the grid (:func:`grid_status`).
    """
    out = [s for s in statuses if s.state != "finished"]
    if not out:
        return ""
    groups = {}
    for s in out:
        key = (s.step, s.reason) if s.state == "failed" else ("", "")
        groups.setdefault(key, []).append(s)
    parts = []
    for (step, reason), ss in sorted(groups.items(), key=lambda kv: (not kv[0][0], -len(kv[1]))):
        parts.append(f"{len(ss)} failed at {step} ({reason})" if step else
                     f"{len(ss)} did not finish (not run, or stopped)")
    names = ", ".join(s.name for s in out[:limit])
    more = f" and {len(out) - limit} more" if len(out) > limit else ""
    return (f"{len(out)} of {len(statuses)} fields left out: {'; '.join(parts)}: "
            f"{names}{more}")


def true_shear(grid, k, reals):
    """(g1, g2) of shear K from the catalogues of its realisations ``reals``.

    Raises
    ------
    InputError
        When a catalogue is missing or the realisations disagree.
    """
    shears = {i: catalogue_shear(catalogue_path(grid, k, i)) for i in reals}
    first = shears[reals[0]]
    for i, g in shears.items():
        if g != first:
            raise InputError(f"applied shear {g} differs from {first} of realisation "
                             f"{reals[0]}", catalogue_path(grid, k, i))
    return first


def report_progress(grid, total):
    """One line on stderr: fields done (their shear.json), time elapsed and left.

    The start time is ``GRID/.started`` (written by the Makefile); without it
    the clock starts now.
    """
    done = len(glob.glob(os.path.join(grid, "psf*", "s*", "*", "shear.json")))
    try:
        with open(os.path.join(grid, ".started")) as fh:
            t0 = float(fh.read().strip())
    except (OSError, ValueError):
        t0 = time.time()
    elapsed = time.time() - t0
    left = elapsed / done * (total - done) if done else float("nan")
    print(f"grid: {done}/{total} fields done, {elapsed / 60:.1f} min elapsed, "
          f"~{left / 60:.1f} min left", file=sys.stderr)
