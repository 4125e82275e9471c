"""ksb.sim.render: galaxies and stars drawn in Fourier space.

Exact checks first (flux, centroid and unweighted second moments of the
truncated profile convolved with a Gaussian PSF and the pixel have closed
forms), then GalSim drawing the same truncated Sersic bulge + disk through
the same PSF, then the bookkeeping (batches, edges, stamp sizes).
"""

import galsim
import numpy as np
import pytest
from scipy.integrate import quad

from ksb.sim.profiles import sersic_b
from ksb.sim.psf import Aberrations, PSFConfig, PSFModel
from ksb.sim.render import BULGE_DISK, GAUSSIAN, POINT, Renderer, Sources

PIX = 0.206
A_PSF = 2.012
GAUSS = PSFModel(PSFConfig(model="gaussian", gauss_a=A_PSF, gauss_b=A_PSF), PIX, (300, 300))

GALAXIES = [  # bt, n, re, qb, pab, h, qd, pad, x, y
    (0.0, 4.0, 1.0, 1.0, 0.0, 4.0, 0.4, -35.0, 150.3, 149.8),
    (1.0, 4.0, 3.0, 0.7, 20.0, 1.0, 1.0, 0.0, 150.0, 150.5),
    (0.4, 4.0, 2.5, 0.8, 70.0, 3.5, 0.3, 75.0, 149.62, 150.21),
    (0.6, 2.0, 2.0, 0.5, -60.0, 2.0, 0.9, 10.0, 150.11, 149.93),
]


def one(bt, n, re, qb, pab, h, qd, pad, x, y, flux=1e4, kind=BULGE_DISK):
    return Sources(x=[x], y=[y], flux=[flux], kind=[kind], bt=[bt], bulge_n=[n], bulge_a=[re],
                   bulge_q=[qb], bulge_pa=[np.radians(pab)], disk_a=[h], disk_q=[qd],
                   disk_pa=[np.radians(pad)])


def moments(img):
    yy, xx = np.mgrid[:img.shape[0], :img.shape[1]]
    f = img.sum()
    cx, cy = (img * xx).sum() / f, (img * yy).sum() / f
    q = [(img * (xx - cx) ** 2).sum() / f, (img * (yy - cy) ** 2).sum() / f,
         (img * (xx - cx) * (yy - cy)).sum() / f]
    return f, cx, cy, np.array(q)


def radial_r2(n, beta, c):
    """<r^2> of exp(-beta r^(1/n)) truncated at c (in u = r^(1/n))."""
    g = lambda u, p: np.exp(-beta * u) * n * u ** (p * n - 1)
    lim = c ** (1 / n)
    return (quad(g, 0, lim, args=(4,), epsabs=0, epsrel=1e-12, limit=200)[0]
            / quad(g, 0, lim, args=(2,), epsabs=0, epsrel=1e-12, limit=200)[0])


def q_component(a, q, pa_deg, r2):
    c, s = np.cos(np.radians(pa_deg)), np.sin(np.radians(pa_deg))
    rot = np.array([[c, -s], [s, c]])
    return rot @ np.diag([a * a, (q * a) ** 2]) @ rot.T * r2 / 2


def draw(renderer, src, shape=(300, 300)):
    out = np.zeros(shape)
    plan = renderer.render(src, out)
    return out, plan


@pytest.mark.parametrize("gal", GALAXIES)
def test_exact_flux_centroid_and_second_moments(gal):
    bt, n, re, qb, pab, h, qd, pad, x, y = gal
    r = Renderer(GAUSS, threshold=0.02)
    img, plan = draw(r, one(*gal))
    f, cx, cy, q = moments(img)
    assert f == pytest.approx(1e4, rel=1e-12)
    assert cx == pytest.approx(x, abs=1e-5) and cy == pytest.approx(y, abs=1e-5)
    want = np.eye(2) * (A_PSF ** 2 / 2 + 1 / 12)      # Gaussian PSF + pixel
    if bt > 0:
        c = r.tables[round(n, 3)].c[plan["bulge_rung"][0]]
        want = want + bt * q_component(re, qb, pab, radial_r2(n, sersic_b(n), c))
    if bt < 1:
        c = r.tables[1.0].c[plan["disk_rung"][0]]
        want = want + (1 - bt) * q_component(h, qd, pad, radial_r2(1, 1.0, c))
    np.testing.assert_allclose(q, [want[0, 0], want[1, 1], want[0, 1]], rtol=1e-4,
                               atol=1e-4 * want[0, 0])


