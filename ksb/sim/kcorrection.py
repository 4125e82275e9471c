"""K-corrections from SED templates through passbands, tabulated on a z grid.

Stuff's luminosity functions are defined in a rest-frame *reference* band
(B_J, Vega magnitudes); a galaxy of absolute magnitude M_R at redshift z has,
in the observed band X, the apparent magnitude

    m_X = M_R + mu(z) + K_RX(z),

    K_RX(z) = -2.5 log10[ int S(lam / (1+z)) T_X(lam) dlam / int S(lam) T_R(lam) dlam ]
              + 2.5 log10(Z_X / Z_R),

with S the SED as a photon density (photons per unit wavelength, what
GalSim's ``SED`` returns), T the passband throughputs (photon-counting
detectors), and Z the photon rates of the magnitude systems' zero-point
spectra (AB or Vega) through each band (Hogg et al. 2002, eq. 13, in photon
units: a flat-f_nu source in AB gets K = -2.5 log10(1 + z)).  Stuff adds
linear K-corrections of bulge and disk, each with its own SED; so do we.

Templates and passbands come from GalSim's share directory (CWW E, Sbc,
Scd, Im extended by Bolzonella et al. 2000; LSST ugrizy, HST ACS and WFC3
bands; Vega).  GalSim has no B_J: :func:`bj_throughput` is an analytic
approximation to the Couch & Newell (1980) photographic B_J response.

Internal extinction (Stuff): a disk seen at inclination i is dimmed in the
reference band by alpha log10(1 / cos i) magnitudes (de Vaucouleurs'
alpha, per type); the same optical depth, with the wavelength dependence of
an extinction law, reddens bulge and disk SEDs, while the luminosity
function stays the reference-band magnitude *as seen*.  We use the Cardelli,
Clayton & Mathis (1989) law (Stuff ships the Gordon et al. 2003 LMC law,
which GalSim does not have).  Intergalactic absorption: Madau (1995).

The tables are K'(d, z) for each SED: the K-correction of the SED reddened
so that its reference-band dimming is d magnitudes, relative to its own
dimmed reference-band flux.  They are built once (~0.1 s) and interpolated.
"""

from functools import cache

import numpy as np

from ksb.errors import ConfigError, InputError, KsbValueError

#: magnitude systems of :class:`Band` (either case)
MAGSYS = ("AB", "vega")
#: Stuff's galaxy SED names -> GalSim template files
CWW = {"E": "CWW_E_ext.sed", "Sbc": "CWW_Sbc_ext.sed", "Scd": "CWW_Scd_ext.sed",
       "Im": "CWW_Im_ext.sed"}

#: wavelength range of the CWW templates in GalSim [nm]
SED_RANGE = (9.1, 2205.0)

LYMAN_SERIES = np.array([121.567, 102.572, 97.2537, 94.9743])  # nm
LYMAN_A = np.array([3.6e-3, 1.7e-3, 1.2e-3, 9.3e-4])  # Madau (1995) eqs. 12, 15
LYMAN_LIMIT = 91.18  # nm


def _galsim():
    try:
        import galsim  # heavy import, only where SEDs and bands are needed
    except ImportError:
        raise InputError("needs GalSim for the SEDs and bandpasses, which the 'sim' extra "
                         "installs: pip install 'ksb[sim]'") from None
    return galsim


# -- passbands -------------------------------------------------------------------
def bj_throughput(wave):
    """Approximate Couch & Newell (1980) B_J response (IIIa-J + GG395).

    A smooth box with half-power points at 387 and 531 nm, logistic edges
    (4 and 5 nm) and a throughput falling by 28 % per 100 nm redward of
    420 nm, as the published curve does; peak 1.

    Parameters
    ----------
    wave : array
        Wavelength [nm].
    """
    wave = np.asarray(wave, dtype=float)
    blue = 1.0 / (1.0 + np.exp(-(wave - 387.0) / 4.0))
    red = 1.0 / (1.0 + np.exp((wave - 531.0) / 5.0))
    slope = 1.0 - 0.0028 * np.clip(wave - 420.0, 0.0, None)
    return blue * red * slope


