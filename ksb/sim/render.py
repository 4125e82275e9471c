"""Render stars and galaxies into an image: analytic Fourier stamps, batched by size.

Every object is drawn on an odd N x N stamp by filling its discrete Fourier
transform directly,

    S(f) = F * T(f) * OTF(f) * exp(-2 pi i f . dx),

(``T`` the normalised transform of the profile, :mod:`ksb.sim.profiles`;
``OTF`` the PSF's including the pixel footprint, :mod:`ksb.sim.psf`;
``dx`` the sub-pixel position), and one inverse real FFT per batch.  The
stamp is then the PSF-convolved, pixel-integrated profile sampled at the
pixel centres (the periodic sum over the stamp, which is why it holds the
exact flux ``F``), with no rasterisation of the cusp and no boxy edge: the
profile is truncated at an isophote (below) and the stamp is chosen to hold
that isophote plus the PSF wings down to the same level, and at least
``PSF_EE`` = 97 % of the PSF's light (the rest of the wings folds back
into the stamp at a level below the threshold).

Wings: a component is truncated where its surface brightness falls below
``threshold`` (ADU per pixel; ksb-skymaker uses a fraction of the sky noise
sigma), but never inside the radius holding the fraction ``keep`` of its
light (default 99.5 %) nor outside the one holding 99.9 % (``LOST_MAX``);
its flux is then renormalised to the catalogue value
(:mod:`ksb.sim.profiles`).  Truncation moves light from the wings to the
core, so it changes a faint galaxy's size and observed ellipticity: cut at
95 % of the light, adaptive-moment sizes of I ~ 27 disks after the 0.7"
seeing shrink by 2 % and their ellipticities by up to 10 %; at 99.5 % by
0.2 % and 0.5 % (against renderings cut at 99.999 %).  The stamp
radius is the largest truncation radius (semi-major axis) plus the radius
beyond which ``F`` times the PSF's azimuthal maximum stays below the
threshold.

Objects are grouped by stamp size, sorted by row, and processed in small
batches of stacked stamps (memory: :data:`CHUNK`); a batch is added into the
image with one ``np.add.at``, in an order that does not depend on the batch
size (:data:`ORDER`).  There is no Python loop over objects or pixels.
"""

from dataclasses import dataclass, fields

import numpy as np

from .. import threads
from ..errors import KsbValueError
from .profiles import (
    TruncatedProfileFT,
    ellipse_kappa2,
    gaussian_ft,
    radial_integral,
    radius_enclosing,
    sersic_b,
)

#: odd, 7-smooth stamp sizes (fast FFTs, no Nyquist sample)
SIZES = (15, 21, 27, 35, 45, 63, 81, 105, 135, 175, 225, 315, 405, 525, 675, 945, 1215)
#: object kinds
POINT, BULGE_DISK, GAUSSIAN = 0, 1, 2
#: default least fraction of a component's light kept inside its truncation
KEEP = 0.995
#: truncation limit, as the fraction of a component's light left outside
LOST_MAX = 1e-3
#: Gaussian components: truncation limits in units of a (exp(-9) .. exp(-36))
GAUSS_C = (3.0, 6.0)
#: a stamp holds at least this fraction of the PSF's light about the object
#: (the PSF wings beyond fold back into the stamp: a smaller stamp of a
#: faint, compact galaxy moves its adaptive size by 0.5 %, this one by 0.1 %)
PSF_EE = 0.97
#: complex elements per batch of stamps drawn at once: about 60 bytes each
#: are alive at once (the spectra, the profile and its interpolation
#: indices); larger batches are no faster, and each stamp is drawn
#: independently, so the batch size does not change the image
CHUNK = 1 << 16
#: complex elements per block that fixes the order in which stamps are added
#: (see :meth:`Renderer.render`; independent of CHUNK, so the image is too)
ORDER = 2_000_000


