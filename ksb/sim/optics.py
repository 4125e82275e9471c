"""Telescope optics: the pupil, its aberrations, and its transfer function.

Erben et al. (2001), appendix "The optical Point Spread Function": the
system is lit by incoherent quasi-monochromatic plane waves, so the
instrumental optical transfer function (OTF) is the autocorrelation of the
complex pupil function ``E(u) = P(u) exp(i phi(u))``.  ``P`` is the
transmission of a primary mirror of diameter ``m1`` with a central
obstruction of diameter ``m2`` and ``arms`` spider arms (half-lines from the
centre, width ``arm_width`` (mm), the first at ``arm_angle`` from +x); ``phi`` is
a sum of low-order Seidel-like terms, each scaled by its ``d80`` diameter.

Pupil coordinates
-----------------
``u, v`` (metres) are parallel to the image axes x, y; ``x = u / (m1/2)``,
``y = v / (m1/2)`` are the normalised pupil coordinates, ``rho = 1`` at the
rim.  The image-plane amplitude is ``a(theta) = int E(u) exp(+2 pi i
u.theta / lambda) du`` (GalSim's ``fft_sign='+'``), so the OTF at angular
frequency ``f`` (cycles per radian) is ``C(lambda f) / C(0)`` with
``C(b) = int E(u + b) E*(u) du``.

Aberration terms and the d80 normalisation
------------------------------------------
Each term is a polynomial in ``x, y`` (SkyMaker's set; the names give the
angle of the pattern):

=========  ==========================  ====================
term       polynomial                  d80 constant ``c``
=========  ==========================  ====================
defocus    rho^2                       0.279
spherical  rho^4                       0.179
coma_x     rho^3 cos(t)                0.534
coma_y     rho^3 sin(t)                0.534
ast_0      rho^2 cos(2t)               0.279
ast_45     rho^2 sin(2t)               0.279
tri_0      rho^3 cos(3t)               0.208
tri_30     rho^3 sin(3t)               0.208
quad_0     rho^4 cos(4t)               0.172
quad_22    rho^4 sin(4t)               0.172
=========  ==========================  ====================

and the phase is ``phi = (pi m1 / lambda) * sum_t c_t d80_t poly_t`` with
``d80_t`` in radians.  The constants are SkyMaker's: with them the
geometric-optics spot of one term alone on a clear pupil has an 80 %
encircled-energy diameter (about the spot centroid) equal to ``d80_t``
within 3 % (``tests/test_skymaker_optics.py`` traces the rays).  The
polynomials are not orthogonal, so d80 values of several terms do not add
in quadrature (the caption of the paper's fig. 13 says so).

The phase is evaluated at the same sample points as the transmission, about
the pupil centre (SkyMaker evaluates it at integer pupil pixels, offset from
the transmission samples).  The pupil-averaged wavefront tilt is removed, so
the PSF's light centroid is the object position whatever the coma.
"""

from dataclasses import dataclass, fields

import numpy as np

from .. import cache, threads
from ..config import Config, param
from ..errors import ConfigError

ARCSEC = np.pi / (180.0 * 3600.0)

#: aberration term -> SkyMaker's d80 normalisation constant
D80_CONSTANT = {
    "defocus": 0.279, "spherical": 0.179, "coma_x": 0.534, "coma_y": 0.534,
    "ast_0": 0.279, "ast_45": 0.279, "tri_0": 0.208, "tri_30": 0.208,
    "quad_0": 0.172, "quad_22": 0.172,
}
TERMS = tuple(D80_CONSTANT)
#: pupil cells per block of rows when the pupil grid is built (memory)
BLOCK = 1 << 16
#: version of the OTF table's computation, part of its cache key (ksb.cache):
#: bump it when OpticalOTF, PupilGrid or power_ifft2_table change their numbers
OTF_TABLE_VERSION = 1


def baseline_cells(du, baseline_max):
    """Half-width (cells) of the OTF table: the largest baseline plus a spline margin."""
    return int(np.ceil(baseline_max / du)) + 4