class Band:
    """A passband: throughput on a wavelength grid, and magnitude zero-points.

    Parameters
    ----------
    name : str
        ``"B_J"`` (built in) or a GalSim bandpass file in its share
        directory, without ``.dat`` (``"LSST_i"``, ``"ACS_wfc_F814W"``...).
    magsys : {"AB", "vega"}
        Magnitude system of magnitudes in this band.
    step : float
        Integration step [nm].
    """

    def __init__(self, name, magsys="AB", step=1.0):
        galsim = _galsim()
        self.name, self.magsys = name, magsys
        if name.upper() in ("B_J", "BJ"):
            table = galsim.LookupTable(np.arange(340.0, 620.0, 0.5),
                                       bj_throughput(np.arange(340.0, 620.0, 0.5)))
            bp = galsim.Bandpass(table, wave_type="nm")
        else:
            try:
                bp = galsim.Bandpass(f"{name}.dat", wave_type="nm")
            except (OSError, ValueError, galsim.GalSimError):
                raise ConfigError(f"no GalSim bandpass {name!r} (known: B_J, "
                                  f"{', '.join(known_bands())})", "band") from None
        self.bandpass = bp
        n = max(int(np.ceil((bp.red_limit - bp.blue_limit) / step)), 16)
        self.wave = np.linspace(bp.blue_limit, bp.red_limit, n + 1)
        # trapezoid weights x throughput: a photon integral is weights @ S(wave)
        w = np.full(n + 1, self.wave[1] - self.wave[0])
        w[0] *= 0.5
        w[-1] *= 0.5
        self.weights = w * bp(self.wave)
        # zero-point spectra as GalSim defines them (3631 Jy; its vega.txt), integrated
        # with the same weights as every SED so that K is exact for them
        if magsys.upper() == "AB":
            zsed = galsim.SED(lambda w: 3631e-23, wave_type="nm", flux_type="fnu")
        elif magsys.upper() == "VEGA":
            zsed = galsim.SED("vega.txt", wave_type="nm", flux_type="flambda")
        else:
            raise ConfigError(f"unknown magnitude system {magsys!r} (AB or vega)", "magsys")
        #: photon rate of the zero-point spectrum [photons/s/cm^2], GalSim units
        self.zero_rate = float(self.weights @ zsed(self.wave))


def known_bands():
    """GalSim's shipped bandpass names (without ``.dat``)."""
    import os
    galsim = _galsim()
    d = os.path.join(galsim.meta_data.share_dir, "bandpasses")
    return sorted(f[:-4] for f in os.listdir(d) if f.endswith(".dat"))


# -- SEDs --------------------------------------------------------------------------
@cache
def _sed_table(name):
    galsim = _galsim()
    fname = CWW.get(name, name)
    try:
        sed = galsim.SED(fname, wave_type="Angstrom", flux_type="flambda")
    except (OSError, ValueError, galsim.GalSimError):
        raise ConfigError(f"no GalSim SED {name!r} (known: {', '.join(CWW)})",
                          "sed") from None
    lo, hi = max(sed.blue_limit, SED_RANGE[0]), min(sed.red_limit, SED_RANGE[1])
    wave = np.geomspace(lo, hi, 8000)
    return wave, sed(wave)  # photons / nm / cm^2 / s (arbitrary normalisation)


def sed_photons(name, wave):
    """Photon density of the rest-frame SED ``name`` at ``wave`` [nm]; 0 outside.

    ``name`` may also be a function of wavelength [nm] returning the photon
    density (tests use analytic spectra).
    """
    if callable(name):
        return name(np.asarray(wave, dtype=float))
    grid, phot = _sed_table(name)
    return np.interp(wave, grid, phot, left=0.0, right=0.0)


