# The analysis chain as it was before the position-cut study (make posdiff):
# the weighted centroid of eq. (16) iterated and dpos its distance
# from the peak, which keeps 15 galaxies per arcmin^2 at PSF_1 where the
# paper has 40; weights on the rescaled (rg, log10 S/N) space; P^g_s > 0.
# make table CHAIN=configs/chain-iterate.yaml WORK=... reproduces it.
findpeaks:
  nu_min: 4.0
  rf_min: 0.5
  rf_max: 20.0
  dlnr: 0.2
  rg_scale: ksb
  newton: hessian
measure:
  box_factor: 3.0
  centroid: iterate
psffit:
  order: 2
  clip_nsigma: 1.0
  scales: [1, 2, 3, 4, 5, 6, 7, 8, 9]
shear:
  knn: 20
  knn_scale: spread
  snr_axis: log
  pg_min: 0.0
  nboot: 200
  max_dpos: 0.1
