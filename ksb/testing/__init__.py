"""Test objects shared by the test suite and the benchmarks (as ngmix's test sims).

Not part of the analysis: nothing in :mod:`ksb` outside this package and
:mod:`ksb.bench` imports it.  The GalSim modules need the ``[test]`` extra
(``pip install -e '.[test]'``); GalSim is imported by them only, so this
package itself imports nothing.

* :mod:`.gaussians` -- mixtures of elliptical Gaussians with closed-form
  weighted moments (numpy only): the exact oracle of the KSB sums;
* :mod:`.galsim_fields` -- GalSim fields of galaxies and stars at known
  positions (detection tests, ``make bench-findpeaks``);
* :mod:`.galsim_shear_fields` -- GalSim fields with a known shear, stars on
  a locus and galaxies in ring pairs (PSF-fit and shear tests,
  ``make bench-shear``);
* :mod:`.galsim_optics` -- GalSim's model of ksb.sim's telescope PSF (the
  oracle of the optics tests, the peer of ``make bench-skymaker``);
* :mod:`.chain` -- image -> peaks -> shapes -> PSF -> shear through the
  console tools, and the fit of m and c;
* :mod:`.slurm` -- a one-node Slurm cluster on this machine, started and
  stopped by the test of ``make slurm-grid``.
"""
