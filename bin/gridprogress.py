#!/usr/bin/env python
"""Progress of a make grid on stderr: fields done, elapsed, time left.

usage: gridprogress.py GRID TOTAL   (called by the Makefile after each field)
"""

import glob
import os
import sys
import time


def main(argv=None):
    grid, total = (argv or sys.argv[1:])[:2]
    total = int(total)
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
    return 0


if __name__ == "__main__":
    sys.exit(main())
