"""The Mexican-hat scale space of hfindpeaks (Erben et al. 2001, step 1).

The image is smoothed with the compensated filter of the paper's step 1
(sect. 5, eq. (18)),

    W_d(r) = 1 / (2 pi r_g^2) [exp(-r^2 / 2 r_g^2)
             - (1 / r_f^2) exp(-r^2 / 2 r_f^2 r_g^2)],

a Gaussian of sigma r_g minus one of sigma r_f r_g, both of unit integral,
so that int W_d = 0 and a constant sky does not enter.  Names here follow
IMCAT (hfindpeaks.c), which calls the filter radius ``rf`` (the paper's
r_g) and the ratio ``rfratio`` = 2 (the paper's r_f); we call it
``ratio``.  In Fourier space (k in radians per pixel, IMCAT's filters.c)

    T(k) = exp(-k^2 rf^2 / 2) - exp(-k^2 ratio^2 rf^2 / 2).

White noise of sigma_sky per pixel has, after smoothing, the rms

    sigma_d = sigma_sky sqrt(int W_d^2 d^2 theta)
            = sigma_sky sqrt((1 + 1/ratio^2 - 4/(1 + ratio^2)) / (4 pi rf^2)),

(:func:`sigma_d_continuum`).  The paper prints the prefactor as
1 / (2 sqrt(pi) r_g), which is not even dimensionally right (int W_d^2 has
units 1/length^2); the form above follows from int G_a G_b =
1 / (2 pi (a^2 + b^2)) for unit Gaussians, and the tests check it against
the numerical integral.  What the code uses is the exact rms of the
discrete filter, sum_x w(x)^2 = (1/N) sum_k T(k)^2 (Parseval;
:func:`sigma_d_discrete`), which agrees with the closed form to < 1e-4 for
rf >= 1 px and is right also for the sub-pixel filters.

The two Gaussians are applied as sampled at the pixels (their DFT is the
aliased sum of :func:`sampled_gaussian`), not as exp(-k^2 rf^2 / 2) cut
off at the Nyquist frequency: the cut would make the sub-pixel filters ring
around sharp edges.  For rf >~ 1 px the two are the same.

Speed: one forward real FFT of the image; each level multiplies the
spectrum by T(k) (an outer product of 1-D Gaussians, no 2-D exp) and
transforms back.  Levels with rf large enough are transformed back on a
coarser grid: the spectrum is cropped to |k_x|, |k_y| < k_c with
T(k_c) < exp(-zmax) (IMCAT's own cut, zmax = 10, here 12), which gives
the same band-limited smoothed image sampled every N/M pixels, at a cost
(M/N)^2 of the full-size transform.
"""

import numpy as np

from . import fft as sfft
from . import threads
from .errors import KsbValueError

#: Filter ratio r_f of the paper (IMCAT rfratio).
RATIO = 2.0
#: Fourier-space cut: drop |k| where the filter is below exp(-ZMAX).
ZMAX = 12.0
#: complex elements per block of :meth:`ScaleSpace.smooth`'s transforms (memory)
BLOCK = 1 << 16
#: r_g = KSB_RG_PER_A * a for a circular Gaussian I ~ exp(-r^2 / a^2)
#: (Erben et al. 2001, sect. 4: "r_g = 1.107 sqrt(2) a b / sqrt(a^2 + b^2)").
KSB_RG_PER_A = 1.107
#: IMCAT hfindpeaks' 'rg' column: RFACTOR * rf (its empirical rf -> r_h factor),
#: the weight scale getshapes then uses by default (``getshapes -r rg -m 1``).
IMCAT_RG_PER_RF = 0.66


def levels(rf_min=0.5, rf_max=20.0, dlnr=0.2):
    """Filter radii rf_min * exp(i dlnr), i = 0 .. ceil(ln(rf_max/rf_min)/dlnr) - 1.

    IMCAT's rule: with the defaults, 19 levels from 0.5 to 18.3 px.
    """
    if not (rf_min > 0 and rf_max > rf_min and dlnr > 0):
        raise KsbValueError(f"need 0 < rf_min < rf_max and dlnr > 0, not {rf_min:g}, {rf_max:g}, "
                            f"{dlnr:g}", "rf_min, rf_max, dlnr")
    n = int(np.ceil(np.log(rf_max / rf_min) / dlnr - 1e-9))
    return rf_min * np.exp(dlnr * np.arange(max(n, 1)))


