"""Exceptions, and when to raise which.

A guide for contributors (after GalSim's ``errors.py``):

* :class:`InputError` -- something the *user* gave us is wrong: a file that is
  missing or not FITS, a table without a required column, an image of the
  wrong dimension, an empty table where rows are needed, an all-NaN image,
  too few stars for the PSF fit.  The CLI turns it into one line,
  ``TOOL: error: FILE: problem``, and exit status 2.  Always name the file
  (or the option) and say what would fix it.
* :class:`ConfigError` -- a bad configuration value or key (YAML or command
  line).  Also exit status 2.  A subclass of :class:`InputError`.
* Per-object failures (a centroid that does not converge, a box off the image
  edge) are *never* exceptions: they are NaN values plus a bit in the
  ``flags`` column (:mod:`ksb.flags`), and the row is kept.
* Anything else is a bug.  The CLI reports it in one line with exit status 1;
  set ``KSB_DEBUG=1`` to see the traceback.
"""


class KsbError(Exception):
    """Base class of all errors raised on purpose by ksb."""


class InputError(KsbError):
    """Bad user input (file, table, image, option).  CLI exit status 2.

    Parameters
    ----------
    problem : str
        What is wrong, phrased so that the user knows what to fix.
    source : str, optional
        The file (or option) at fault; printed before the problem.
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


class ConfigError(InputError):
    """Bad configuration key or value (YAML file or command line)."""
