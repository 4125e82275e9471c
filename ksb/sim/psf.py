"""The image PSF as a transfer function: optics x atmosphere x tracking x pixel.

Erben et al. (2001), appendix: the PSF is the convolution of the telescope's
diffraction pattern (:mod:`ksb.sim.optics`), the long-exposure atmospheric
seeing, the tracking errors and the square pixel footprint, so its optical
transfer function (OTF) is the product

    OTF(f) = OTF_optics(lambda f) * exp(-3.4419 (lambda f / r0)^(5/3))
             * sinc(L f_par) * exp(-2 pi^2 s^2 f_perp^2) * sinc(f_x) sinc(f_y)

with ``r0 = 0.97586 lambda / FWHM`` (Fried's parameter from the seeing FWHM),
a uniform drift of full length ``L`` along ``drift_angle`` ("a tracking
drift of angle d in the theta_T direction ... multiplying the OTF by
sinc(d f)") and a Gaussian jitter of rms ``s`` across the drift (the
caption of fig. 13 of Erben et al. (2001): "the rms of a Jitter in the orthogonal
direction"; ``jitter_axis='isotropic'`` jitters in both directions, as
SkyMaker's DRIFT mode does).  ``f`` is in cycles per pixel here.

The Gaussian mode (paper sect. 4) replaces all of this with an elliptical
Gaussian ``I = A exp(-x'^2/a^2 - y'^2/b^2)``, whose OTF is
``exp(-pi^2 (a^2 f_x'^2 + b^2 f_y'^2))``, times the pixel (optional).

Objects are rendered in Fourier space (:mod:`ksb.sim.render`), so the
model is only ever asked for its OTF on the frequency grid of an N x N
stamp.  Aberrations may vary linearly across the field: the OTF is then
computed on a ``grid x grid`` set of field positions and interpolated
bilinearly between them (the OTF is linear in the PSF, so this is the
bilinear interpolation of the PSF image).  All PSFs are centred on their
light centroid (see :mod:`ksb.sim.optics`).
"""

from dataclasses import dataclass

import numpy as np

from ..config import Config, nested, param
from ..errors import KsbValueError
from .optics import ARCSEC, TERMS, OpticalOTF, Pupil, PupilGrid

#: Kolmogorov structure-function constant: T(f) = exp(-KOLMO (lambda f / r0)^(5/3))
#: = (24 Gamma(6/5) / 5)^(5/6) (Fried 1966), written out so that importing the
#: simulator does not load scipy.special (tests/test_skymaker_optics.py checks it)
KOLMO = 3.441938591146906
#: FWHM of the Kolmogorov PSF in units of lambda / r0
KOLMO_FWHM = 0.9758634299

#: Alias the OTF into the stamp band when its envelope at Nyquist exceeds this
ALIAS_TOL = 1e-3
#: bytes of stamp OTFs kept (the renderer draws one stamp size after another)
OTF_CACHE = 16 << 20
#: frequencies per block when a stamp OTF is computed (memory)
OTF_BLOCK = 1 << 16


def _d80(what, first=False):
    """The option of one aberration term: its d80 (arcsec), constant or linear
    across the field."""
    how = (": c0, or c0,cx,cy for d80 = c0 + cx u + cy v with u = (x-1)/(nx-1) - 1/2 "
           "and v = (y-1)/(ny-1) - 1/2 across the field" if first else ", as --psf-defocus")
    return param((0.0,), "arcsec", f"d80 of the {what}{how}", ge=-100.0, le=100.0,
                 length=(1, 3))


@dataclass(frozen=True)
class Aberrations(Config):
    """The d80 diameter (arcsec) of each aberration term of :mod:`ksb.sim.optics`.

    Each is ``(c0,)`` or ``(c0, cx, cy)``: ``d80 = c0 + cx u + cy v`` with
    ``u = (x - 1) / (nx - 1) - 1/2``, ``v`` likewise (each in [-1/2, 1/2]).
    The fields are the ksb-skymaker options ``psf.defocus`` ...
    ``psf.quad_22``, in the order of :data:`ksb.sim.optics.TERMS`.
    """

    defocus: tuple = _d80("defocus (rho^2)", first=True)
    spherical: tuple = _d80("spherical aberration (rho^4)")
    coma_x: tuple = _d80("coma along x (rho^3 cos t)")
    coma_y: tuple = _d80("coma along y (rho^3 sin t)")
    ast_0: tuple = _d80("astigmatism at 0 deg (rho^2 cos 2t)")
    ast_45: tuple = _d80("astigmatism at 45 deg (rho^2 sin 2t)")
    tri_0: tuple = _d80("triangular aberration at 0 deg (rho^3 cos 3t)")
    tri_30: tuple = _d80("triangular aberration at 30 deg (rho^3 sin 3t)")
    quad_0: tuple = _d80("quadratic aberration at 0 deg (rho^4 cos 4t)")
    quad_22: tuple = _d80("quadratic aberration at 22.5 deg (rho^4 sin 4t)")

    def terms(self):
        """term -> d80 coefficients, for the terms that are not zero everywhere."""
        return {t: getattr(self, t) for t in TERMS if any(v != 0 for v in getattr(self, t))}