@dataclass
class Sources:
    """The objects of a scene, as arrays (one entry per object).

    Positions are 0-based coordinates of the array being drawn (pixel
    (0, 0) has its centre at (0, 0)); sizes in pixels; angles in radians
    counter-clockwise from +x.  Galaxies (``BULGE_DISK``) have a Sersic
    bulge (``bulge_*``, ``a`` = effective radius along the major axis) and
    an exponential disk (``disk_*``, ``a`` = scale length along the major
    axis) with bulge-to-total flux ratio ``bt``.  ``GAUSSIAN`` objects are
    ``exp(-x'^2/a^2 - y'^2/b^2)`` with the ``disk_*`` parameters.
    """

    x: np.ndarray
    y: np.ndarray
    flux: np.ndarray
    kind: np.ndarray
    bt: np.ndarray = None
    bulge_n: np.ndarray = None
    bulge_a: np.ndarray = None
    bulge_q: np.ndarray = None
    bulge_pa: np.ndarray = None
    disk_a: np.ndarray = None
    disk_q: np.ndarray = None
    disk_pa: np.ndarray = None

    def __post_init__(self):
        n = len(np.atleast_1d(self.x))
        defaults = {"bt": 0.0, "bulge_n": 4.0, "bulge_a": 1.0, "bulge_q": 1.0,
                    "bulge_pa": 0.0, "disk_a": 1.0, "disk_q": 1.0, "disk_pa": 0.0}
        for f in fields(self):
            v = getattr(self, f.name)
            if v is None:
                v = defaults[f.name]
            dtype = np.int8 if f.name == "kind" else float
            setattr(self, f.name, np.broadcast_to(np.asarray(v, dtype), (n,)).copy())

    def __len__(self):
        return len(self.x)

    def take(self, idx):
        return Sources(**{f.name: getattr(self, f.name)[idx] for f in fields(self)})

    @staticmethod
    def concat(parts):
        return Sources(**{f.name: np.concatenate([getattr(p, f.name) for p in parts])
                          for f in fields(Sources)})