def galsim_galaxy(gal, cb, cd, flux=1e4):
    """The same truncated components in GalSim (sizes in arcsec; a circular
    profile of radius r sheared by q has semi-axes r / sqrt(q), r sqrt(q))."""
    bt, n, re, qb, pab, h, qd, pad, _, _ = gal
    gsp = galsim.GSParams(folding_threshold=1e-4, maxk_threshold=1e-5)
    parts = []
    if bt > 0:
        s = np.sqrt(qb) * PIX
        parts.append(galsim.Sersic(n, scale_radius=re * s / sersic_b(n) ** n, trunc=cb * re * s,
                                   flux=flux * bt, gsparams=gsp)
                     .shear(q=qb, beta=pab * galsim.degrees))
    if bt < 1:
        s = np.sqrt(qd) * PIX
        parts.append(galsim.Sersic(1, scale_radius=h * s, trunc=cd * h * s,
                                   flux=flux * (1 - bt), gsparams=gsp)
                     .shear(q=qd, beta=pad * galsim.degrees))
    return galsim.Add(parts) if len(parts) > 1 else parts[0]


@pytest.mark.parametrize("gal", GALAXIES)
def test_galaxy_matches_galsim(gal):
    """Pixel values, flux, centroid and adaptive moments agree with GalSim.

    (Unweighted second moments are checked exactly above, to 1e-4: GalSim's
    own transform of a truncated de Vaucouleurs law, good to its
    kvalue_accuracy 1e-5, puts a pedestal under its image that moves them by
    0.5-5 % when the truncation is at 20 effective radii; they are dominated
    by those far wings.)
    """
    r = Renderer(GAUSS, threshold=0.02)
    img, plan = draw(r, one(*gal))
    cb = r.tables[round(gal[1], 3)].c[plan["bulge_rung"][0]] if gal[0] > 0 else 0
    cd = r.tables[1.0].c[plan["disk_rung"][0]] if gal[0] < 1 else 0
    g = galsim.Convolve(galsim_galaxy(gal, cb, cd), galsim.Gaussian(sigma=A_PSF / np.sqrt(2) * PIX))
    x, y = gal[8], gal[9]
    ref = g.drawImage(nx=300, ny=300, scale=PIX, offset=(x - 149.5, y - 149.5)).array
    assert np.abs(img - ref).max() < 1e-3 * ref.max()
    f1, cx1, cy1, _ = moments(img)
    f2, cx2, cy2, _ = moments(ref)
    assert f1 == pytest.approx(f2, rel=1e-3)
    assert cx1 == pytest.approx(cx2, abs=1e-3) and cy1 == pytest.approx(cy2, abs=1e-3)
    m1 = galsim.hsm.FindAdaptiveMom(galsim.Image(img))
    m2 = galsim.hsm.FindAdaptiveMom(galsim.Image(ref.astype(float)))
    assert m1.moments_sigma == pytest.approx(m2.moments_sigma, rel=1e-3)
    assert m1.observed_shape.e1 == pytest.approx(m2.observed_shape.e1, abs=1e-3)
    assert m1.observed_shape.e2 == pytest.approx(m2.observed_shape.e2, abs=1e-3)


def test_galaxy_through_the_optical_psf_matches_galsim():
    """A bulge + disk through the paper's PSF_6 (aberrations, tracking) vs
    GalSim's OpticalPSF x Kolmogorov x Box: adaptive moments agree."""
    from test_skymaker_optics import galsim_psf
    d80 = {"defocus": 0.3, "coma_x": 0.31, "tri_0": 0.62, "tri_30": 0.36}
    track = {"drift": 0.3, "drift_angle": 62.0}
    cfg = PSFConfig(d80=Aberrations(**{t: (v,) for t, v in d80.items()}), **track)
    psf = PSFModel(cfg, PIX, (300, 300))
    gal = GALAXIES[2]
    r = Renderer(psf, threshold=0.02)
    img, plan = draw(r, one(*gal))
    cb = r.tables[4.0].c[plan["bulge_rung"][0]]
    cd = r.tables[1.0].c[plan["disk_rung"][0]]
    # GalSim's PSF as an image (its OpticalPSF would size its pupil plane for
    # the galaxy's extent)
    fine = galsim_psf(d80, **track).drawImage(nx=513, ny=513, scale=PIX / 4, method="no_pixel")
    g = galsim.Convolve(galsim_galaxy(gal, cb, cd), galsim.InterpolatedImage(fine))
    ref = g.drawImage(nx=300, ny=300, scale=PIX, offset=(gal[8] - 149.5, gal[9] - 149.5)).array
    m1 = galsim.hsm.FindAdaptiveMom(galsim.Image(img))
    m2 = galsim.hsm.FindAdaptiveMom(galsim.Image(ref.astype(float)))
    assert m1.moments_sigma == pytest.approx(m2.moments_sigma, rel=2e-3)
    assert m1.observed_shape.e1 == pytest.approx(m2.observed_shape.e1, abs=2e-3)
    assert m1.observed_shape.e2 == pytest.approx(m2.observed_shape.e2, abs=2e-3)


