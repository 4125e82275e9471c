# PSF_8 of Erben et al. (2001), fig. 13: defocusing d80 0.05",
# quadratic aberration d80 0.61".
# Directions: the quadratic term is 4-fold (no spin-2 ellipticity, but the
# square outer contours of the figure); put at 0 deg (quad_0; SkyMaker
# itself ignores QUA00_D80 and uses QUA22_D80 in its place, we do not).
# Table 2: (0.00, 0.00).  Measured: (0.000, 0.000).
skymaker:
  psf:
    defocus: [0.05]
    quad_0: [0.61]
