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
frame shine in) is convolved with this kernel by FFT, in place
(:class:`FFTCanvas`).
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
    """Convolve ``image`` with ``kernel`` (circularly, by FFT); a new array.

    Pixels closer than the kernel radius to an edge receive wrapped light:
    keep a margin of that radius around the region you use.  The numbers are
    those of ``irfft2(rfft2(image, s) * rfft2(kernel wrapped, s))`` on the
    padded size ``s`` (:class:`FFTCanvas`, which computes them in place).
    """
    canvas = FFTCanvas(*image.shape)
    canvas.image[...] = image
    canvas.convolve(kernel)
    return canvas.image


#: complex elements per block of rows or columns of an in-place FFT (16 bytes each)
BLOCK = 1 << 16


class FFTCanvas:
    """A float64 image that holds its own 2-D real FFT: convolution in place.

    The image (``.image``, ``(ny, nx)``) is a view of a buffer whose rows are
    padded to ``2 (sx // 2 + 1)`` floats, so that a row's real FFT fits in
    the row itself, and which has ``sy`` rows (``sy``, ``sx`` the fast FFT
    sizes of ``ny``, ``nx``).  :meth:`convolve` transforms the rows in place,
    then blocks of columns (each block forward, times the kernel's transform
    of the same columns, back), then the rows back: beside the buffer it
    needs a few blocks of :data:`BLOCK` elements, where
    ``irfft2(rfft2(image, s) * rfft2(kernel, s))`` holds five arrays of the
    padded size (a 2448^2 canvas: 48 MB in all, against 290 MB).  The
    result is bit for bit that formula's: the same one-dimensional
    transforms in the same order (rows, then columns), the same
    normalisation, applied once at the end.  A canvas is used once: write
    the image, convolve, read it (the padding must still be zero).
    """

    def __init__(self, ny, nx):
        import scipy.fft as sfft
        self.shape = (int(ny), int(nx))
        self.fft_shape = (sfft.next_fast_len(self.shape[0], real=True),
                          sfft.next_fast_len(self.shape[1], real=True))
        sy, sx = self.fft_shape
        self._buf = np.zeros((sy, 2 * (sx // 2 + 1)))
        #: the image (ny, nx): a row-strided view, writable
        self.image = self._buf[:ny, :nx]

    def scratch(self, shape, dtype):
        """An array of ``shape`` and ``dtype`` over the start of the buffer.

        For results written row by row over an image that is read row by
        row (:func:`ksb.sim.noise.noisy_image`): with an item of at most 8
        bytes, row ``r`` of it ends before row ``r + 1`` of :attr:`image`
        begins, so it only overwrites rows already used.
        """
        dtype = np.dtype(dtype)
        n = int(np.prod(shape)) * dtype.itemsize
        if dtype.itemsize > self._buf.itemsize or n > self._buf.nbytes:
            raise ValueError("the scratch array does not fit the canvas")
        return self._buf.reshape(-1).view(np.uint8)[:n].view(dtype).reshape(shape)

    def _row_blocks(self, lo, hi):
        step = max(1, BLOCK // self._buf.shape[1])
        return ((r, min(r + step, hi)) for r in range(lo, hi, step))

    def convolve(self, kernel, rows=None):
        """Convolve the image with ``kernel`` (odd square, centred), in place.

        Parameters
        ----------
        kernel : ndarray (2 r + 1, 2 r + 1)
        rows : (int, int), optional
            Only these image rows (``lo, hi``) are needed afterwards: the
            others are left holding their transform, not image values.
        """
        import scipy.fft as sfft
        ny = self.shape[0]
        sy, sx = self.fft_shape
        lo, hi = (0, ny) if rows is None else rows
        buf = self._buf
        nw = threads.workers()
        spec = buf.view(complex)  # (sy, sx // 2 + 1)
        # rows: real FFT of each image row, in place (the padding rows are 0)
        for a, b in self._row_blocks(0, ny):
            spec[a:b] = sfft.rfft(buf[a:b, :sx], axis=1, workers=nw)
        # the kernel centred on pixel (0, 0), wrapped: its rows' transforms
        r = kernel.shape[0] // 2
        idx = np.arange(-r, r + 1)
        krows = np.empty((len(idx), spec.shape[1]), complex)
        step = max(1, BLOCK // sx)
        for a in range(0, len(idx), step):
            part = np.zeros((min(step, len(idx) - a), sx))
            part[:, idx % sx] = kernel[a:a + step]
            krows[a:a + step] = sfft.rfft(part, axis=1, workers=nw)
        kidx = idx % sy
        # columns: forward, times the kernel's transform, back (unnormalised)
        nh = spec.shape[1]
        step = max(1, BLOCK // sy)
        for a in range(0, nh, step):
            b = min(a + step, nh)
            k = np.zeros((sy, b - a), complex)
            k[kidx] = krows[:, a:b]
            k = sfft.fft(k, axis=0, workers=nw, overwrite_x=True)
            col = sfft.fft(spec[:, a:b], axis=0, workers=nw)
            col *= k
            spec[:, a:b] = sfft.ifft(col, axis=0, norm="forward", workers=nw,
                                     overwrite_x=True)
        # rows back; irfft2's one normalisation, 1 / (sy sx) as it rounds it
        norm = np.float64(1 / np.longdouble(sy * sx))
        for a, b in self._row_blocks(lo, hi):
            row = sfft.irfft(spec[a:b], n=sx, axis=1, norm="forward", workers=nw)
            row *= norm
            buf[a:b, :sx] = row
        return self.image
