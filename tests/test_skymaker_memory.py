"""ksb-skymaker's memory-bounded steps give the numbers of their whole-array references.

The simulator convolves the aureole in place (FFTCanvas), computes the
pupil autocorrelation only where the OTF table needs it, draws stamps in
small batches into a row-strided image and adds the noise in blocks of
rows.  Each of these must be bit for bit the straightforward whole-array
computation (the same one-dimensional transforms in the same order, the same
random streams), so the images of ``make demo`` do not change: checked here
with ``np.array_equal``, not a tolerance.
"""

import numpy as np
import pytest
import scipy.fft as sfft

from ksb import memory
from ksb.sim import render as render_module
from ksb.sim.aureole import FFTCanvas, apply_aureole, aureole_kernel
from ksb.sim.noise import add_noise, noisy_image
from ksb.sim.optics import power_ifft2_table
from ksb.sim.psf import PSFConfig, PSFModel
from ksb.sim.render import BULGE_DISK, POINT, Renderer, Sources


def reference_aureole(image, kernel):
    """The whole-image formula: irfft2(rfft2(image, s) * rfft2(kernel wrapped, s))."""
    ny, nx = image.shape
    r = kernel.shape[0] // 2
    sy, sx = sfft.next_fast_len(ny, real=True), sfft.next_fast_len(nx, real=True)
    pad = np.zeros((sy, sx))
    idx = np.arange(-r, r + 1)
    pad[np.ix_(idx % sy, idx % sx)] = kernel
    spec = sfft.rfft2(image, s=(sy, sx), workers=-1) * sfft.rfft2(pad, workers=-1)
    return sfft.irfft2(spec, s=(sy, sx), workers=-1)[:ny, :nx]


@pytest.mark.parametrize("shape, r", [((140, 161), 20), ((97, 64), 10), ((251, 250), 60)])
def test_canvas_convolution_is_the_whole_image_formula(shape, r, monkeypatch):
    rng = np.random.default_rng(1)
    image = rng.standard_normal(shape) ** 4
    kernel = aureole_kernel(r, 16.0)
    ref = reference_aureole(image, kernel)
    # small blocks, so that every loop runs over several
    monkeypatch.setattr("ksb.sim.aureole.BLOCK", 700)
    assert np.array_equal(apply_aureole(image, kernel), ref)
    canvas = FFTCanvas(*shape)
    canvas.image[...] = image
    lo, hi = 5, shape[0] - 7
    canvas.convolve(kernel, rows=(lo, hi))
    assert np.array_equal(canvas.image[lo:hi], ref[lo:hi])
    # the float32 result written over the rows already used (as ksb-skymaker does)
    out = canvas.scratch((hi - lo, shape[1]), np.float32)
    got = noisy_image(canvas.image[lo:hi], 0.0, 1.0, 0.0, None, "none", out=out)
    assert got is out and np.array_equal(got, ref[lo:hi].astype(np.float32))


@pytest.mark.parametrize("m, nb", [(64, 20), (63, 30), (64, 31), (120, 12), (10, 6)])
def test_pupil_autocorrelation_table_is_ifft2(m, nb):
    rng = np.random.default_rng(m + nb)
    spec = rng.standard_normal((m, m)) + 1j * rng.standard_normal((m, m))
    idx = np.arange(-nb, nb + 1) % m
    ref = sfft.ifft2(spec.real ** 2 + spec.imag ** 2, workers=-1)[np.ix_(idx, idx)]
    assert np.array_equal(power_ifft2_table(spec.copy(), nb), ref)


