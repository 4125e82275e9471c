"""The accounting of make bench-scaling: one process's own peak memory, and the checks."""

import sys

import numpy as np

from ksb.bench.scaling import check_memory, check_time, run, time_growth

ALLOCATE = "import numpy as np; a = np.ones(({mb} << 20) // 8); print(a.sum())"


def test_peak_memory_is_the_child_process_own():
    # a child that touches 120 MB, then one that touches almost nothing: each
    # gets its own figure (RUSAGE_CHILDREN would report the larger for both),
    # and neither includes this process's own (ballast: 150 MB here)
    ballast = np.ones(150 << 17)
    wall, cpu, big = run([sys.executable, "-c", ALLOCATE.format(mb=120)])
    _, _, small = run([sys.executable, "-c", ALLOCATE.format(mb=1)])
    assert 120 << 20 <= big < (120 << 20) + (100 << 20)
    assert small < 100 << 20
    assert wall > 0 and cpu > 0
    assert ballast.sum() > 0


def test_time_and_memory_checks():
    sizes = [1024, 2048, 4096, 8192]
    npix = np.array(sizes, float) ** 2
    nlogn = npix * np.log(npix)
    assert np.allclose(time_growth(sizes, 3 * nlogn), 1.0)
    assert check_time(sizes, 1e-7 * nlogn)
    assert check_time(sizes, 1e-7 * npix)           # linear: faster than N log N
    assert not check_time(sizes, 1e-12 * npix ** 1.5)
    image = 4 * npix
    assert check_memory(sizes, [50 * image[0], 30 * image[1], 9 * image[2], 9.9 * image[3]])
    assert not check_memory(sizes, [image[0], image[1], 9 * image[2], 11 * image[3]])
