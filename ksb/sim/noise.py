"""Sky background, photon and read-out noise, saturation (paper appendix, "Final image").

"A uniform sky background with surface brightness mu_I = 19.9 mag/arcsec^2
is added to the image.  Surface brightnesses are then converted to ADUs
assuming ... a magnitude zero-point of 32.6 mag and an equivalent
conversion factor of 36 e-/ADU.  Poissonian photon white noise and Gaussian
read-out white noise realisations are eventually applied."

The image is kept in ADU: ``magzp`` is the magnitude of 1 ADU, ``gain``
converts to (equivalent) electrons for the Poisson draw, and the read-out
noise ``ron`` is in electrons.
"""

import numpy as np

from ..errors import KsbValueError

#: the noise models of :func:`add_noise`
NOISE_MODELS = ("poisson", "gaussian", "none")


def sky_level(sky_mag, magzp, pixscale):
    """Sky per pixel (ADU) for a surface brightness in mag/arcsec^2."""
    return 10.0 ** (0.4 * (magzp - sky_mag)) * pixscale * pixscale


def noise_sigma(sky, gain, ron):
    """Sky-limited noise sigma per pixel (ADU): sqrt(sky gain + ron^2) / gain."""
    if gain <= 0:
        return 0.0
    return float(np.sqrt(max(sky, 0.0) * gain + ron * ron) / gain)


def add_noise(image, sky, gain, ron, rng, model="poisson", sigma=None):
    """Noise realisation on a noise-free image (ADU, sky not included), in place.

    Parameters
    ----------
    image : ndarray
        Noise-free object light (ADU); the sky is added here.
    sky : float
        Sky level (ADU per pixel).
    gain : float
        e-/ADU.
    ron : float
        Read-out noise (e-).
    rng : numpy.random.Generator
    model : str
        ``"poisson"``: Poisson photon noise on sky + objects (in electrons)
        plus Gaussian read-out noise; ``"gaussian"``: Gaussian noise of
        constant ``sigma`` (default: :func:`noise_sigma`) on top of sky +
        objects; ``"none"``: sky only.
    sigma : float, optional
        Gaussian-model sigma (ADU).

    Returns
    -------
    ndarray
        ``image`` (modified): sky + objects + noise, in ADU.
    """
    if model not in NOISE_MODELS:
        raise KsbValueError(f"unknown noise model {model!r} (one of "
                            f"{', '.join(NOISE_MODELS)})", "model")
    image += sky
    if model == "poisson":
        electrons = np.clip(image * gain, 0.0, None)
        noisy = rng.poisson(electrons).astype(float)
        if ron > 0:
            noisy += rng.normal(0.0, ron, image.shape)
        image[...] = noisy / gain
    elif model == "gaussian":
        s = noise_sigma(sky, gain, ron) if sigma is None else sigma
        image += rng.normal(0.0, s, image.shape)
    return image


#: pixels per block of :func:`noisy_image` (a few float64 temporaries of this size)
BLOCK = 1 << 16


def noisy_image(image, sky, gain, ron, rng, model="poisson", sigma=None, add_sky=True,
                saturate=None, dtype=np.float32, out=None):
    """The final image of :func:`add_noise`, made in blocks of rows: a new array.

    The same numbers as ``add_noise(image, ...)``, then ``- sky`` unless
    ``add_sky``, the clip at ``saturate`` (None or 0: none) and the cast to
    ``dtype``, bit for bit: the random streams are drawn in the same order
    (every Poisson number before the first read-out one, each in C order),
    so no whole-image temporary is needed.  ``image`` (noise-free, ADU, any
    row stride) is used as scratch.

    Parameters
    ----------
    out : ndarray, optional
        Where to write the result (the shape of ``image``; default: a new
        array of ``dtype``).  It may share memory with ``image`` if each of
        its blocks of rows ends before the next block of ``image`` begins
        (:meth:`ksb.sim.aureole.FFTCanvas.scratch`): block ``b`` of the
        result is written when block ``b`` of ``image`` has been read.

    Returns
    -------
    ndarray (dtype), the shape of ``image``
    """
    if model not in NOISE_MODELS:
        raise KsbValueError(f"unknown noise model {model!r} (one of "
                            f"{', '.join(NOISE_MODELS)})", "model")
    ny, nx = image.shape
    step = max(1, BLOCK // max(nx, 1))
    blocks = [slice(a, min(a + step, ny)) for a in range(0, ny, step)]
    if out is None:
        out = np.empty(image.shape, dtype)
    s = noise_sigma(sky, gain, ron) if sigma is None else sigma
    for b in blocks:
        x = image[b]
        x += sky
        if model == "poisson":
            x[...] = rng.poisson(np.clip(x * gain, 0.0, None))
        elif model == "gaussian":
            x += rng.normal(0.0, s, x.shape)
    for b in blocks:
        x = image[b]
        if model == "poisson":
            if ron > 0:
                x += rng.normal(0.0, ron, x.shape)
            x /= gain
        if not add_sky:
            x -= sky
        if saturate is not None and saturate > 0:
            np.minimum(x, saturate, out=x)
        out[b] = x
    return out
