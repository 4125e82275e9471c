"""Metacalibration images (ksb.metacal, ksb.metadetect): exact checks against GalSim,
noise-free shear recovery, finite-difference responses, the noise correction."""

import galsim
import numpy as np
import pytest

from ksb import metacal as mc
from ksb import metadetect as md
from ksb.measure import MeasureConfig, stamp_half_size
from ksb.psf.model import Normalisation
from ksb.psf.pixel import PixelPSF


def draw(obj, n, dx=0.0, dy=0.0, method="auto"):
    """``obj`` centred at pixel n // 2 plus (dx, dy) of an n x n image."""
    im = galsim.ImageD(n, n, scale=1.0)
    e = 0.5 if n % 2 == 0 else 0.0   # GalSim's centre of an even image is between pixels
    obj.drawImage(im, offset=galsim.PositionD(dx + e, dy + e), method=method)
    return im.array


def unit(p):
    return p / p.sum()


KOLMO = galsim.Kolmogorov(fwhm=3.5).shear(g1=0.05, g2=-0.03)
GAUSS = galsim.Gaussian(fwhm=3.5).shear(g1=0.05, g2=-0.03)


def constant_pixel_psf(psf_image):
    return PixelPSF(coef=psf_image[None], terms=[(0, 0)], norm=Normalisation(0, 1, 0, 1),
                    meta={})


def test_shear_matrix_is_galsims():
    for g1, g2 in ((0.01, 0.0), (0.0, -0.01), (0.1, 0.05)):
        np.testing.assert_allclose(mc.shear_matrix(g1, g2),
                                   galsim.Shear(g1=g1, g2=g2).getMatrix(), atol=1e-14)


def test_target_of_a_gaussian_psf_is_it_dilated_by_dg():
    """T(S^-1 k) <= P(k): for a Gaussian PSF (no pixel) sigma_T = sigma_P (1 + dg) / sqrt(1 - dg^2)."""
    p = unit(draw(galsim.Gaussian(sigma=1.7), 41, method="no_pixel"))
    dg = 0.01
    assert mc.target_sigma(p, dg, p_floor=1e-4) == pytest.approx(
        1.7 * (1 + dg) / np.sqrt(1 - dg * dg), rel=2e-3)


@pytest.mark.parametrize("kernel", ["exact", "taylor"])
def test_images_are_galsims_sheared_galaxy_through_the_target(kernel):
    """Noise-free: each of the five images is GalSim's sheared galaxy convolved by T."""
    n, half = 48, 14
    p = unit(draw(GAUSS, 25))
    gal = galsim.Exponential(half_light_radius=2.0).shear(e1=0.3, e2=0.1)
    dx, dy = 0.3, -0.2
    stamp = draw(galsim.Convolve(gal, GAUSS), n, dx, dy)
    sigma = mc.target_sigma(p, 0.01)
    if kernel == "exact":
        out = mc.metacal_stamps(stamp[None], mc.psf_transform(p, n), sigma, 0.01, half)
    else:
        out = mc.metacal_taylor(mc.moment_transforms(stamp[None], n),
                                mc.moment_transforms(mc.embed(p, n)[None], n), sigma, 0.01, half)
    target = galsim.Gaussian(sigma=sigma)
    for k, name in enumerate(mc.SHEARS):
        g = mc.shear_steps(0.01)[name]
        d = mc.shear_matrix(*g) @ np.array([dx, dy])   # sheared about the stamp centre
        ref = draw(galsim.Convolve(gal.shear(g1=g[0], g2=g[1]), target), 2 * half + 1, *d,
                   method="no_pixel")
        assert np.abs(out[k, 0] - ref).max() < 2e-5 * ref.max(), name