def w_d(r, rf, ratio=RATIO):
    """The real-space filter W_d(r) of the paper's step 1 (per pixel^2)."""
    r2 = np.asarray(r, dtype=float) ** 2
    return (np.exp(-r2 / (2 * rf**2)) - np.exp(-r2 / (2 * ratio**2 * rf**2)) / ratio**2) / (
        2 * np.pi * rf**2)


def transfer(k2, rf, ratio=RATIO):
    """Fourier transform T(k) of W_d at squared wavenumber k2 (rad/pix)^2."""
    return np.exp(-0.5 * k2 * rf**2) - np.exp(-0.5 * k2 * (ratio * rf) ** 2)


def sigma_d_continuum(rf, ratio=RATIO):
    """sqrt(int W_d^2 d^2 theta): sigma_d / sigma_sky for white noise (closed form)."""
    rf = np.asarray(rf, dtype=float)
    return np.sqrt((1 + 1 / ratio**2 - 4 / (1 + ratio**2)) / (4 * np.pi * rf**2))


def sampled_gaussian(k, sigma):
    """DFT of a unit-sum Gaussian of ``sigma`` sampled at the pixels, at k (rad/pix).

    By Poisson summation the DFT of the samples exp(-n^2 / 2 sigma^2) is the
    aliased sum sum_m exp(-(k + 2 pi m)^2 sigma^2 / 2), normalised here to 1
    at k = 0.  Unlike exp(-k^2 sigma^2 / 2) cut off at the Nyquist frequency
    it is periodic and smooth there, so the filter has no sinc side lobes in
    real space: a Fourier-truncated rf = 0.6 filter rings at ~1e-3 of a
    sharp edge, which next to a saturated bleed trail is tens of sigma and
    makes rows of false peaks.  For sigma >~ 1 px the aliased terms are
    below 1e-8 and this is the plain Gaussian.
    """
    k = np.asarray(k, dtype=float)
    nalias = int(min(60, np.ceil((7.5 / max(sigma, 1e-3) + np.pi) / (2 * np.pi))))
    m = 2 * np.pi * np.arange(-nalias, nalias + 1)
    out = np.exp(-0.5 * (k[..., None] + m) ** 2 * sigma**2).sum(axis=-1)
    return out / np.exp(-0.5 * m**2 * sigma**2).sum()


def _gauss_1d(n, rf):
    return sampled_gaussian(2 * np.pi * sfft.fftfreq(n), rf)


def sigma_d_discrete(rf, shape, ratio=RATIO):
    """sqrt(sum_x w(x)^2) of the filter as applied to an image of ``shape``.

    Parseval on the DFT grid; T is separable, so each term is a product of
    1-D sums.  This is sigma_d / sigma_sky for white pixel noise.
    """
    ny, nx = shape
    out = []
    for r in np.atleast_1d(rf):
        a_y, a_x = _gauss_1d(ny, r), _gauss_1d(nx, r)
        b_y, b_x = _gauss_1d(ny, ratio * r), _gauss_1d(nx, ratio * r)
        s = (a_y @ a_y) * (a_x @ a_x) - 2 * (a_y @ b_y) * (a_x @ b_x) + (b_y @ b_y) * (b_x @ b_x)
        out.append(np.sqrt(max(s, 0.0) / (nx * ny)))
    return np.array(out) if np.ndim(rf) else out[0]


def gaussian_optimum(ratio=RATIO):
    """u* = (rf / s)^2 at which nu peaks for a circular Gaussian of sigma s.

    For I ~ exp(-r^2 / 2 s^2) the smoothed peak is proportional to
    1/(s^2 + rf^2) - 1/(s^2 + ratio^2 rf^2) and sigma_d to 1/rf, so
    nu ~ u^(3/2) / ((1 + u)(1 + ratio^2 u)) with u = rf^2 / s^2, largest
    where ratio^2 u^2 - (1 + ratio^2) u - 3 = 0.  For ratio 2, u* = 1.693,
    rf* = 1.301 s.
    """
    p = 1 + ratio**2
    return (p + np.sqrt(p * p + 12 * ratio**2)) / (2 * ratio**2)


