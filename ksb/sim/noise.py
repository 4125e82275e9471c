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
