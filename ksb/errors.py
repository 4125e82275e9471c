"""Exceptions, and when to raise which.

A guide for contributors (after GalSim's ``errors.py``).  Every exception
ksb raises on purpose derives from :class:`KsbError`, and also from the
built-in exception a Python user would expect (``except ValueError`` catches
:class:`KsbValueError`), so library callers need not know our names:

* :class:`KsbValueError` -- a value given to a library function is invalid:
  an option out of its range, a shear with ``|g| >= 1``, an array of the
  wrong shape, a model without the part that was asked for.  Name the
  parameter in ``source`` (``"g1, g2"``) and say what would be valid.
* :class:`InputError` -- something the *user* gave us is wrong: a file that
  is missing or not FITS, a table without a required column, an image of
  the wrong dimension, an empty table where rows are needed, an all-NaN
  image, too few stars for the PSF fit.  Always name the file (or the
  option) in ``source`` and say what would fix it.  A
  :class:`KsbValueError`.
* :class:`ConfigError` -- a bad configuration key or value (YAML file,
  command line, or a config dataclass built in Python).  An
  :class:`InputError`.
* Per-object failures (a centroid that does not converge, a box off the
  image edge) are *never* exceptions: they are NaN values plus a bit in the
  ``flags`` column (:mod:`ksb.flags`), and the row is kept.

The CLI (:mod:`ksb.cli.common`) turns every :class:`KsbError` into one line,
``TOOL: error: SOURCE: problem``, and exit status 2.  Anything else is a
bug: one line with exit status 1 (``KSB_DEBUG=1`` shows the traceback).
"""


class KsbError(Exception):
    """Base class of all errors raised on purpose by ksb.

    Parameters
    ----------
    problem : str
        What is wrong, phrased so that the user knows what to fix.
    source : str, optional
        The file, option or parameter at fault; printed before the problem.
    """

    def __init__(self, problem, source=None):
        self.problem = str(problem)
        self.source = None if source is None else str(source)
        super().__init__(self.message)

    @property
    def message(self):
        if self.source:
            return f"{self.source}: {self.problem}"
        return self.problem


class KsbValueError(KsbError, ValueError):
    """An invalid value given to a library function (also a ``ValueError``)."""


class InputError(KsbValueError):
    """Bad user input (file, table, image, option).  CLI exit status 2."""


class ConfigError(InputError):
    """Bad configuration key or value (YAML file, command line, config object)."""
