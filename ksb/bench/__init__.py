"""The benchmarks (``make bench``, ``make bench-<tool>``): speed and accuracy against peers.

One module per tool, each with ``main(argv)``; ``bin/bench_<tool>.py`` is
its executable.  Not part of the analysis and not run in CI: they need the
``[test]`` extra (GalSim, sep), which they may import at module level, and
the repository's ``configs/`` (:data:`CONFIGS`).
"""

import os

#: the repository's configs/ directory (the benchmarks run from a checkout)
CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(
    os.path.abspath(__file__)))), "configs")


def one_core():
    """No threaded BLAS/OpenMP behind numpy: call before numpy is first imported."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
