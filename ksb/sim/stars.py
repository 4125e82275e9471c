"""The internal star field, drawn from star counts (Erben et al. 2001, appendix).

"Stars are simulated within SkyMaker, assuming a constant slope of the
logarithm of differential number counts of 0.3 per magnitude interval, and
a total sky density of 42000 per sq.degree down to I = 25."  So the number
brighter than m is ``N(<m) = density * 10^(slope (m - mag_faint))`` per
square degree, and the stars between ``mag_bright`` and ``mag_faint`` are a
Poisson draw of that, uniformly spread over the region.
"""

import numpy as np


def star_field(rng, region, pixscale, density=42000.0, slope=0.3, mag_bright=15.0,
               mag_faint=25.0):
    """Positions and magnitudes of a random star field.

    Parameters
    ----------
    rng : numpy.random.Generator
    region : (x0, x1, y0, y1)
        Rectangle (pixels) over which stars are spread uniformly.
    pixscale : float
        Arcsec per pixel.
    density : float
        Stars per square degree brighter than ``mag_faint``.
    slope : float
        d log10 N / dm of the differential counts.
    mag_bright, mag_faint : float
        Magnitude range.

    Returns
    -------
    x, y, mag : ndarrays
    """
    x0, x1, y0, y1 = region
    area = (x1 - x0) * (y1 - y0) * (pixscale / 3600.0) ** 2
    frac = 1.0 - 10.0 ** (slope * (mag_bright - mag_faint))
    mean = density * area * max(frac, 0.0) if mag_faint > mag_bright else 0.0
    n = int(rng.poisson(mean)) if mean > 0 else 0
    # inverse CDF of N(<m) on [mag_bright, mag_faint]
    lo = 10.0 ** (slope * (mag_bright - mag_faint))
    u = rng.uniform(lo, 1.0, n)
    mag = mag_faint + np.log10(u) / slope
    x = rng.uniform(x0, x1, n)
    y = rng.uniform(y0, y1, n)
    return x, y, mag
