# ksb-skymaker defaults: the image of Erben et al. (2001), sect. 6.1 and
# appendix.  A 12 x 600 s I-band CFH12K stack: 2048^2 pixels of 0.206",
# zero-point 32.6, 36 e-/ADU, sky 19.9 mag/arcsec^2, 0.7" seeing on a 3.5 m
# telescope with a 1 m central obstruction and 4 spider arms at 30 deg.
# These are also the built-in defaults; the file spells them out.
# Run:  ksb-skymaker CATALOG.fits -c configs/skymaker.yaml -o image.fits --seed 1
skymaker:
  nx: 2048
  ny: 2048
  pixscale: 0.206          # arcsec/pixel
  magzp: 32.6              # magnitude of 1 ADU
  gain: 36.0               # e-/ADU (equivalent, for the 12-exposure mean)
  ron: 17.3                # e-: 12 reads of 5 e-
  saturate: 65535.0        # ADU
  exptime: 7200.0          # s (header only)
  sky_mag: 19.9            # mag/arcsec^2 -> 5102 ADU/pixel, sigma 11.9 ADU
  add_sky: true
  noise: poisson
  galaxy_model: bulge_disk
  trunc: 0.05              # galaxy wings cut at the isophote of 0.05 sigma_sky ...
  trunc_keep: 0.995        # ... keeping at least 99.5 % of each component's light
  stars:
    density: 42000.0       # per deg^2 to I = 25
    slope: 0.3             # d log N / dm
    bright: 15.0
    faint: 25.0
  aureole:
    sb: 16.0               # mag/arcsec^2 at 1' from a 0-mag star
    radius: 200            # pixels; also the margin where objects shine in
  wcs:                     # TAN WCS in the header, CRPIX at the image centre
    ra: 150.0              # deg (ICRS) at the centre
    dec: 2.0               # deg
    rotation: 0.0          # deg from +y to north, counter-clockwise: north up, east left
  psf:
    model: optical
    seeing: 0.7            # arcsec, atmospheric FWHM (long-exposure Kolmogorov)
    wavelength: 0.8        # micron
    m1: 3.5                # m
    m2: 1.0                # m
    arms: 4
    arm_width: 20.0        # mm
    arm_angle: 30.0        # deg from +x
    optics_size: 256       # pixels: field of the optical PSF computation
