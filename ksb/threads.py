"""How many threads a run uses: the CPUs this process may run on, or ``--threads N``.

A batch system gives a job some of a node's CPUs (Slurm's
``--cpus-per-task``) and pins the job to them; :func:`available` counts
those (``os.sched_getaffinity``), never the node's total
(``os.cpu_count()``), so a task does not start more threads than it has
CPUs.  :func:`limit` makes the work inside it follow a thread count:

* scipy.fft: the library's large transforms (simulation, scale space)
  take ``workers=``:func:`workers` (outside :func:`limit`, every available
  CPU); small ones (a PSF stamp) use one;
* BLAS (numpy's OpenBLAS, or MKL): through threadpoolctl when it is
  installed; without it, through the environment variables
  (``OMP_NUM_THREADS``, ``OPENBLAS_NUM_THREADS``, ``MKL_NUM_THREADS``) that
  :func:`preset_environment` sets before numpy is first imported, which the
  console scripts do (``ksb.cli`` is imported before numpy).

Thread counts change no result: an FFT of several workers splits the
independent one-dimensional transforms among them, each computed as by one.

This module imports neither numpy nor scipy at import time (see
:func:`preset_environment`).
"""

import contextlib
import os
import sys

#: the environment variables of the BLAS/OpenMP thread pools behind numpy
BLAS_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def available():
    """The number of CPUs this process may run on (its affinity mask).

    Where the platform has no affinity mask (macOS), the number of CPUs.
    """
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux: no affinity mask to honour
        return os.cpu_count() or 1


_current = []


def workers():
    """The FFT workers to use now: the innermost :func:`limit`, else :func:`available`."""
    return _current[-1] if _current else available()


def from_argv(argv):
    """The N of ``--threads N`` or ``--threads=N`` in ``argv``, or None."""
    for j, a in enumerate(argv):
        text = None
        if a == "--threads" and j + 1 < len(argv):
            text = argv[j + 1]
        elif a.startswith("--threads="):
            text = a.split("=", 1)[1]
        if text is not None:
            try:
                n = int(text)
            except ValueError:
                return None  # the option parser will say what is wrong
            return n if n >= 1 else None
    return None


def preset_environment(argv=None):
    """Set the BLAS thread variables before numpy is imported.

    To ``--threads N`` when ``argv`` (default ``sys.argv``) has it, which
    beats the environment; otherwise to :func:`available`, unless they are
    set already.  Does nothing once numpy is imported (its BLAS has read
    them).
    """
    if "numpy" in sys.modules:
        return
    n = from_argv(sys.argv[1:] if argv is None else argv)
    for var in BLAS_VARIABLES:
        if n is not None:
            os.environ[var] = str(n)
        else:
            os.environ.setdefault(var, str(available()))


def blas_control():
    """How BLAS threads are limited here: "threadpoolctl" or "environment"."""
    try:
        import threadpoolctl  # noqa: F401
    except ImportError:
        return "environment"
    return "threadpoolctl"


@contextlib.contextmanager
def limit(n):
    """Run the block with ``n`` threads for the FFTs (:func:`workers`) and, with
    threadpoolctl, BLAS.  Imports no numerical library (a tool's start-up
    stays light)."""
    with contextlib.ExitStack() as stack:
        _current.append(int(n))
        stack.callback(_current.pop)
        try:
            from threadpoolctl import threadpool_limits
        except ImportError:
            pass  # the environment variables set at start-up hold
        else:
            stack.enter_context(threadpool_limits(limits=int(n)))
        yield
