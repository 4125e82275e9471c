# The Gaussian mode of Erben et al. (2001), sect. 4: Gaussian galaxies
# I = A exp(-x'^2/a^2 - y'^2/b^2) (a, b and the angle of each galaxy's
# dominant component in the catalogue) through a Gaussian PSF with
# a* = b* = 2.012 pixels on 0.2" pixels, and Gaussian sky noise of
# sigma 13 ADU on a sky-subtracted image.
# (The paper calls a* = 2.012 px "0.7 arcsec seeing"; exp(-r^2/a^2) has
# FWHM 1.665 a, so 0.7" at 0.2"/px would be a* = 2.102: we keep the paper's
# number.)
skymaker:
  pixscale: 0.2
  galaxy_model: gaussian
  noise: gaussian
  noise_sigma: 13.0        # ADU
  add_sky: false
  aureole:
    radius: 0
  psf:
    model: gaussian
    gauss_a: 2.012         # pixels
    gauss_b: 2.012
    gauss_angle: 0.0
    pixel: true