def test_taylor_kernel_equals_the_exact_one_with_fixnoise():
    """The production kernel (shear to O(dg^2)) against the exact resampling,
    fixnoise included (the noise turned and processed with the turned PSF and
    the opposite shear is the same as turning the output back)."""
    n, half = 40, 13
    rng = np.random.default_rng(1)
    p = unit(draw(KOLMO, 25))
    gal = galsim.Exponential(half_light_radius=2.0, flux=1000).shear(e1=0.2, e2=-0.1)
    stamp = draw(galsim.Convolve(gal, KOLMO), n, 0.2, 0.4)
    noise = rng.normal(0.0, 3.0, (n, n))
    sigma = mc.target_sigma(p, 0.01)
    exact = mc.metacal_stamps(stamp[None], mc.psf_transform(p, n), sigma, 0.01, half,
                              noise=noise[None])
    pe = mc.embed(p, n)[None]
    taylor = mc.metacal_taylor(mc.moment_transforms(stamp[None], n), mc.moment_transforms(pe, n),
                               sigma, 0.01, half,
                               noise_mom=mc.moment_transforms(np.rot90(noise, -1)[None], n),
                               p_rot_mom=mc.moment_transforms(np.rot90(pe, -1, axes=(1, 2)), n))
    np.testing.assert_allclose(taylor[0], exact[0], atol=1e-10 * np.abs(exact[0]).max())
    # the sheared images differ by the O(dg^3) terms of the expansion: the
    # galaxy's part to ~1e-6 of its peak, the noise's (all frequencies,
    # spread over the stamp) to ~1 % of its sigma
    free = mc.metacal_taylor(mc.moment_transforms(stamp[None], n), mc.moment_transforms(pe, n),
                             sigma, 0.01, half)
    free_exact = mc.metacal_stamps(stamp[None], mc.psf_transform(p, n), sigma, 0.01, half)
    core = slice(half - 6, half + 7)
    for k in range(1, 5):
        assert np.abs(free[k] - free_exact[k]).max() < 2e-6 * free_exact[k].max()
        assert np.abs(taylor[k][:, core, core] - exact[k][:, core, core]).max() < 0.015 * 3.0


