"""DS9 region files, so that users can look at what a tool found.

Text formatting only (the CLI writes the file).  Coordinates are DS9
``image`` coordinates, which are the 1-based FITS pixel coordinates of our
tables (the centre of the first pixel is (1, 1)): no conversion.
"""

import numpy as np


def circles(x, y, radius, labels=None, flagged=None, color="green", flag_color="red"):
    """A DS9 region file: one circle per object.

    Parameters
    ----------
    x, y : array_like
        1-based FITS pixel coordinates.
    radius : array_like or float
        Circle radii (pixels).
    labels : sequence of str, optional
        Text shown next to each circle.
    flagged : array_like of bool, optional
        Objects drawn in ``flag_color`` instead of ``color``.

    Returns
    -------
    str
    """
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    r = np.broadcast_to(np.asarray(radius, dtype=float), x.shape)
    bad = np.zeros(x.shape, bool) if flagged is None else np.asarray(flagged, dtype=bool)
    lines = ["# Region file format: DS9 version 4.1",
             (f"global color={color} dashlist=8 3 width=1 font=\"helvetica 9 normal roman\" "
             "select=1 highlite=1 dash=0 fixed=0 edit=1 move=1 delete=1 include=1 source=1"),
             "image"]
    for k in range(len(x)):
        extra = []
        if bad[k]:
            extra.append(f"color={flag_color}")
        if labels is not None:
            extra.append(f"text={{{labels[k]}}}")
        tail = (" # " + " ".join(extra)) if extra else ""
        lines.append(f"circle({x[k]:.3f},{y[k]:.3f},{r[k]:.3f}){tail}")
    return "\n".join(lines) + "\n"