def term_polynomials(x, y, terms=TERMS):
    """Aberration polynomials and their x, y derivatives at (x, y).

    Parameters
    ----------
    x, y : ndarray
        Normalised pupil coordinates (rho = 1 at the rim).
    terms : sequence of str
        The terms wanted.

    Returns
    -------
    dict
        term -> (p, dp/dx, dp/dy).
    """
    x2, y2 = x * x, y * y
    r2 = x2 + y2
    table = {
        "defocus": lambda: (r2, 2 * x, 2 * y),
        "spherical": lambda: (r2 * r2, 4 * x * r2, 4 * y * r2),
        "coma_x": lambda: (x * r2, 3 * x2 + y2, 2 * x * y),
        "coma_y": lambda: (y * r2, 2 * x * y, x2 + 3 * y2),
        "ast_0": lambda: (x2 - y2, 2 * x, -2 * y),
        "ast_45": lambda: (2 * x * y, 2 * y, 2 * x),
        "tri_0": lambda: (x * (x2 - 3 * y2), 3 * x2 - 3 * y2, -6 * x * y),
        "tri_30": lambda: (y * (3 * x2 - y2), 6 * x * y, 3 * x2 - 3 * y2),
        "quad_0": lambda: (x2 * x2 + y2 * y2 - 6 * x2 * y2, 4 * x * x2 - 12 * x * y2,
                           4 * y * y2 - 12 * x2 * y),
        "quad_22": lambda: (4 * x * y * (x2 - y2), 12 * x2 * y - 4 * y * y2,
                            4 * x * x2 - 12 * x * y2),
    }
    return {t: table[t]() for t in terms}


def phase_scale(d80, m1, wavelength):
    """Phase amplitude (radians) of each term: ``pi m1 / lambda * c_t * d80_t``.

    Parameters
    ----------
    d80 : dict
        term -> d80 diameter in arcsec (missing terms are 0).
    m1 : float
        Primary diameter (m).
    wavelength : float
        Wavelength (m).
    """
    return {t: np.pi * m1 / wavelength * D80_CONSTANT[t] * d80.get(t, 0.0) * ARCSEC
            for t in TERMS}


def _overlap(lo, hi, centre, width):
    """Length of [centre - width/2, centre + width/2] inside [lo, hi], / width."""
    a = np.maximum(centre - 0.5 * width, lo)
    b = np.minimum(centre + 0.5 * width, hi)
    return np.clip((b - a) / width, 0.0, 1.0)


@dataclass(frozen=True)
class Pupil(Config):
    """The entrance pupil (the paper's 3.5 m telescope by default).

    The fields are the ksb-skymaker options ``psf.m1`` ... ``psf.arm_angle``
    (:class:`ksb.sim.psf.PSFConfig` nests them flat); the spider arms
    follow every 360/arms degrees after the first.
    """

    m1: float = param(3.5, "m", "primary mirror diameter", ge=1e-3, le=100.0)
    m2: float = param(1.0, "m", "central obstruction diameter (0 = none)", ge=0.0, le=100.0)
    arms: int = param(4, "", "number of spider arms", ge=0, le=100)
    arm_width: float = param(20.0, "mm", "spider arm thickness", ge=0.0, le=10000.0)
    arm_angle: float = param(30.0, "deg", "position angle of the first arm (CCW from +x)",
                             ge=-360.0, le=360.0)

    def check(self):
        """A pupil that passes light: the obstruction smaller than the primary, the
        spider arms narrower together than the rim is long."""
        if self.m2 >= self.m1:
            raise ConfigError(f"the obstruction ({self.m2:g} m) must be smaller than the "
                              f"primary mirror (m1 = {self.m1:g} m)", "psf.m2")
        if self.arms * self.arm_width / 1000.0 >= np.pi * self.m1:
            raise ConfigError(f"{self.arms} arms of {self.arm_width:g} mm cover the whole "
                              f"pupil of {self.m1:g} m", "psf.arm_width")

    def transmission(self, u, v, du):
        """Grey-level transmission of pupil cells of side ``du`` centred at (u, v).

        Each edge (rim, obstruction, arm) is treated as straight across a
        cell: the transmitted fraction is the overlap of the cell with the
        clear interval perpendicular to the edge, so thin arms keep their
        true area on coarse grids.
        """
        r = np.hypot(u, v)
        width = self.arm_width / 1000.0  # mm -> m
        inner = 0.5 * self.m2 if self.m2 > 0 else -np.inf
        t = _overlap(inner, 0.5 * self.m1, r, du)
        for i in range(self.arms):
            ang = np.radians(self.arm_angle + i * 360.0 / self.arms)
            c, s = np.cos(ang), np.sin(ang)
            along = u * c + v * s
            perp = -u * s + v * c
            blocked = _overlap(-0.5 * width, 0.5 * width, perp, du)
            t = t * (1.0 - blocked * (along > 0))
        return t