def _ring(psf, sign, g, nobj=24, seed=3, n=40, bulge=False):
    """Stamps of a ring of galaxies sheared by sign * g, and their offsets."""
    rng = np.random.default_rng(seed)
    ims, offs = [], []
    for _ in range(nobj // 4):
        hlr, e, beta = rng.uniform(1.3, 2.6), rng.uniform(0.1, 0.5), rng.uniform(0, np.pi)
        dx, dy = rng.uniform(-0.5, 0.5, 2)
        for r in range(4):
            prof = galsim.DeVaucouleurs if bulge else galsim.Exponential
            gal = prof(half_light_radius=hlr, flux=1000.0).shear(
                e=e, beta=(beta + r * np.pi / 4) * galsim.radians).shear(
                g1=sign * g[0], g2=sign * g[1])
            ims.append(draw(galsim.Convolve(gal, psf), n, dx, dy))
            offs.append((dx, dy))
    return np.array(ims), np.array(offs)


def _measure(out, offs, rg, dg, mcfg):
    e = {}
    for k, name in enumerate(mc.SHEARS):
        start = offs @ mc.shear_matrix(*mc.shear_steps(dg)[name]).T
        sh = mc.measure_stamps(out[k], start[:, 0], start[:, 1], np.full(len(offs), rg), mcfg,
                               1.0)
        assert (sh["flags"] == 0).all()
        e[name] = np.column_stack([sh["e1"], sh["e2"]])
    return e


@pytest.mark.parametrize("bulge, dtype", [(False, np.float64), (True, np.float64),
                                          (True, np.float32)])
def test_noise_free_shear_recovered_to_1e3(bulge, dtype):
    """+-g rings on an anisotropic Kolmogorov PSF: |m| <= 1e-3, |c| <= 1e-4
    (also in single precision, as ksb-metacal runs)."""
    n, dg, g, rg = 40, 0.01, (0.02, -0.01), 3.0
    mcfg = MeasureConfig()
    half = int(stamp_half_size(np.array([rg]), mcfg)[0]) + 1
    p = unit(draw(KOLMO, 25))
    pix = constant_pixel_psf(p)
    sigma = mc.target_sigma(p, dg)
    res = {}
    for sign in (1, -1):
        ims, offs = _ring(KOLMO, sign, g, bulge=bulge)
        pm, _ = mc.psf_moments(pix, np.zeros(len(ims)), np.zeros(len(ims)), n,
                               dtype=np.complex64 if dtype == np.float32 else np.complex128)
        out = mc.metacal_taylor(mc.moment_transforms(ims, n, dtype), pm, sigma, dg, half)
        e = _measure(out, offs, rg, dg, mcfg)
        r = np.array([(e["1p"] - e["1m"]).mean(0), (e["2p"] - e["2m"]).mean(0)]).T / (2 * dg)
        res[sign] = (e["noshear"].mean(0), r)
    r = 0.5 * (res[1][1] + res[-1][1])
    gp, gm = np.linalg.solve(r, res[1][0]), np.linalg.solve(r, res[-1][0])
    m = (gp - gm) / (2 * np.array(g)) - 1
    c = 0.5 * (gp + gm)
    print(f"noise-free m = {m}, c = {c}")
    assert np.abs(m).max() < 1e-3
    assert np.abs(c).max() < 1e-4


def test_response_is_the_finite_difference_of_galsims_sheared_images():
    """R from the metacal images equals d chi / d g of GalSim's own sheared
    galaxy seen through the target (no deconvolution involved) to 1e-3."""
    n, dg, rg = 40, 0.01, 3.0
    mcfg = MeasureConfig()
    half = int(stamp_half_size(np.array([rg]), mcfg)[0]) + 1
    p = unit(draw(KOLMO, 25))
    sigma = mc.target_sigma(p, dg)
    target = galsim.Gaussian(sigma=sigma)
    gal = galsim.Exponential(half_light_radius=2.0).shear(e1=0.25, e2=0.1)
    stamp = draw(galsim.Convolve(gal, KOLMO), n)
    out = mc.metacal_taylor(mc.moment_transforms(stamp[None], n),
                            mc.moment_transforms(mc.embed(p, n)[None], n), sigma, dg, half)
    e = _measure(out, np.zeros((1, 2)), rg, dg, mcfg)
    ref = {}
    for name, g in mc.shear_steps(dg).items():
        img = draw(galsim.Convolve(gal.shear(g1=g[0], g2=g[1]), target), 2 * half + 1,
                   method="no_pixel")[None]
        sh = mc.measure_stamps(img, [0.0], [0.0], [rg], mcfg, 1.0)
        ref[name] = np.array([sh["e1"][0], sh["e2"][0]])
    for a, b, j in (("1p", "1m", 0), ("2p", "2m", 1)):
        r_mc = (e[a][0] - e[b][0]) / (2 * dg)
        r_ref = (ref[a] - ref[b]) / (2 * dg)
        np.testing.assert_allclose(r_mc, r_ref, atol=1e-3)
        assert abs(r_mc[j]) > 0.3   # a real response, not two zeros


def _elliptical_psf(n, dg, copies):
    """An elliptical Gaussian PSF: its target sigma and the moment transforms of it
    and of it turned by 90 degrees (fixnoise), ``copies`` times."""
    p = unit(draw(galsim.Gaussian(fwhm=3.5).shear(g1=0.1), 25))
    pe = mc.embed(p, n)[None]
    pm = np.repeat(mc.moment_transforms(pe, n), copies, axis=0)
    pr = np.repeat(mc.moment_transforms(np.rot90(pe, -1, axes=(1, 2)), n), copies, axis=0)
    return mc.target_sigma(p, dg), pm, pr


def test_noise_to_first_order_leaves_the_response_unchanged():
    """ksb-metacal shears the fixnoise field to first order in dg: its second-order
    terms enter the +dg and -dg images alike, so their difference (the response)
    is the same, and their mean moves by ~dg^2 of the noise."""
    n, half, dg = 32, 12, 0.01
    rng = np.random.default_rng(6)
    sigma, pm, pr = _elliptical_psf(n, dg, 20)
    gal = np.repeat(draw(galsim.Convolve(galsim.Exponential(half_light_radius=1.5, flux=500)
                                         .shear(e1=0.3), galsim.Gaussian(fwhm=3.5)
                                         .shear(g1=0.1)), n)[None], 20, axis=0)
    noise = rng.normal(size=(20, n, n))
    full = mc.metacal_taylor(mc.moment_transforms(gal, n), pm, sigma, dg, half,
                             noise_mom=mc.moment_transforms(noise, n), p_rot_mom=pr)
    first = mc.metacal_taylor(mc.moment_transforms(gal, n), pm, sigma, dg, half,
                              noise_mom=mc.moment_transforms(noise, n, order=1),
                              p_rot_mom=pr[:, :3])
    np.testing.assert_allclose(first[0], full[0], atol=1e-12)
    noise_rms = (full[0] - mc.metacal_taylor(mc.moment_transforms(gal, n), pm, sigma, dg,
                                             half)[0]).std()
    for k in (1, 3):
        np.testing.assert_allclose(first[k] - first[k + 1], full[k] - full[k + 1], atol=1e-11)
        mean_shift = 0.5 * (first[k] + first[k + 1] - full[k] - full[k + 1])
        core = mean_shift[:, half - 6:half + 7, half - 6:half + 7]   # where the weight is
        assert 0 < core.std() < 0.015 * noise_rms            # measured 0.6-0.9 %


@pytest.mark.parametrize("order", [2, 1])
def test_fixnoise_makes_the_sheared_noise_isotropic(order):
    """The spin-2 part of the noise power of a sheared image, with an
    anisotropic PSF: O(dg) and O(e_psf) without fixnoise, gone with it (the
    noise field sheared to second order or, as ksb-metacal does, to first)."""
    n, half, dg = 32, 12, 0.01
    rng = np.random.default_rng(5)
    sigma, pm, pr = _elliptical_psf(n, dg, 400)
    zero = np.zeros((400, n, n))

    def spin2(images):
        f = np.abs(np.fft.fft2(images)) ** 2
        ky = np.fft.fftfreq(images.shape[-1])[:, None]
        kx = np.fft.fftfreq(images.shape[-1])[None, :]
        phi = np.arctan2(ky, kx)
        w = f.mean(axis=0)
        return np.array([(w * np.cos(2 * phi)).sum(), (w * np.sin(2 * phi)).sum()]) / w.sum()

    without, with_ = [], []
    for _ in range(3):
        n1 = rng.normal(size=(400, n, n))
        n2 = rng.normal(size=(400, n, n))
        a = mc.metacal_taylor(mc.moment_transforms(n1, n), pm, sigma, dg, half)
        b = mc.metacal_taylor(mc.moment_transforms(n1, n), pm, sigma, dg, half,
                              noise_mom=mc.moment_transforms(n2, n, order=order),
                              p_rot_mom=pr[:, :3 * order])
        without.append(spin2(a[1]))
        with_.append(spin2(b[1]))
    without, with_ = np.mean(without, axis=0), np.mean(with_, axis=0)
    assert abs(without[0]) > 0.02                     # the PSF anisotropy shows
    assert np.abs(with_).max() < 0.1 * np.abs(without).max()
    # the zero image stays zero (no pedestal from the noise terms)
    z = mc.metacal_taylor(mc.moment_transforms(zero[:1], n), pm[:1], sigma, dg, half)
    assert np.abs(z).max() == 0.0


def test_redetect_finds_the_smoothed_peak():
    rng = np.random.default_rng(2)
    m = 27
    true = rng.uniform(-0.4, 0.4, (20, 2))
    ims = np.array([draw(galsim.Gaussian(sigma=2.0), m, dx, dy, method="no_pixel")
                    for dx, dy in true])
    got = mc.redetect(ims, np.zeros((20, 2)), np.full(20, 2.0))
    assert np.abs(got - true).max() < 0.02


def test_dirichlet_interpolates_trigonometric_polynomials_exactly():
    n = 24
    x = np.arange(n) - n // 2
    f = lambda t: np.cos(2 * np.pi * 3 * t / n) + 0.3 * np.sin(2 * np.pi * 5 * t / n + 0.2)
    t = np.array([-3.3, 0.25, 4.71])
    w = md.dirichlet(t[:, None] - x[None, :], n)
    np.testing.assert_allclose(w @ f(x), f(t), atol=1e-12)


def test_whole_image_is_galsims_sheared_scene():
    """metadetect's images: the whole scene sheared about the field centre
    (positions too), tile by tile, against GalSim's rendering (Gaussian PSF)."""
    n = 192
    p = unit(draw(GAUSS, 25))
    pix = constant_pixel_psf(p)
    rng = np.random.default_rng(1)
    gals = [(rng.uniform(30, n - 30), rng.uniform(30, n - 30),
             galsim.Exponential(half_light_radius=rng.uniform(1.5, 3), flux=1000).shear(
                 e1=rng.uniform(-.3, .3), e2=rng.uniform(-.3, .3))) for _ in range(12)]

    def scene(g, conv, method):
        im = galsim.ImageD(n, n, scale=1.0)
        c0 = np.array([(n - 1) / 2, (n - 1) / 2])
        for x, y, gal in gals:
            pos = mc.shear_matrix(*g) @ (np.array([x, y]) - c0) + c0
            st = galsim.Convolve(gal.shear(g1=g[0], g2=g[1]), conv).drawImage(
                scale=1.0, center=galsim.PositionD(pos[0] + 1, pos[1] + 1), method=method)
            b = st.bounds & im.bounds
            im[b] += st[b]
        return im.array

    sigma = mc.target_sigma(p, 0.01)
    out = md.metacal_image(scene((0, 0), GAUSS, "auto"), pix, sigma, 0.01, tile=64)
    target = galsim.Gaussian(sigma=sigma)
    for name in mc.SHEARS:
        ref = scene(mc.shear_steps(0.01)[name], target, "no_pixel")
        d = np.abs(out[name] - ref)
        assert np.isfinite(d).mean() > 0.7
        assert np.nanmax(d) < 3e-4 * ref.max(), name


def test_whole_image_fixnoise_has_the_turned_noise_power():
    """metadetect's fixnoise: on each of the five images its transfer power is
    the image's turned by 90 degrees, |T(k)|^2 / |P(S R k)|^2, so that the
    two noises' sum has no spin-2 part (the PSF's anisotropy and the shear's
    cancel).  Checked on the response to one pixel at the field centre."""
    n, dg = 129, 0.01
    pix = constant_pixel_psf(unit(draw(galsim.Gaussian(fwhm=3.5).shear(g1=0.12, g2=-0.08), 25)))
    sigma = mc.target_sigma(pix.coef[0], dg)
    delta = np.zeros((n, n))
    delta[n // 2, n // 2] = 1.0
    img = md.metacal_image(delta, pix, sigma, dg, tile=256)
    fix = md.metacal_image(np.zeros((n, n)), pix, sigma, dg, noise=delta, tile=256)
    box = np.s_[n // 2 - 24:n // 2 + 25, n // 2 - 24:n // 2 + 25]

    def power(im, turned=False):
        a = np.nan_to_num(np.asarray(im, dtype=float))[box]
        return np.abs(np.fft.fft2(md.turn(a) if turned else a))

    for name in mc.SHEARS:
        want, got = power(img[name], turned=True), power(fix[name])
        assert np.abs(got - want).max() < 1e-3 * want.max(), name          # measured 1e-4
        assert np.abs(got - power(img[name])).max() > 0.3 * want.max()     # not the unturned
    # and the fixnoise follows the shear: its +dg image is not the unsheared one turned
    assert np.abs(power(fix["1p"]) - power(img["noshear"], turned=True)).max() > \
        0.02 * power(img["noshear"]).max()                                  # measured 0.06


def test_whole_image_fixnoise_follows_the_psf_across_a_tile():
    """Where the PSF varies, the fixnoise field is deconvolved by the turned
    PSF to first order in its variation as the image is by the PSF: for one
    pixel 40 px from its tile's centre (a PSF whose anisotropy changes by
    0.05 over half the field) the two transfer powers still agree, turned
    by 90 degrees, on all five images, while the gradient moves them by
    0.016 from the tile centre's."""
    n, dg, side = 256, 0.01, 25

    def gauss(g1, g2):
        return galsim.Gaussian(fwhm=3.5).shear(g1=g1, g2=g2)

    c0 = unit(draw(gauss(0.08, -0.05), side))
    cu = (draw(gauss(0.13, -0.05), side) - draw(gauss(0.03, -0.05), side)) / 2.0
    cv = (draw(gauss(0.08, 0.0), side) - draw(gauss(0.08, -0.1), side)) / 2.0
    pix = PixelPSF(coef=np.stack([c0, cu, cv]), terms=[(0, 0), (1, 0), (0, 1)],
                   norm=Normalisation.for_image((n, n)), meta={})
    sigma = mc.target_sigma(pix.image(np.array([1.0, n, 1.0, n]), np.array([1.0, n, n, 1.0])), dg)
    x0, y0 = 64 + 40, 192 - 36                 # 128-pixel tiles: centres at 64, 192
    delta = np.zeros((n, n))
    delta[y0, x0] = 1.0
    c = mc.field_centre((n, n))

    def power(im, p, turned=False):
        ix, iy = np.rint(p).astype(int)
        a = np.nan_to_num(np.asarray(im, dtype=float))[iy - 24:iy + 25, ix - 24:ix + 25]
        return np.abs(np.fft.fft2(md.turn(a) if turned else a))

    img = md.metacal_image(delta, pix, sigma, dg, tile=128)
    fix = md.metacal_image(np.zeros((n, n)), pix, sigma, dg, noise=delta, tile=128)
    for name, g in mc.shear_steps(dg).items():
        p = mc.shear_matrix(*g) @ (np.array([x0, y0]) - c) + c
        want, got = power(img[name], p, turned=True), power(fix[name], p)
        assert np.abs(got - want).max() < 1e-3 * want.max(), name      # measured 5e-4
    flat = md.metacal_image(np.zeros((n, n)), pix, sigma, dg, noise=delta, tile=128,
                            gradient=False)
    a, b = power(fix["noshear"], (x0, y0)), power(flat["noshear"], (x0, y0))
    assert np.abs(a - b).max() > 0.008 * a.max()                       # measured 0.016


def test_whole_image_fixnoise_moves_with_the_sky():
    """The fixnoise field is sheared about the field centre with the galaxies:
    near a corner, far from the centre, the +dg and -dg images' noise
    mapped back to the unsheared frame is nearly the same realisation."""
    from scipy import ndimage

    n, dg = 512, 0.01
    pix = constant_pixel_psf(unit(draw(GAUSS, 25)))
    sigma = mc.target_sigma(pix.coef[0], dg)
    noise = np.random.default_rng(4).normal(size=(n, n))
    out = md.metacal_image(np.zeros((n, n)), pix, sigma, dg, noise=noise, tile=128)
    c = mc.field_centre((n, n))
    yy, xx = np.mgrid[40:100, 40:100].astype(float)          # ~250 px from the centre

    def back(name):
        s = mc.shear_matrix(*mc.shear_steps(dg)[name])
        q = s @ np.stack([xx.ravel() - c[0], yy.ravel() - c[1]])
        return ndimage.map_coordinates(np.nan_to_num(out[name]), [q[1] + c[1], q[0] + c[0]],
                                       order=3)

    a, b = back("1p"), back("1m")
    assert np.corrcoef(a, b)[0, 1] > 0.99   # measured 0.997; the turned tiles of 45afa2e: 0.62


def test_unshear_positions_inverts_the_fields_shear_about_its_centre():
    """--positions fixed: a catalogue point at c + S (x - c) goes back to x."""
    from ksb import schema
    rng = np.random.default_rng(8)
    shape = (300, 500)
    x = rng.uniform(1, 500, 40)
    y = rng.uniform(1, 300, 40)
    c = mc.field_centre(shape) + 1.0
    tables = {}
    for name, g in mc.shear_steps(0.01).items():
        t = schema.empty("shapes", len(x))
        p = (np.column_stack([x, y]) - c) @ mc.shear_matrix(*g).T + c
        t["x"], t["y"], t["xin"], t["yin"] = p[:, 0], p[:, 1], p[:, 0] + 0.5, p[:, 1]
        tables[name] = t
    moved = np.hypot(tables["1p"]["x"] - x, tables["1p"]["y"] - y).max()
    mc.unshear_positions(tables, shape, 0.01)
    assert moved > 2.0
    for t in tables.values():
        np.testing.assert_allclose(t["x"], x, atol=1e-9)
        np.testing.assert_allclose(t["y"], y, atol=1e-9)
        assert np.abs(t["xin"] - x - 0.5).max() < 0.01   # the offset turns with S^-1


def test_whole_image_follows_the_psf_across_a_tile():
    """--mode image deconvolves each tile by the PSF model to first order in
    its variation.  Stars through a PSF whose g1 varies by +-0.03 across a
    512^2 field and whose g2 is 0.005 v^2 (make bias's varying family over
    1024^2 pixels, scaled to 512): on each of the five images, reconvolved to
    a round target, every star is round to 5e-4 with the default tile
    (measured 3.3e-4; 256-pixel tiles 1.3e-3, the quadratic term's second
    order).  The PSF at the tile's centre alone leaves a star at a tile's
    edge the PSF's change from there (0.008), and the part of it that moves
    with the shear gave metadetect m = -0.012 on the varying family."""
    from ksb.psf.pixel import weighted_shape

    n, side, a, b = 512, 25, 0.03, 0.005

    def kolmo(g1, g2=0.0):
        return galsim.Kolmogorov(fwhm=3.5).shear(g1=g1, g2=g2)

    c0 = unit(draw(kolmo(0.0), side))
    cu = (draw(kolmo(a), side) - draw(kolmo(-a), side)) / 2.0
    cvv = (draw(kolmo(0.0, b), side) - draw(kolmo(0.0, -b), side)) / 2.0
    norm = Normalisation.for_image((n, n))
    pix = PixelPSF(coef=np.stack([c0, cu, cvv]), terms=[(0, 0), (1, 0), (0, 2)], norm=norm,
                   meta={})
    rng = np.random.default_rng(1)
    xy = np.array([(x, y) for x in range(40, n - 40, 32) for y in range(40, n - 40, 32)],
                  float) + rng.uniform(-0.5, 0.5, 2)
    img = galsim.ImageD(n, n, scale=1.0)
    u, v = norm(xy[:, 0], xy[:, 1])
    for (x, y), uu, vv in zip(xy, u, v):
        kolmo(a * uu, b * vv * vv).withFlux(1e4).drawImage(
            img, center=galsim.PositionD(x, y), add_to_image=True)
    sigma = mc.target_sigma(pix.image(np.array([1.0, n]), np.array([1.0, n])), 0.01)
    c = mc.field_centre((n, n))
    worst = {}
    default = mc.MetacalConfig().tile
    for tile, gradient in ((default, True), (256, True), (default, False)):
        out = md.metacal_image(img.array, pix, sigma, 0.01, tile=tile, gradient=gradient)
        big = 0.0
        for name, g in mc.shear_steps(0.01).items():
            pos = (xy - 1.0 - c) @ mc.shear_matrix(*g).T + c    # the stars move with the sky
            ix, iy = np.rint(pos).astype(int).T
            stars = np.stack([out[name][j - 12:j + 13, i - 12:i + 13] for i, j in zip(ix, iy)])
            e, _ = weighted_shape(stars, 3.0)
            big = max(big, np.abs(e).max())
        worst[(tile, gradient)] = big
    print(f"largest star |e| by (tile, gradient): {worst}")
    assert worst[(default, True)] < 5e-4
    assert worst[(256, True)] < 2e-3
    assert worst[(default, False)] > 0.005       # what the test is there to catch