def rg_per_rf(ratio=RATIO):
    """rg / rf* that gives the KSB r_g = 1.107 a of a circular Gaussian.

    With a = sqrt(2) s and rf* = sqrt(u*) s: 1.107 sqrt(2 / u*) = 1.2032
    for ratio 2 (IMCAT's hfindpeaks writes 0.66 rf* into its 'rg' column
    instead, :data:`IMCAT_RG_PER_RF`, an empirical half-light radius, and
    getshapes weights with that).
    """
    return KSB_RG_PER_A * np.sqrt(2.0 / gaussian_optimum(ratio))


def flux_per_fs(ratio=RATIO):
    """Total flux / (fs rf^2) of a circular Gaussian detected at its nu peak.

    fs is the smoothed value at the peak; for ratio 2 this is 15.29
    (IMCAT's empirical FFACTOR is 15.41).
    """
    u = gaussian_optimum(ratio)
    return 2 * np.pi / (u * (1 / (1 + u) - 1 / (1 + ratio**2 * u)))


def _crop_size(n, rf, zmax):
    """Length of the coarse grid for filter radius rf along an axis of n."""
    k_c = np.sqrt(2 * zmax) / rf  # positive Gaussian below exp(-zmax) beyond
    if k_c >= np.pi:
        return n
    m = sfft.next_fast_len(int(np.ceil(n * k_c / np.pi)) + 2, real=True)
    if m > 0.9 * n:  # a small saving, and n may be the faster length
        return n
    return max(m, 8)