# -- extinction laws ---------------------------------------------------------------
def ccm89(wave, r_v=3.1):
    """Cardelli, Clayton & Mathis (1989) extinction A_lambda / A_V.

    Parameters
    ----------
    wave : array
        Wavelength [nm]; the law is defined for 0.3 <= 1/lambda[um] <= 10,
        and held at its end values outside (power law in the infrared).
    r_v : float
        A_V / E(B - V).
    """
    x = 1000.0 / np.asarray(wave, dtype=float)  # um^-1
    a = np.zeros_like(x)
    b = np.zeros_like(x)
    ir = x < 1.1
    xi = np.clip(x[ir], 1e-3, None)
    a[ir], b[ir] = 0.574 * xi ** 1.61, -0.527 * xi ** 1.61
    opt = (x >= 1.1) & (x < 3.3)
    y = x[opt] - 1.82
    a[opt] = np.polyval([0.32999, -0.77530, 0.01979, 0.72085, -0.02427, -0.50447,
                         0.17699, 1.0], y)
    b[opt] = np.polyval([-2.09002, 5.30260, -0.62251, -5.38434, 1.07233, 2.28305,
                         1.41338, 0.0], y)
    uv = (x >= 3.3) & (x < 8.0)
    xu = x[uv]
    fa = np.where(xu > 5.9, -0.04473 * (xu - 5.9) ** 2 - 0.009779 * (xu - 5.9) ** 3, 0.0)
    fb = np.where(xu > 5.9, 0.2130 * (xu - 5.9) ** 2 + 0.1207 * (xu - 5.9) ** 3, 0.0)
    a[uv] = 1.752 - 0.316 * xu - 0.104 / ((xu - 4.67) ** 2 + 0.341) + fa
    b[uv] = -3.090 + 1.825 * xu + 1.206 / ((xu - 4.62) ** 2 + 0.263) + fb
    fuv = x >= 8.0
    xf = np.clip(x[fuv], 8.0, 10.0) - 8.0
    a[fuv] = np.polyval([-0.070, 0.137, -0.628, -1.073], xf)
    b[fuv] = np.polyval([0.374, -0.420, 4.257, 13.670], xf)
    return a + b / r_v


def madau_transmission(wave_obs, z):
    """Mean IGM transmission exp(-tau_eff) of Madau (1995).

    Lyman-series line blanketing (Lyman alpha to delta, eqs. 12 and 15) and
    the approximation to the photoelectric absorption of Lyman-limit systems
    (footnote 3); zero shortward of 60 nm in the rest frame, where the
    approximation fails.

    Parameters
    ----------
    wave_obs : array
        Observed wavelength [nm].
    z : array
        Source redshift (broadcast against ``wave_obs``).
    """
    lam = np.asarray(wave_obs, dtype=float)
    zp1 = 1.0 + np.asarray(z, dtype=float)
    lam, zp1 = np.broadcast_arrays(lam, zp1)
    tau = np.zeros(lam.shape)
    for lj, aj in zip(LYMAN_SERIES, LYMAN_A):
        inside = lam < lj * zp1
        tau += np.where(inside, aj * (lam / lj) ** 3.46, 0.0)
    xc = lam / LYMAN_LIMIT
    cont = lam < LYMAN_LIMIT * zp1
    xcc = np.clip(xc, 1.0, None)
    tc = (0.25 * xcc ** 3 * (zp1 ** 0.46 - xcc ** 0.46)
          + 9.4 * xcc ** 1.5 * (zp1 ** 0.18 - xcc ** 0.18)
          - 0.7 * xcc ** 3 * (xcc ** -1.32 - zp1 ** -1.32)
          - 0.023 * (zp1 ** 1.68 - xcc ** 1.68))
    tau += np.where(cont, np.clip(tc, 0.0, None), 0.0)
    trans = np.exp(-tau)
    return np.where(lam < 60.0 * zp1, 0.0, trans)


