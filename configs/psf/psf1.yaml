# PSF_1 of Erben et al. (2001), fig. 13: no defect.  The pupil
# (3.5 m, 1 m obstruction, 4 arms at 30 deg) and the 0.7" seeing alone; the
# rest of the image is the paper's (ksb-skymaker defaults, configs/skymaker.yaml).
# Table 2: (chi1, chi2) = (0.00, 0.00).  Measured (ksb.experiments.psfcheck,
# stars' rg from the Mexican-hat scale space): (0.000, 0.000).
skymaker:
  psf:
    seeing: 0.7
