"""The PSF aureole: a universal r^-2 halo (Erben et al. 2001, appendix).

"A so-called 'aureole' is observed to dominate all optical instrumental
PSFs out to distances a few times the FWHM away from the centre ... it is
experimentally found to follow quite a 'universal' r^-2 profile (King,
1971).  The intensity appears fairly constant too, being close to 16th mag
per sq.arcsec for a 0th magnitude star."

So a fraction ``h(r) = A / r^2`` of an object's light lands in the pixel at
``r`` pixels from it, with ``A = 60^2 10^(-0.4 sb)`` (independent of the
pixel scale: the per-arcsec^2 fraction at 60" is ``A / 60^2``), out to
``radius`` pixels, tapered to zero over the last 10 % in radius (linear in
r^2, as SkyMaker).  The light comes out of the object's core: the kernel's
centre is ``1 - sum(h)``, so the total flux is unchanged.  The noise-free
image (with a margin of ``radius`` pixels, so that objects just outside the
frame shine in) is convolved with this kernel by FFT.
"""

import numpy as np

from .. import threads


def aureole_kernel(radius, sb=16.0):
    """The (2 radius + 1)^2 aureole kernel, unit sum.

    Parameters
    ----------
    radius : int
        Outer radius (pixels).
    sb : float
        Surface brightness (mag/arcsec^2) at 1' from a 0-mag star.
    """
    r = int(radius)
    amp = 3600.0 * 10.0 ** (-0.4 * sb)
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    r2 = (xx * xx + yy * yy).astype(float)
    rmax2 = float(r * r)
    rmed2 = 0.81 * rmax2
    with np.errstate(divide="ignore"):
        k = np.where(r2 > 0, amp / r2, 0.0)
    k *= np.clip((rmax2 - r2) / (rmax2 - rmed2), 0.0, 1.0)
    k[r, r] = 1.0 - k.sum()
    return k


def apply_aureole(image, kernel):
    """Convolve ``image`` with ``kernel`` (circularly, by FFT).

    Pixels closer than the kernel radius to an edge receive wrapped light:
    keep a margin of that radius around the region you use.
    """
    import scipy.fft as sfft
    ny, nx = image.shape
    r = kernel.shape[0] // 2
    sy, sx = sfft.next_fast_len(ny, real=True), sfft.next_fast_len(nx, real=True)
    pad = np.zeros((sy, sx))
    # kernel centred on pixel (0, 0), wrapped
    idx = np.arange(-r, r + 1)
    pad[np.ix_(idx % sy, idx % sx)] = kernel
    nw = threads.workers()
    spec = sfft.rfft2(image, s=(sy, sx), workers=nw) * sfft.rfft2(pad, workers=nw)
    return sfft.irfft2(spec, s=(sy, sx), workers=nw)[:ny, :nx]