@dataclass(frozen=True)
class PSFConfig(Config):
    """Parameters of the image PSF: the ksb-skymaker ``psf.*`` options.

    ``jitter_axis="isotropic"`` (SkyMaker's DRIFT mode) reproduces the
    paper's table 2; ``"orthogonal"`` is the wording of the
    caption of its fig. 13.  The pupil (:class:`~ksb.sim.optics.Pupil`)
    and the aberrations (:class:`Aberrations`) are nested flat, so their
    options are ``psf.m1``, ``psf.defocus``, ...
    """

    model: str = param("optical", "", "optical (pupil, aberrations, seeing, tracking) or "
                       "gaussian (psf.gauss_a, _b, _angle; paper sect. 4)",
                       choices=("optical", "gaussian"))
    seeing: float = param(0.7, "arcsec", "atmospheric FWHM (long-exposure Kolmogorov OTF; "
                          "0 = none)", ge=0.0, le=60.0)
    wavelength: float = param(0.8, "micron", "monochromatic wavelength", ge=1e-3, le=100.0)
    pupil: Pupil = nested(Pupil, prefix="")
    d80: Aberrations = nested(Aberrations, prefix="")
    drift: float = param(0.0, "arcsec", "tracking drift: full length of a uniform drift",
                         ge=0.0, le=1000.0)
    drift_angle: float = param(0.0, "deg", "drift direction (CCW from +x)", ge=-360.0,
                               le=360.0)
    jitter: float = param(0.0, "arcsec", "tracking jitter rms (Gaussian)", ge=0.0, le=100.0)
    jitter_axis: str = param("isotropic", "", "jitter in both directions (isotropic, as "
                             "SkyMaker) or only across the drift (orthogonal)",
                             choices=("isotropic", "orthogonal"))
    grid: int = param(5, "", "PSFs per axis on the field grid when aberrations vary "
                      "(bilinear interpolation between them)", ge=2, le=100)
    optics_size: int = param(256, "pix", "field of the optical PSF computation (sets the "
                             "pupil sampling lambda / (size * pixscale))", ge=16, le=16384)
    gauss_a: float = param(2.012, "pix", "Gaussian PSF a* in exp(-x'^2/a^2 - y'^2/b^2) "
                           "(paper: 2.012 for 0.7\" at 0.2\"/pix)", ge=1e-3, le=1000.0)
    gauss_b: float = param(2.012, "pix", "Gaussian PSF b*", ge=1e-3, le=1000.0)
    gauss_angle: float = param(0.0, "deg", "Gaussian PSF angle of a* (CCW from +x)",
                               ge=-360.0, le=360.0)
    pixel: bool = param(True, "", "convolve with the square pixel footprint")

    @property
    def aberrations(self):
        """term -> (c0,) or (c0, cx, cy), the non-zero terms (for the optics)."""
        return self.d80.terms()

    def d80_at(self, u, v):
        """The d80 of every term at normalised field position (u, v)."""
        out = {}
        for t, c in self.aberrations.items():
            c = tuple(c) + (0.0,) * (3 - len(c))
            out[t] = c[0] + c[1] * u + c[2] * v
        return out

    @property
    def varies(self):
        """Whether any aberration changes across the field."""
        return self.model == "optical" and any(
            len(c) > 1 and any(x != 0 for x in c[1:]) for c in self.aberrations.values())


def kolmogorov_otf(f, fwhm):
    """Long-exposure Kolmogorov OTF at |f| (cycles/pixel) for a FWHM in pixels."""
    if fwhm <= 0:
        return np.ones_like(f)
    lam_over_r0 = fwhm / KOLMO_FWHM
    return np.exp(-KOLMO * (f * lam_over_r0) ** (5.0 / 3.0))


