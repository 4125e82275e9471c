"""Cut postage stamps and pixel lists for many objects at once.

The image is padded once, so that every stamp is a plain gather with fancy
indexing (no Python loop over objects or pixels).  Alongside the pixel
values a status array says, per pixel, whether it is off the image, bad
(NaN or masked) or saturated; the measurement turns those into flags.
Internally pixel (iy, ix) of the array has its centre at 0-based
coordinates (x, y) = (ix, iy); FITS coordinates are these plus one.
"""

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

OFF_IMAGE = np.uint8(1)
BAD = np.uint8(2)
SATURATED = np.uint8(4)


class PaddedImage:
    """An image padded by ``pad`` pixels, with a per-pixel status.

    Parameters
    ----------
    image : ndarray (ny, nx)
        Pixel values (NaN = bad).
    pad : int
        Padding on every side; stamps reaching further than that from the
        image are clipped to the padded frame (and flagged off-image).
    mask : ndarray of bool, optional
        True where a pixel is bad (in addition to NaN).
    saturate : float, optional
        Pixels >= this are saturated.
    variance : ndarray (ny, nx), optional
        Noise variance per pixel (a weight map's 1 / w), cut into stamps
        alongside the values by :meth:`variance_stamps` (0 off the image
        and at bad pixels: they carry neither light nor noise).
    """

    def __init__(self, image, pad, mask=None, saturate=None, variance=None):
        image = np.asarray(image)
        self.shape = image.shape
        self.pad = int(pad)
        p = self.pad
        bad = ~np.isfinite(image)
        if mask is not None:
            bad |= np.asarray(mask, dtype=bool)
        # A float32 image stays float32 (half the memory traffic of the
        # gathers); anything else is float64.  Stamps are float64 for the
        # arithmetic.  Off-image and bad pixels are NaN here, 0 in the stamps.
        dt = np.float32 if image.dtype == np.float32 else np.float64
        # the padded arrays made directly, each pixel written once (no
        # image-sized temporaries, no boolean-indexed writes)
        ny, nx = image.shape
        self.data = np.empty((ny + 2 * p, nx + 2 * p), dt)
        _fill_border(self.data, p, np.nan)
        inner = self.data[p:p + ny, p:p + nx]
        inner[...] = image
        any_bad = bool(bad.any())
        if any_bad:
            np.copyto(inner, np.nan, where=bad)
        self.status = np.empty(self.data.shape, np.uint8)
        _fill_border(self.status, p, OFF_IMAGE)
        status = self.status[p:p + ny, p:p + nx]
        np.multiply(bad, BAD, out=status)  # BAD where bad, 0 elsewhere
        if saturate is not None:
            with np.errstate(invalid="ignore"):
                status |= (image >= saturate).view(np.uint8) * SATURATED
        self.variance = None
        if variance is not None:
            self.variance = np.zeros(self.data.shape)
            inner = self.variance[p:p + ny, p:p + nx]
            inner[...] = np.asarray(variance, dtype=np.float64)
            inner[bad] = 0.0

    def variance_stamps(self, ix0, iy0, half):
        """The variance in the stamps of :meth:`stamps` (N, n, n), float64."""
        n = 2 * half + 1
        iy = self._clip(np.asarray(iy0) - half, 0, n)
        ix = self._clip(np.asarray(ix0) - half, 1, n)
        return sliding_window_view(self.variance, (n, n))[iy, ix].astype(np.float64)

    def stamps(self, ix0, iy0, half):
        """Square stamps of side ``2 half + 1`` centred on integer pixels.

        Parameters
        ----------
        ix0, iy0 : ndarray of int (N,)
            0-based centre pixels.
        half : int
            Half-size.

        Returns
        -------
        values : ndarray (N, n, n) float64 (bad and off-image pixels are NaN)
        status : ndarray (N, n, n) uint8
        """
        n = 2 * half + 1
        iy = self._clip(np.asarray(iy0) - half, 0, n)
        ix = self._clip(np.asarray(ix0) - half, 1, n)
        # a view of every n x n window; indexing it copies whole rows
        values = sliding_window_view(self.data, (n, n))[iy, ix].astype(np.float64)
        status = sliding_window_view(self.status, (n, n))[iy, ix]
        return values, status

    def pixels(self, ix0, iy0, offsets):
        """Pixel lists at the same (dx, dy) offsets around each centre.

        Parameters
        ----------
        ix0, iy0 : ndarray of int (N,)
        offsets : ndarray of int (m, 2)
            (dx, dy) pairs.

        Returns
        -------
        values : ndarray (N, m) float32, NaN where the pixel is off-image or bad
        """
        width = self.data.shape[1]
        iy = self._clip(np.asarray(iy0), 0)
        ix = self._clip(np.asarray(ix0), 1)
        flat = (iy * width + ix)[:, None] + (offsets[:, 1] * width + offsets[:, 0])[None, :]
        return np.take(self.data, np.clip(flat, 0, self.data.size - 1))

    def _clip(self, idx, axis, size=1):
        """Index into the padded frame, kept inside it (for a window of ``size``)."""
        idx = idx + self.pad
        return np.clip(idx, 0, self.shape[axis] + 2 * self.pad - size)


def _fill_border(arr, p, value):
    """Set the outer ``p`` rows and columns of ``arr`` to ``value``."""
    arr[:p] = value
    arr[arr.shape[0] - p:] = value
    arr[:, :p] = value
    arr[:, arr.shape[1] - p:] = value


def annulus_offsets(r_in, r_out, max_pixels=None):
    """Integer (dx, dy) offsets with r_in <= r < r_out, optionally thinned.

    Thinning keeps every k-th offset in a fixed order, so that the sample
    stays spread around the whole annulus.
    """
    h = int(np.ceil(r_out))
    yy, xx = np.mgrid[-h:h + 1, -h:h + 1]
    r = np.hypot(xx, yy)
    sel = (r >= r_in) & (r < r_out)
    off = np.stack([xx[sel], yy[sel]], axis=1)
    if max_pixels and len(off) > max_pixels:
        step = int(np.ceil(len(off) / max_pixels))
        off = off[::step]
    return off