# -- tables ------------------------------------------------------------------------
class KTable:
    """K'(d, z) for one SED, observed band and reference band.

    Parameters
    ----------
    sed : str or callable
        Template name (``"E"``, ``"Sbc"``, ``"Scd"``, ``"Im"`` or a GalSim file),
        or a photon density function of wavelength [nm].
    band, ref : Band
        Observed and reference passbands.
    z : array
        Redshift grid (increasing from 0).
    dm : array
        Reference-band internal-extinction grid [mag] (increasing from 0).
    igm : bool
        Apply Madau (1995) intergalactic absorption.
    r_v : float
        R_V of the extinction law.

    Attributes
    ----------
    k : array (len(dm), len(z))
        K' [mag]: m_X = M_R(as seen) + mu(z) + K'.
    """

    def __init__(self, sed, band, ref, z, dm, igm=True, r_v=3.1):
        self.sed, self.z, self.dm = sed, np.asarray(z, float), np.asarray(dm, float)
        # reference band, rest frame: dimming d(A_V) -> A_V(d) for this SED
        s_ref = sed_photons(sed, ref.wave)
        k_ref = ccm89(ref.wave, r_v)
        av = np.linspace(0.0, 4.0 * max(self.dm.max(), 0.1) + 1.0, 801)
        n_ref = (ref.weights * s_ref) @ np.exp(-0.4 * np.log(10) * np.outer(k_ref, av))
        dim = -2.5 * np.log10(n_ref / n_ref[0])
        if dim[-1] < self.dm.max():
            raise KsbValueError("more internal extinction than the A_V grid "
                                f"covers ({dim[-1]:.3g} mag)", "dm")
        self.av = np.interp(self.dm, dim, av)  # dim increases with A_V
        # observed band: rest wavelengths lam / (1 + z) for every z
        rest = band.wave[None, :] / (1.0 + self.z[:, None])
        s_obs = sed_photons(sed, rest)
        if igm:
            s_obs = s_obs * madau_transmission(band.wave[None, :], self.z[:, None])
        k_obs = ccm89(rest, r_v)
        k = np.empty((len(self.dm), len(self.z)))
        zero = 2.5 * np.log10(band.zero_rate / ref.zero_rate)
        for i, a in enumerate(self.av):
            n_obs = (s_obs * np.exp(-0.4 * np.log(10) * a * k_obs)) @ band.weights
            with np.errstate(divide="ignore"):
                k[i] = -2.5 * np.log10(n_obs / n_ref[0]) - self.dm[i] + zero
        self.k = np.where(np.isfinite(k), k, 99.0)  # no flux: "infinitely faint"
        self._lz = np.log1p(self.z)

    @classmethod
    def from_table(cls, sed, z, dm, k):
        """A KTable from a stored ``k`` array (see :mod:`ksb.cache`)."""
        t = cls.__new__(cls)
        t.sed, t.z, t.dm = sed, np.asarray(z, float), np.asarray(dm, float)
        t.k = np.asarray(k, float)
        t._lz = np.log1p(t.z)
        return t

    def __call__(self, z, dm):
        """Bilinear interpolation of K' at (dm, z) per galaxy (arrays)."""
        lz = np.log1p(np.asarray(z, float))
        fz = np.interp(lz, self._lz, np.arange(len(self._lz)))
        fd = np.interp(np.asarray(dm, float), self.dm, np.arange(len(self.dm)))
        iz = np.minimum(fz.astype(int), len(self._lz) - 2)
        idd = np.minimum(fd.astype(int), max(len(self.dm) - 2, 0))
        tz, td = fz - iz, fd - idd
        if len(self.dm) == 1:
            return self.k[0, iz] * (1 - tz) + self.k[0, iz + 1] * tz
        k = self.k
        return ((k[idd, iz] * (1 - tz) + k[idd, iz + 1] * tz) * (1 - td)
                + (k[idd + 1, iz] * (1 - tz) + k[idd + 1, iz + 1] * tz) * td)