class Renderer:
    """Draws :class:`Sources` through one :class:`~ksb.sim.psf.PSFModel`.

    Parameters
    ----------
    psf : ksb.sim.psf.PSFModel
    threshold : float
        Surface brightness (ADU per pixel) below which wings are cut; 0 cuts
        every component at its ``LOST_MAX`` radius and uses the largest
        stamps the PSF wings need.
    keep : float
        Every component keeps at least this fraction of its light.
    max_size : int
        Largest stamp.
    """

    def __init__(self, psf, threshold, keep=KEEP, max_size=SIZES[-1]):
        self.psf = psf
        self.threshold = float(threshold)
        self.keep = min(float(keep), 1 - LOST_MAX)
        self.sizes = np.array([s for s in SIZES if s <= max_size] or [SIZES[0]])
        self._env = None
        #: Hankel-transform tables of the profiles, by Sersic n (built when needed)
        self.tables = {}

    # -- sizes -----------------------------------------------------------------
    def _envelope(self):
        """(radius, max PSF value at that radius or beyond), radius ascending,
        the largest tabulated radius, and the radius holding ``PSF_EE`` of the
        PSF's light."""
        if self._env is None:
            n = 255
            img = self.psf.image(n)
            c = n // 2
            yy, xx = np.mgrid[:n, :n] - c
            r = np.hypot(xx, yy).ravel()
            order = np.argsort(r)[::-1]
            env = np.maximum.accumulate(np.abs(img).ravel()[order])[::-1]
            rs = r[order][::-1]
            ee = np.cumsum(img.ravel()[order][::-1])
            r_ee = float(rs[min(np.searchsorted(ee, PSF_EE), len(rs) - 1)])
            self._env = (rs, env, float(c), r_ee)
        return self._env

    def psf_radius(self, flux):
        """Radius (pixels) beyond which ``flux`` x PSF envelope < threshold,
        and at least the radius holding ``PSF_EE`` of the PSF's light."""
        r, env, rmax, r_ee = self._envelope()
        flux = np.asarray(flux, float)
        if self.threshold <= 0:
            return np.full(flux.shape, float(self.sizes[-1]))
        level = self.threshold / np.maximum(flux, 1e-300)
        # first radius (ascending) whose envelope is below the level
        k = np.searchsorted(-env, -level, side="right")
        out = np.where(k < len(r), r[np.minimum(k, len(r) - 1)], rmax)
        # beyond the tabulated field: extrapolate the envelope as r^-3
        beyond = k >= len(r)
        if beyond.any():
            out[beyond] = rmax * (flux[beyond] * env[-1] / self.threshold) ** (1 / 3)
        return np.maximum(out, r_ee)

    def _table(self, n, beta, kappa_max):
        key = round(float(n), 3)
        t = self.tables.get(key)
        if t is None or t.kappa_max < kappa_max:
            c0 = radius_enclosing(n, beta, self.keep)
            c1 = radius_enclosing(n, beta, 1 - LOST_MAX)
            t = TruncatedProfileFT(n, beta, c0, c1, kappa_max * 1.02)
            self.tables[key] = t
        return t

    def _truncation(self, flux, a, q, n, beta, lo, hi):
        """Isophotal truncation radius (units of a) of components."""
        if self.threshold <= 0:
            return np.full(flux.shape, hi)
        peak_norm = 2 * np.pi * radial_integral(n, beta) * a * a * q
        with np.errstate(divide="ignore", invalid="ignore"):
            arg = np.log(flux / (self.threshold * peak_norm)) / beta
        c = np.where(arg > 0, np.maximum(arg, 0) ** n, lo)
        return np.clip(np.nan_to_num(c, nan=lo), lo, hi)

    def plan(self, src):
        """Stamp size and truncation rung of every object.

        Returns
        -------
        dict with ``size`` (n,), ``bulge_rung``, ``disk_rung`` (n,) and the
        radius ``radius`` (n,) the stamp must hold.
        """
        n = len(src)
        kmax = 2 * np.pi * self.psf.frequency_max()
        radius = np.zeros(n)
        bulge_rung = np.zeros(n, np.intp)
        disk_rung = np.zeros(n, np.intp)
        gal = src.kind == BULGE_DISK
        has_b = gal & (src.bt > 0)
        has_d = gal & (src.bt < 1)
        for nn in np.unique(src.bulge_n[has_b]):
            sel = has_b & (src.bulge_n == nn)
            beta = sersic_b(nn)
            t = self._table(nn, beta, kmax * src.bulge_a[sel].max())
            c = self._truncation(src.flux[sel] * src.bt[sel], src.bulge_a[sel],
                                 src.bulge_q[sel], nn, beta, t.c[0], t.c[-1])
            bulge_rung[sel] = t.index(c)
            radius[sel] = np.maximum(radius[sel], t.c[bulge_rung[sel]] * src.bulge_a[sel])
        if has_d.any():
            t = self._table(1.0, 1.0, kmax * src.disk_a[has_d].max())
            c = self._truncation(src.flux[has_d] * (1 - src.bt[has_d]), src.disk_a[has_d],
                                 src.disk_q[has_d], 1.0, 1.0, t.c[0], t.c[-1])
            disk_rung[has_d] = t.index(c)
            radius[has_d] = np.maximum(radius[has_d], t.c[disk_rung[has_d]] * src.disk_a[has_d])
        gau = src.kind == GAUSSIAN
        if gau.any():
            f = src.flux[gau]
            a, q = src.disk_a[gau], src.disk_q[gau]
            with np.errstate(divide="ignore", invalid="ignore"):
                arg = np.log(f / (max(self.threshold, 1e-300) * np.pi * a * a * q))
            c = np.clip(np.sqrt(np.maximum(np.nan_to_num(arg), 0)), *GAUSS_C)
            if self.threshold <= 0:
                c = np.full(len(f), GAUSS_C[1])
            radius[gau] = c * a
        radius += self.psf_radius(src.flux) + 1.0
        k = np.searchsorted(self.sizes, 2 * radius + 1)
        size = self.sizes[np.minimum(k, len(self.sizes) - 1)]
        return {"size": size, "radius": radius, "bulge_rung": bulge_rung,
                "disk_rung": disk_rung}

    # -- drawing -----------------------------------------------------------------
    def _profile_ft(self, src, plan, idx, kx, ky):
        """T(k) of objects ``idx`` on the grid (kx, ky) in radians/pixel.

        In float32 (the image is float32; T is needed to ~1e-6 of the flux):
        half the memory traffic of this, the costliest step.
        """
        shape = (len(idx), ky.shape[1], kx.shape[2])
        out = np.zeros(shape, np.float32)
        kx, ky = kx.astype(np.float32), ky.astype(np.float32)
        f4 = np.float32
        kind = src.kind[idx]
        out[kind == POINT] = 1.0
        bt = src.bt[idx]
        gal = kind == BULGE_DISK
        sel = np.flatnonzero(gal & (bt > 0))
        for nn in np.unique(src.bulge_n[idx[sel]]):
            s = sel[src.bulge_n[idx[sel]] == nn]
            j = idx[s]
            kap = ellipse_kappa2(kx, ky, f4(src.bulge_a[j, None, None]),
                                 f4(src.bulge_q[j, None, None]), f4(src.bulge_pa[j, None, None]))
            t = self.tables[round(float(nn), 3)]
            out[s] += f4(bt[s, None, None]) * t(kap, plan["bulge_rung"][j, None, None])
        s = np.flatnonzero(gal & (bt < 1))
        if len(s):
            j = idx[s]
            kap = ellipse_kappa2(kx, ky, f4(src.disk_a[j, None, None]),
                                 f4(src.disk_q[j, None, None]), f4(src.disk_pa[j, None, None]))
            t = self.tables[1.0]
            out[s] += f4(1 - bt[s, None, None]) * t(kap, plan["disk_rung"][j, None, None])
        s = np.flatnonzero(kind == GAUSSIAN)
        if len(s):
            j = idx[s]
            kap = ellipse_kappa2(kx, ky, f4(src.disk_a[j, None, None]),
                                 f4(src.disk_q[j, None, None]), f4(src.disk_pa[j, None, None]))
            out[s] = gaussian_ft(kap)
        return out

    def stamps(self, src, plan, idx, n, origin=(0.0, 0.0)):
        """Draw objects ``idx`` (all of stamp size n) on n x n stamps.

        Returns
        -------
        stamps : ndarray (len(idx), n, n)
        ix0, iy0 : int arrays
            Array coordinates of each stamp's pixel (0, 0).
        """
        import scipy.fft as sfft
        x, y = src.x[idx], src.y[idx]
        ix0 = np.rint(x).astype(np.intp) - n // 2
        iy0 = np.rint(y).astype(np.intp) - n // 2
        dx, dy = x - ix0, y - iy0
        fy = sfft.fftfreq(n)
        fx = sfft.rfftfreq(n)
        otf = self.psf.stamp_otf(n)  # (shifts, nodes, n, n//2+1)
        if self.psf.nnodes > 1:
            w = self.psf.weights(x + origin[0], y + origin[1])
        spec = np.zeros((len(idx), n, len(fx)), complex)
        for s, (sx, sy) in enumerate(self.psf.shifts):
            gx, gy = fx + sx, fy + sy
            prof = self._profile_ft(src, plan, idx, 2 * np.pi * gx[None, None, :],
                                    2 * np.pi * gy[None, :, None])
            phase = (np.exp(-2j * np.pi * dy[:, None] * gy[None, :])[:, :, None]
                     * np.exp(-2j * np.pi * dx[:, None] * gx[None, :])[:, None, :])
            if self.psf.nnodes > 1:
                o = np.tensordot(w, otf[s], axes=(1, 0))
            else:
                o = otf[s, 0][None]
            # (flux prof) phase o, in place: the same products in the same order
            phase *= src.flux[idx, None, None] * prof
            del prof
            phase *= o
            spec += phase
            del phase
        return (sfft.irfft2(spec, s=(n, n), workers=threads.workers(), overwrite_x=True),
                ix0, iy0)

    def render(self, src, out, origin=(0.0, 0.0), plan=None, progress=None):
        """Add the objects into the 2-D array ``out`` (in place).

        Parameters
        ----------
        src : Sources
            Positions in ``out``'s 0-based coordinates.
        out : ndarray (H, W)
            Rows contiguous, not necessarily adjacent (the row-strided image
            of an :class:`~ksb.sim.aureole.FFTCanvas` will do).
        origin : (float, float)
            Image coordinates (0-based) of ``out[0, 0]``, for the PSF's field
            position.
        plan : dict, optional
            From :meth:`plan` (computed if not given).
        progress : callable(int), optional
            Called with the number of objects done after each batch.

        Returns
        -------
        dict
            The plan used.
        """
        if out.ndim != 2 or out.strides[1] != out.itemsize or out.strides[0] % out.itemsize:
            raise KsbValueError("the output array must be 2-D with contiguous rows", "out")
        if plan is None:
            plan = self.plan(src)
        H, W = out.shape
        size = plan["size"]
        for n in np.unique(size):
            group = np.flatnonzero(size == n)
            # skip objects whose stamp misses the array
            ix = np.rint(src.x[group]).astype(np.intp)
            iy = np.rint(src.y[group]).astype(np.intp)
            h = n // 2
            keep = (ix + h >= 0) & (ix - h < W) & (iy + h >= 0) & (iy - h < H)
            group = group[keep]
            group = group[np.argsort(src.y[group], kind="stable")]
            per = max(1, CHUNK // (n * (n // 2 + 1)))
            # the order of the additions (overlapping stamps round their sum)
            # is that of blocks of ORDER elements: each block's stamps that lie
            # wholly inside, in order, then those cut by the edge
            block = max(1, ORDER // (n * (n // 2 + 1)))
            for first in range(0, len(group), block):
                cut = []
                part = group[first:first + block]
                for start in range(0, len(part), per):
                    idx = part[start:start + per]
                    st, ix0, iy0 = self.stamps(src, plan, idx, int(n), origin)
                    inside = (ix0 >= 0) & (ix0 + n <= W) & (iy0 >= 0) & (iy0 + n <= H)
                    if inside.all():
                        _paste(out, st, ix0, iy0)
                    else:
                        _paste(out, st[inside], ix0[inside], iy0[inside])
                        cut.append((st[~inside], ix0[~inside], iy0[~inside]))
                    del st
                    if progress is not None:
                        progress(len(idx))
                for st, ix0, iy0 in cut:
                    _paste(out, st, ix0, iy0)
        return plan


def _paste(out, stamps, ix0, iy0):
    """Add stamps (m, n, n) with pixel (0, 0) at out[iy0, ix0]; clip at the edges.

    One unbuffered ``np.add.at`` over all the pixels (overlapping stamps add
    up, in the order of the stamps); ``out`` has contiguous rows, ``stride``
    elements apart.
    """
    H, W = out.shape
    stride = out.strides[0] // out.itemsize
    n = stamps.shape[1]
    off = np.arange(n)
    inside = (ix0 >= 0) & (ix0 + n <= W) & (iy0 >= 0) & (iy0 + n <= H)
    # the rows and the gaps between them, as one flat array (a view)
    flat_out = np.lib.stride_tricks.as_strided(out, ((H - 1) * stride + W,), (out.itemsize,))
    # stamps wholly inside: one index per pixel, no mask
    corner = iy0[inside] * stride + ix0[inside]
    flat = corner[:, None, None] + (off * stride)[None, :, None] + off[None, None, :]
    np.add.at(flat_out, flat.ravel(), stamps[inside].ravel())
    if not inside.all():
        part = ~inside
        jj = iy0[part, None] + off
        ii = ix0[part, None] + off
        ok = ((jj >= 0) & (jj < H))[:, :, None] & ((ii >= 0) & (ii < W))[:, None, :]
        pf = jj[:, :, None] * stride + ii[:, None, :]
        np.add.at(flat_out, pf[ok], stamps[part][ok])