def gaussian_otf(fx, fy, a, b, angle):
    """OTF of ``exp(-x'^2/a^2 - y'^2/b^2)`` (a along ``angle`` degrees)."""
    c, s = np.cos(np.radians(angle)), np.sin(np.radians(angle))
    fa = fx * c + fy * s
    fb = -fx * s + fy * c
    return np.exp(-np.pi ** 2 * (a * a * fa * fa + b * b * fb * fb))


class PSFModel:
    """The PSF of one image, evaluated as an OTF on stamp frequency grids.

    Parameters
    ----------
    cfg : PSFConfig
    pixscale : float
        Pixel scale (arcsec / pixel).
    shape : (ny, nx)
        Image size (pixels), for the field positions of varying PSFs.
    alias : int, optional
        Alias order: 0 evaluates the OTF in the stamp band only; 1 also folds
        in the frequencies one sampling period away.  Default: 1 only if the
        OTF envelope at the Nyquist frequency exceeds ``ALIAS_TOL`` (for a
        0.7" seeing at 0.206"/px it is 1e-4, and the neglected light
        is below 1e-4 of the peak).
    """

    def __init__(self, cfg, pixscale, shape, alias=None):
        self.cfg = cfg
        self.pixscale = float(pixscale)
        self.shape = tuple(shape)
        ny, nx = self.shape
        if cfg.varies:
            g = max(int(cfg.grid), 2)
            self.grid_shape = (g, g)
        else:
            self.grid_shape = (1, 1)
        gy, gx = self.grid_shape
        # node positions: 0-based pixel coordinates and normalised u, v
        self._ux = np.linspace(-0.5, 0.5, gx) if gx > 1 else np.zeros(1)
        self._vy = np.linspace(-0.5, 0.5, gy) if gy > 1 else np.zeros(1)
        self.node_x = (self._ux + 0.5) * (nx - 1)
        self.node_y = (self._vy + 0.5) * (ny - 1)
        if alias is None:
            alias = 1 if self._envelope_nyquist() > ALIAS_TOL else 0
        self.alias = int(alias)
        r = range(-self.alias, self.alias + 1)
        self.shifts = [(sx, sy) for sy in r for sx in r]
        self._optics = None
        self._cache = {}

    # -- field positions ---------------------------------------------------------
    @property
    def nnodes(self):
        return self.grid_shape[0] * self.grid_shape[1]

    def weights(self, x, y):
        """Bilinear interpolation weights (n, nnodes) at 0-based positions (x, y)."""
        x = np.atleast_1d(np.asarray(x, float))
        y = np.atleast_1d(np.asarray(y, float))
        gy, gx = self.grid_shape
        w = np.zeros((len(x), gy * gx))
        if gx * gy == 1:
            w[:, 0] = 1.0
            return w
        fx = np.clip(np.interp(x, self.node_x, np.arange(gx)), 0, gx - 1)
        fy = np.clip(np.interp(y, self.node_y, np.arange(gy)), 0, gy - 1)
        ix = np.minimum(fx.astype(int), gx - 2)
        iy = np.minimum(fy.astype(int), gy - 2)
        tx, ty = fx - ix, fy - iy
        rows = np.arange(len(x))
        for dy, wy in ((0, 1 - ty), (1, ty)):
            for dx, wx in ((0, 1 - tx), (1, tx)):
                w[rows, (iy + dy) * gx + ix + dx] += wy * wx
        return w

    # -- transfer functions ----------------------------------------------------
    def frequency_max(self):
        """Highest spatial frequency (cycles per pixel) the transfer function is
        tabulated to: the aliased band plus a margin."""
        return (self.alias + 0.5) * np.sqrt(2.0) + 0.01

    def _optical_tables(self):
        """One OpticalOTF per field node (built on first use)."""
        if self._optics is None:
            c = self.cfg
            lam = c.wavelength * 1e-6
            prad = self.pixscale * ARCSEC
            du = lam / (c.optics_size * prad)
            bmax = lam * self.frequency_max() / prad
            grids = []

            def grid():  # the sampled pupil, made once if a table is not cached
                if not grids:
                    grids.append(PupilGrid(c.pupil, du, bmax))
                return grids[0]

            self._optics = []
            for v in self._vy:
                for u in self._ux:
                    self._optics.append(OpticalOTF(c.pupil, c.d80_at(u, v), lam, du, bmax,
                                                   grid=grid))
        return self._optics

    def _smooth_part(self, fx, fy):
        """Atmosphere x tracking x pixel (or the Gaussian PSF x pixel)."""
        c = self.cfg
        if c.model == "gaussian":
            otf = gaussian_otf(fx, fy, c.gauss_a, c.gauss_b, c.gauss_angle)
        else:
            f = np.hypot(fx, fy)
            otf = kolmogorov_otf(f, c.seeing / self.pixscale)
            ca, sa = np.cos(np.radians(c.drift_angle)), np.sin(np.radians(c.drift_angle))
            fpar = fx * ca + fy * sa
            fperp = -fx * sa + fy * ca
            if c.drift > 0:
                otf = otf * np.sinc(c.drift / self.pixscale * fpar)
            if c.jitter > 0:
                s = c.jitter / self.pixscale
                f2 = fperp * fperp if c.jitter_axis == "orthogonal" else fx * fx + fy * fy
                otf = otf * np.exp(-2.0 * np.pi ** 2 * s * s * f2)
        if c.pixel:
            otf = otf * np.sinc(fx) * np.sinc(fy)
        return otf

    def _envelope_nyquist(self):
        """Largest |OTF| (optics aside, which is <= 1) on the edge of the band."""
        t = np.linspace(-0.5, 0.5, 41)
        h = np.full_like(t, 0.5)
        edge = np.abs(np.concatenate([self._smooth_part(h, t), self._smooth_part(t, h)]))
        return float(edge.max())

    def otf(self, fx, fy, node):
        """The OTF at frequencies (fx, fy) in cycles/pixel, for one field node."""
        smooth = self._smooth_part(fx, fy)
        if self.cfg.model != "optical":
            return smooth.astype(complex)
        lam = self.cfg.wavelength * 1e-6
        prad = self.pixscale * ARCSEC
        bu = np.broadcast_to(fx * lam / prad, smooth.shape)
        bv = np.broadcast_to(fy * lam / prad, smooth.shape)
        return self._optical_tables()[node](bu, bv) * smooth

    def stamp_otf(self, n):
        """OTF on the rfft grid of an n x n stamp, every alias shift and node.

        Returns
        -------
        ndarray, complex, shape (nshifts, nnodes, n, n // 2 + 1)
            ``[s, k, j, i]`` at frequency ``(rfftfreq(n)[i] + sx, fftfreq(n)[j] + sy)``.
        """
        import scipy.fft as sfft
        if n in self._cache:
            self._cache[n] = self._cache.pop(n)  # the most recent last
            return self._cache[n]
        fy = sfft.fftfreq(n)[:, None]
        fx = sfft.rfftfreq(n)[None, :]
        out = np.empty((len(self.shifts), self.nnodes, n, n // 2 + 1), complex)
        # in blocks of rows: the spline's coordinates and the partial products
        # are ~10 arrays of the block's size (the OTF is pointwise: the same
        # numbers as in one piece)
        step = max(1, OTF_BLOCK // (n // 2 + 1))
        for s, (sx, sy) in enumerate(self.shifts):
            for k in range(self.nnodes):
                for a in range(0, n, step):
                    out[s, k, a:a + step] = self.otf(fx + sx, fy[a:a + step] + sy, k)
        # keep the most recent sizes within OTF_CACHE bytes (and always this one)
        self._cache[n] = out
        while len(self._cache) > 1 and sum(v.nbytes for v in self._cache.values()) > OTF_CACHE:
            self._cache.pop(next(iter(self._cache)))
        return out

    def image(self, n, node=None, x=None, y=None):
        """The PSF sampled at pixel centres on an n x n stamp, n odd.

        The PSF centroid is at the centre of pixel ``n // 2`` (0-based) on
        both axes; the stamp holds the periodic sum of the PSF, so it sums
        to one exactly.  ``node`` picks a field node; or give ``x, y``
        (0-based image position) to interpolate; default: the field centre.
        Odd sizes have no Nyquist frequency, whose one sample cannot hold
        both signs of a PSF that is not symmetric.
        """
        import scipy.fft as sfft
        if n % 2 == 0:
            raise KsbValueError(f"a PSF stamp size must be odd, not {n}", "n")
        fy = sfft.fftfreq(n)[:, None]
        fx = sfft.rfftfreq(n)[None, :]
        if node is not None:
            w = np.zeros(self.nnodes)
            w[node] = 1.0
        else:
            if x is None:
                x, y = (self.shape[1] - 1) / 2.0, (self.shape[0] - 1) / 2.0
            w = self.weights([x], [y])[0]
        spec = np.zeros((n, n // 2 + 1), complex)
        for sx, sy in self.shifts:
            for k in np.flatnonzero(w):
                spec += w[k] * self.otf(fx + sx, fy + sy, k)
        c = n // 2
        spec = spec * np.exp(-2j * np.pi * (fx * c + fy * c))
        return sfft.irfft2(spec, s=(n, n))