def test_gaussian_galaxy_is_analytic():
    # exp(-x'^2/a^2 - y'^2/b^2) through the Gaussian PSF: a Gaussian whose
    # covariance is the sum (a^2/2 etc.), plus the pixel
    a, q, pa = 3.0, 0.5, 25.0
    src = Sources(x=[150.2], y=[149.7], flux=[1e4], kind=[GAUSSIAN], disk_a=[a], disk_q=[q],
                  disk_pa=[np.radians(pa)])
    img, _ = draw(Renderer(GAUSS, threshold=0.0), src)
    f, cx, cy, qm = moments(img)
    want = q_component(a, q, pa, 1.0) + np.eye(2) * (A_PSF ** 2 / 2 + 1 / 12)
    assert f == pytest.approx(1e4) and cx == pytest.approx(150.2) and cy == pytest.approx(149.7)
    # (profiles are evaluated in float32: ~1e-5 of the moments)
    np.testing.assert_allclose(qm, [want[0, 0], want[1, 1], want[0, 1]], rtol=1e-4,
                               atol=1e-4 * want[0, 0])


def test_point_source_is_the_psf():
    src = Sources(x=[300.0], y=[300.0], flux=[2.0], kind=[POINT])
    img, plan = draw(Renderer(GAUSS, threshold=1e-9), src, (601, 601))
    n = int(plan["size"][0])
    ref = 2.0 * GAUSS.image(n)
    h = n // 2
    np.testing.assert_allclose(img[300 - h:300 + h + 1, 300 - h:300 + h + 1], ref, atol=1e-14)
    assert img.sum() == pytest.approx(2.0)


def test_batches_edges_and_wings():
    rng = np.random.default_rng(5)
    n = 40
    src = Sources(x=rng.uniform(-20, 320, n), y=rng.uniform(-20, 320, n),
                  flux=10 ** rng.uniform(2, 6, n), kind=np.where(rng.random(n) < 0.3, POINT,
                                                                  BULGE_DISK),
                  bt=rng.uniform(0, 1, n), bulge_a=rng.uniform(0.3, 4, n),
                  bulge_q=rng.uniform(0.3, 1, n), bulge_pa=rng.uniform(0, 3, n),
                  disk_a=rng.uniform(0.5, 6, n), disk_q=rng.uniform(0.2, 1, n),
                  disk_pa=rng.uniform(0, 3, n))
    r = Renderer(GAUSS, threshold=0.05)
    plan = r.plan(src)
    assert len(np.unique(plan["size"])) > 2          # several stamp-size groups
    # drawing all at once equals drawing one by one (on a big canvas, cropped)
    big = np.zeros((500, 500))
    shifted = src.take(np.arange(n))
    shifted.x = shifted.x + 100
    shifted.y = shifted.y + 100
    r.render(shifted, big, plan=plan)
    together = np.zeros((300, 300))
    r.render(src, together, plan=plan)
    np.testing.assert_allclose(together, big[100:400, 100:400], atol=1e-9 * src.flux.max())
    single = np.zeros((300, 300))
    for i in range(n):
        sub = {k: v[i:i + 1] for k, v in plan.items()}
        r.render(src.take([i]), single, plan=sub)
    np.testing.assert_allclose(single, together, atol=1e-9 * src.flux.max())
    # whole flux of objects well inside, and no box: outside its stamp radius an
    # isolated object leaves less than the threshold
    iso = src.take([int(np.argmax(src.flux))])
    iso.x[:] = 250.0
    iso.y[:] = 250.0
    pl = r.plan(iso)
    canvas = np.zeros((500, 500))
    r.render(iso, canvas, plan=pl)
    assert canvas.sum() == pytest.approx(iso.flux[0], rel=1e-9)
    yy, xx = np.mgrid[:500, :500]
    far = np.hypot(xx - 250, yy - 250) > pl["radius"][0]
    assert np.abs(canvas[far]).max() < 0.05
