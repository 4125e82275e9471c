"""Cut postage stamps and pixel lists for many objects at once.

The image is padded once, so that every stamp is a plain gather with fancy
indexing (no Python loop over objects or pixels).  Alongside the pixel
values a status array says, per pixel, whether it is off the image, bad
(NaN or masked) or saturated; the measurement turns those into flags.
Internally pixel (iy, ix) of the array has its centre at 0-based
coordinates (x, y) = (ix, iy); FITS coordinates are these plus one.
"""

import numpy as np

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
    """

    def __init__(self, image, pad, mask=None, saturate=None):
        image = np.asarray(image, dtype=np.float64)
        self.shape = image.shape
        self.pad = int(pad)
        p = self.pad
        status = np.zeros(image.shape, dtype=np.uint8)
        bad = ~np.isfinite(image)
        if mask is not None:
            bad |= np.asarray(mask, dtype=bool)
        status[bad] |= BAD
        if saturate is not None:
            with np.errstate(invalid="ignore"):
                status[image >= saturate] |= SATURATED
        self.data = np.pad(np.where(bad, 0.0, image), p, constant_values=0.0)
        self.status = np.pad(status, p, constant_values=OFF_IMAGE)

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
        values : ndarray (N, n, n) float64 (bad and off-image pixels are 0)
        status : ndarray (N, n, n) uint8
        """
        ar = np.arange(-half, half + 1)
        iy = self._clip(np.asarray(iy0)[:, None] + ar[None, :], 0)
        ix = self._clip(np.asarray(ix0)[:, None] + ar[None, :], 1)
        rows = iy[:, :, None]
        cols = ix[:, None, :]
        return self.data[rows, cols], self.status[rows, cols]

    def pixels(self, ix0, iy0, offsets):
        """Pixel lists at the same (dx, dy) offsets around each centre.

        Parameters
        ----------
        ix0, iy0 : ndarray of int (N,)
        offsets : ndarray of int (m, 2)
            (dx, dy) pairs.

        Returns
        -------
        values : ndarray (N, m), NaN where the pixel is off-image or bad
        """
        iy = self._clip(np.asarray(iy0)[:, None] + offsets[None, :, 1], 0)
        ix = self._clip(np.asarray(ix0)[:, None] + offsets[None, :, 0], 1)
        vals = self.data[iy, ix]
        st = self.status[iy, ix]
        return np.where(st & (OFF_IMAGE | BAD), np.nan, vals)

    def _clip(self, idx, axis):
        idx = idx + self.pad
        return np.clip(idx, 0, self.shape[axis] + 2 * self.pad - 1)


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