@pytest.mark.parametrize("model", ["poisson", "gaussian", "none"])
@pytest.mark.parametrize("add_sky", [True, False])
def test_noise_in_blocks_is_add_noise(model, add_sky, monkeypatch):
    monkeypatch.setattr("ksb.sim.noise.BLOCK", 500)
    rng = np.random.default_rng(2)
    clean = rng.uniform(0, 3000, (61, 47)) ** 1.5
    ref = add_noise(clean.copy(), 5102.0, 36.0, 17.3, np.random.default_rng(9), model)
    if not add_sky:
        ref -= 5102.0
    np.minimum(ref, 65535.0, out=ref)
    got = noisy_image(clean.copy(), 5102.0, 36.0, 17.3, np.random.default_rng(9), model,
                      add_sky=add_sky, saturate=65535.0)
    assert got.dtype == np.float32
    assert np.array_equal(got, ref.astype(np.float32))


def scene(n=60, seed=3):
    rng = np.random.default_rng(seed)
    kind = np.where(rng.random(n) < 0.2, POINT, BULGE_DISK).astype(np.int8)
    return Sources(x=rng.uniform(-10, 170, n), y=rng.uniform(-10, 150, n),
                   flux=10 ** rng.uniform(2, 6, n), kind=kind, bt=rng.uniform(0, 1, n),
                   bulge_a=rng.uniform(0.5, 3, n), bulge_q=rng.uniform(0.3, 1, n),
                   bulge_pa=rng.uniform(0, 3, n), disk_a=rng.uniform(0.5, 4, n),
                   disk_q=rng.uniform(0.2, 1, n), disk_pa=rng.uniform(0, 3, n))


def test_batches_and_row_strided_output_do_not_change_the_image(monkeypatch):
    psf = PSFModel(PSFConfig(seeing=0.9), 0.2, (160, 180))
    src = scene()
    whole = np.zeros((160, 180))
    monkeypatch.setattr(render_module, "CHUNK", 1 << 22)
    renderer = Renderer(psf, 0.5)
    plan = renderer.render(src, whole)
    monkeypatch.setattr(render_module, "CHUNK", 500)
    canvas = FFTCanvas(160, 180)
    renderer.render(src, canvas.image, plan=plan)
    assert canvas.image.strides[0] > 180 * 8
    assert np.array_equal(canvas.image, whole)


def test_stamp_otf_in_blocks_and_its_bounded_cache(monkeypatch):
    monkeypatch.setattr("ksb.sim.psf.OTF_BLOCK", 50)
    monkeypatch.setattr("ksb.sim.psf.OTF_CACHE", 50_000)
    psf = PSFModel(PSFConfig(seeing=0.7), 0.206, (100, 100))
    n = 45
    fy = sfft.fftfreq(n)[:, None]
    fx = sfft.rfftfreq(n)[None, :]
    assert np.array_equal(psf.stamp_otf(n)[0, 0], psf.otf(fx, fy, 0))
    psf.stamp_otf(63)
    psf.stamp_otf(81)  # 81 x 41 x 16 bytes: alone over the bound
    assert list(psf._cache) == [81]


def test_release_is_harmless():
    a = np.ones(1000)
    assert memory.release() in (True, False)
    assert a.sum() == 1000


def test_cached_tables_are_the_computed_ones(tmp_path, monkeypatch):
    from ksb.sim.optics import ARCSEC, OpticalOTF, Pupil
    from ksb.sim.profiles import TruncatedProfileFT
    pupil = Pupil()
    lam = 0.8e-6
    du = lam / (64 * 0.206 * ARCSEC)
    d80 = {"defocus": 0.3, "coma_x": 0.1}

    def tables():
        otf = OpticalOTF(pupil, d80, lam, du, 0.5 * lam / (0.206 * ARCSEC))
        prof = TruncatedProfileFT(1.0, 1.0, 4.0, 9.0, 30.0)
        return otf.table, otf._re, prof._coef

    monkeypatch.setenv("KSB_CACHE", "off")
    fresh = tables()
    monkeypatch.setenv("KSB_CACHE", str(tmp_path))
    first, again = tables(), tables()   # computed and stored, then read back
    assert len(list(tmp_path.iterdir())) == 2
    for got in (first, again):
        assert np.array_equal(got[0], fresh[0]) and np.array_equal(got[1], fresh[1])
        assert all(np.array_equal(a, b) for a, b in zip(got[2], fresh[2]))