class PupilGrid:
    """The lit cells of a pupil sampled every ``du`` (shared by field nodes).

    Holds the transmission of the cells that pass light, their normalised
    coordinates and, once asked for, each aberration polynomial there, so
    that a PSF grid computes them once.  The grid has at least
    ``(m1 + baseline_max) / du`` cells a side, enough that the circular
    correlation of :class:`OpticalOTF` does not wrap for
    ``|b| <= baseline_max``.
    """

    def __init__(self, pupil, du, baseline_max):
        import scipy.fft as sfft
        self.pupil = pupil
        self.du = du
        self.nb = nb = baseline_cells(du, baseline_max)
        self.m = m = sfft.next_fast_len(int(np.ceil((pupil.m1 + (nb + 2) * du) / du)) + 2)
        self._u1 = u1 = (np.arange(m) - m // 2) * du
        # only cells near the clear annulus can transmit light; in blocks of
        # rows (the temporaries of a whole m x m grid would be ~100 MB)
        cells = {"iy": [], "ix": [], "trans": []}
        step = max(1, BLOCK // m)
        for a in range(0, m, step):
            r1 = np.hypot(u1[a:a + step, None], u1[None, :])
            iy, ix = np.nonzero((r1 < 0.5 * pupil.m1 + du) & (r1 > 0.5 * pupil.m2 - du))
            iy += a
            trans = pupil.transmission(u1[ix], u1[iy], du)
            lit = trans > 0
            for name, part in zip(cells, (iy.astype(np.int32), ix.astype(np.int32), trans)):
                cells[name].append(part[lit])
        for name in list(cells):
            setattr(self, name, np.concatenate(cells.pop(name)))
        self._xy = None
        self._polys = {}

    @property
    def x(self):
        """Normalised pupil coordinate x of the lit cells (made when first asked)."""
        return self._coords()[0]

    @property
    def y(self):
        """Normalised pupil coordinate y of the lit cells."""
        return self._coords()[1]

    def _coords(self):
        # an unaberrated pupil never needs them: ~1e6 cells, 16 MB
        if self._xy is None:
            half = 0.5 * self.pupil.m1
            self._xy = (self._u1[self.ix] / half, self._u1[self.iy] / half)
        return self._xy

    def _poly(self, term):
        if term not in self._polys:
            p, px, py = term_polynomials(self.x, self.y, [term])[term]
            # the polynomial and its transmission-weighted mean gradient
            w = self.trans ** 2 / (self.trans ** 2).sum()
            self._polys[term] = (p, (w * px).sum(), (w * py).sum())
        return self._polys[term]

    def phase(self, d80, wavelength):
        """Wavefront phase (radians) at the lit cells, tilt removed.

        The tilt removed is the transmission-weighted mean phase gradient,
        which is (2 pi / lambda) times the PSF's centroid shift.
        """
        amp = phase_scale(d80, self.pupil.m1, wavelength)
        phi = np.zeros_like(self.x)
        tx = ty = 0.0
        for t in TERMS:
            if amp[t]:
                p, gx, gy = self._poly(t)
                phi += amp[t] * p
                tx += amp[t] * gx
                ty += amp[t] * gy
        return phi - tx * self.x - ty * self.y


def power_ifft2_table(spec, nb):
    """``ifft2(|spec|^2)[ix_(idx, idx)]``, ``idx = arange(-nb, nb + 1) % m``, in place.

    The numbers of that expression bit for bit (the same one-dimensional
    transforms, in the same order, as scipy.fft computes the inverse FFT of
    a real array: a half-spectrum real FFT of each row, scaled by 1 / m^2,
    then the columns, then the other half filled with the complex
    conjugates), but only the 2 nb + 1 rows and columns of the table are
    kept, and the row transforms overwrite ``spec`` (square, complex), so
    that nothing of its size is allocated (m ~ 1300: 28 MB a complex
    array).  Falls back to the whole computation when ``2 nb + 2 >= m``.
    """
    import scipy.fft as sfft
    m = spec.shape[0]
    nw = threads.workers()
    idx = np.arange(-nb, nb + 1) % m
    if 2 * nb + 2 >= m:
        return sfft.ifft2(spec.real ** 2 + spec.imag ** 2, workers=nw)[np.ix_(idx, idx)]
    nh = m // 2 + 1
    norm = np.float64(1 / np.longdouble(m * m))
    step = max(1, BLOCK // m)
    for a in range(0, m, step):
        part = spec[a:a + step]
        half = sfft.ihfft(part.real ** 2 + part.imag ** 2, axis=1, norm="forward",
                          workers=nw)
        half *= norm
        spec[a:a + step, :nh] = half
    # columns 0 .. nb of the half spectrum, at the rows of the table
    cols = np.empty((len(idx), nb + 1), complex)
    step = max(1, BLOCK // m)
    for a in range(0, nb + 1, step):
        b = min(a + step, nb + 1)
        cols[:, a:b] = sfft.ifft(spec[:, a:b], axis=0, norm="forward", workers=nw)[idx]
    # the other half: out[j, -i] = conj(out[-j, i]); column 0 as the in-order
    # fill leaves it: out[j, 0] for 0 < j < m / 2, else conj(out[-j, 0])
    flip = np.arange(len(idx))[::-1]  # row -j of the table
    out = np.empty((len(idx), len(idx)), complex)
    out[:, nb + 1:] = cols[:, 1:]
    out[:, :nb] = np.conj(cols[flip, 1:][:, ::-1])
    keep = (idx > 0) & (2 * idx < m)
    out[:, nb] = np.where(keep, cols[:, 0], np.conj(cols[flip, 0]))
    return out


class OpticalOTF:
    """The optical transfer function of a pupil, tabulated on a baseline grid.

    Parameters
    ----------
    pupil : Pupil
    d80 : dict
        Aberration term -> d80 (arcsec).
    wavelength : float
        Wavelength (m).
    du : float
        Pupil sampling (m); the OTF is tabulated at baselines ``n * du``, so
        the optical PSF is effectively computed on a field of
        ``lambda / du`` radians.
    baseline_max : float
        Largest baseline (m) that will be asked for; the table covers it.
    grid : PupilGrid or callable() -> PupilGrid, optional
        The sampled pupil (made here if not given; share it across nodes),
        needed only when the table is not in the cache.

    Notes
    -----
    ``C(b)`` is computed with one FFT pair on the :class:`PupilGrid`.
    """

    def __init__(self, pupil, d80, wavelength, du, baseline_max, grid=None):
        from scipy import ndimage
        self.pupil = pupil
        self.d80 = dict(d80)
        self.wavelength = wavelength
        self.du = du
        self.nb = baseline_cells(du, baseline_max)
        # the table depends on these alone: every field of a PSF shares it, so
        # it is kept in the on-disk cache (the same numbers, 0.3-0.5 s less)
        key = [OTF_TABLE_VERSION, cache.versions(),
               {f.name: getattr(pupil, f.name) for f in fields(pupil)},
               sorted((t, float(v)) for t, v in self.d80.items()), float(wavelength),
               float(du), float(baseline_max)]

        def build():
            if grid is None:
                return {"table": self._table(PupilGrid(pupil, du, baseline_max))}
            return {"table": self._table(grid() if callable(grid) else grid)}

        self.table = cache.arrays("pupil-otf", key, build)["table"]
        # table[j, i] = OTF at baseline ((i - nb) du, (j - nb) du)
        self._re = ndimage.spline_filter(self.table.real, order=3, mode="mirror")
        self._im = ndimage.spline_filter(self.table.imag, order=3, mode="mirror")

    def _table(self, g):
        """The OTF table from the sampled pupil ``g`` (a PupilGrid)."""
        import scipy.fft as sfft
        nb, m = g.nb, g.m
        field = np.zeros((m, m), complex)
        if any(self.d80.get(t, 0.0) for t in TERMS):
            field[g.iy, g.ix] = g.trans * np.exp(1j * g.phase(self.d80, self.wavelength))
        else:
            field[g.iy, g.ix] = g.trans
        # C(b) = ifft2(|fft2(E)|^2) at the baselines of the table, in place
        spec = sfft.fft2(field, workers=threads.workers(), overwrite_x=True)
        del field
        corr = power_ifft2_table(spec, nb)
        return corr / corr[nb, nb].real

    def __call__(self, bu, bv):
        """OTF at baselines (bu, bv) in metres (cubic spline of the table)."""
        from scipy import ndimage
        coords = np.array([np.asarray(bv) / self.du + self.nb,
                           np.asarray(bu) / self.du + self.nb])
        shape = np.shape(bu)
        flat = coords.reshape(2, -1)
        re = ndimage.map_coordinates(self._re, flat, order=3, prefilter=False,
                                     mode="constant", cval=0.0)
        im = ndimage.map_coordinates(self._im, flat, order=3, prefilter=False,
                                     mode="constant", cval=0.0)
        return (re + 1j * im).reshape(shape)