class ScaleSpace:
    """The spectrum of one image, smoothed on demand at any filter radius.

    Parameters
    ----------
    image : ndarray (ny, nx)
        Background-subtracted image without NaN (fill bad pixels first).
    ratio : float
        The paper's r_f (2).
    zmax : float
        Fourier cut for the coarse grids (see module doc); ``inf`` keeps
        every level at full resolution.
    dtype : numpy dtype
        float32 (fast; round-off ~1e-7 of the brightest pixel) or float64.
    """

    def __init__(self, image, ratio=RATIO, zmax=ZMAX, dtype=np.float32):
        img = np.asarray(image, dtype=dtype)
        self.shape = img.shape
        self.ratio = float(ratio)
        self.zmax = float(zmax)
        self.dtype = np.dtype(dtype)
        self.spectrum = sfft.rfft2(img, workers=threads.workers())
        self._ky = (2 * np.pi * sfft.fftfreq(self.shape[0])).astype(dtype)
        self._kx = (2 * np.pi * sfft.rfftfreq(self.shape[1])).astype(dtype)

    def grid(self, rf):
        """Coarse grid (my, mx) used for radius rf."""
        ny, nx = self.shape
        return _crop_size(ny, rf, self.zmax), _crop_size(nx, rf, self.zmax)

    def smooth(self, rf):
        """The image smoothed with W_d(rf), on the grid of :meth:`grid`.

        Returns
        -------
        s : ndarray (my, mx)
            ``s[j, i]`` is the smoothed image at pixel position
            (y, x) = (j * ny / my, i * nx / mx) (0-based, full resolution).
        step : (float, float)
            The grid spacing (ny / my, nx / mx) in pixels.
        """
        ny, nx = self.shape
        my, mx = self.grid(rf)
        # rows of the cropped full-complex axis: frequencies -my//2 .. (my-1)//2
        hi = (my + 1) // 2
        lo = my // 2
        rows = np.r_[0:hi, ny - lo:ny] if my < ny else slice(None)
        ncol = mx // 2 + 1
        ky = self._ky[rows]
        kx = self._kx[:ncol]
        r1, r2 = float(rf), self.ratio * float(rf)
        dt = self.dtype
        a_y, a_x = sampled_gaussian(ky, r1).astype(dt), sampled_gaussian(kx, r1).astype(dt)
        b_y, b_x = sampled_gaussian(ky, r2).astype(dt), sampled_gaussian(kx, r2).astype(dt)
        # spectrum x T(k), then irfft2 as its two passes (columns, then rows
        # with the one normalisation), in blocks: one spectrum-sized array
        # beside the result, not four (the same numbers: irfft2 does just this)
        rows = np.arange(ny)[rows]
        nw = threads.workers()
        work = np.empty((my, ncol), self.spectrum.dtype)
        step = max(1, BLOCK // ncol)
        for a in range(0, my, step):
            b = min(a + step, my)
            filt = np.multiply.outer(a_y[a:b], a_x)
            filt -= np.multiply.outer(b_y[a:b], b_x)
            work[a:b] = self.spectrum[rows[a:b], :ncol] * filt
        step = max(1, BLOCK // my)
        for a in range(0, ncol, step):
            work[:, a:a + step] = sfft.ifft(work[:, a:a + step], axis=0, norm="forward",
                                            workers=nw)
        norm = dt.type(1 / np.longdouble(my * mx))
        out = np.empty((my, mx), dt)
        step = max(1, BLOCK // ncol)
        for a in range(0, my, step):
            row = sfft.irfft(work[a:a + step], n=mx, axis=1, norm="forward", workers=nw)
            row *= norm
            out[a:a + step] = row
        del work
        if (my, mx) != (ny, nx):
            out *= (my * mx) / (ny * nx)
        return out, (ny / my, nx / mx)


class NoiseSpace:
    """The variance of the smoothed image for noise that varies from pixel to pixel.

    For independent pixel noise of variance V(x) (a weight map's 1 / w),
    the image smoothed with the discrete filter w has the variance
    (V * w^2)(x) (a convolution with the squared filter).  This class
    returns it relative to the white-noise value, sigma_d(x)^2 /
    (sigma_d_discrete(rf)^2) = (V * K)(x) with K = w^2 / sum w^2, so that
    sigma_d(x) = sigma_d_discrete(rf) sqrt(relative(rf)(x)); a constant V
    gives back V exactly (up to round-off).

    w is the difference of two separable sampled Gaussians a - b, so
    w^2 = a^2 - 2 a b + b^2 is a sum of three separable terms, and K's
    spectrum is three outer products of 1-D spectra: one 2-D inverse FFT
    per filter radius.

    Parameters
    ----------
    variance : ndarray (ny, nx)
        Pixel variance (0 where a pixel is bad or padding: it carries no noise).
    ratio : float
        The paper's r_f (2).
    """

    def __init__(self, variance, ratio=RATIO, zmax=ZMAX):
        # float32 as the image's scale space: the variance needs no more
        v = np.asarray(variance, dtype=np.float32)
        self.shape = v.shape
        self.ratio = float(ratio)
        self.zmax = float(zmax)
        self.spectrum = sfft.rfft2(v, workers=1)

    def relative(self, rf):
        """(V * K)(x) (see the class docstring) on a grid, as :meth:`ScaleSpace.smooth`.

        K's spectrum is that of Gaussians of sigma rf / sqrt(2) and narrower,
        so the grid is the one :class:`ScaleSpace` would use for rf / sqrt(2).

        Returns
        -------
        rel : ndarray (my, mx)
            ``rel[j, i]`` at pixel (y, x) = (j * ny / my, i * nx / mx), 0-based.
        step : (float, float)
            (ny / my, nx / mx).
        """
        ny, nx = self.shape
        my, mx = _crop_size(ny, rf / np.sqrt(2), self.zmax), _crop_size(nx, rf / np.sqrt(2),
                                                                         self.zmax)
        a_y, b_y = (np.real(sfft.ifft(_gauss_1d(ny, r))) for r in (rf, self.ratio * rf))
        a_x, b_x = (np.real(sfft.ifft(_gauss_1d(nx, r))) for r in (rf, self.ratio * rf))
        hi, lo = (my + 1) // 2, my // 2
        rows = np.r_[0:hi, ny - lo:ny] if my < ny else slice(None)
        ncol = mx // 2 + 1

        def spec(fy, fx):
            return np.multiply.outer(sfft.fft(fy)[rows], sfft.rfft(fx)[:ncol])

        k = spec(a_y**2, a_x**2) - 2 * spec(a_y * b_y, a_x * b_x) + spec(b_y**2, b_x**2)
        k = (k / k[0, 0].real).astype(np.complex64)
        out = sfft.irfft2(self.spectrum[rows, :ncol] * k, s=(my, mx), workers=1,
                          overwrite_x=True)
        if (my, mx) != (ny, nx):
            out *= (my * mx) / (ny * nx)
        return np.maximum(out, 0.0), (ny / my, nx / mx)
