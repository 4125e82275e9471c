"""FLRW distances on a redshift grid, and slices of constant comoving depth.

Stuff integrates the galaxy population from far away to z = 0 in redshift
slices of constant comoving depth (its ``DISTANCE_STEP``, in h^-1 Mpc), and
needs for every slice its volume and for every galaxy its luminosity
distance (apparent magnitude) and angular-diameter distance (angular size).
We take the expansion rate E(z) = H(z)/H0 from astropy (matter + curvature +
Lambda, no radiation, as Stuff), integrate it once on a fine grid and
interpolate; the tests compare every distance with astropy's own.
"""

from functools import cached_property

import numpy as np

from ksb import cache
from ksb.errors import KsbValueError

C_KMS = 299792.458  # speed of light [km/s]


class Cosmology:
    """Distances for an FLRW universe, tabulated to ``zmax``.

    Parameters
    ----------
    h0 : float
        Hubble constant [km/s/Mpc] (Erben et al. 2001: 65).
    omega_m, omega_l : float
        Matter and cosmological-constant densities in units of the critical
        density (the paper: 0.3, 0.7); curvature is 1 - omega_m - omega_l.
    zmax : float
        Largest redshift tabulated.
    nz : int
        Grid points (uniform in ln(1 + z)).

    Notes
    -----
    Distances are in Mpc.  The comoving distance chi(z) = D_H int_0^z dz'/E(z')
    (D_H = c / H0) is integrated with the trapezoid rule on a fine grid; the
    transverse comoving distance D_M = D_H sinn(sqrt|Ok| chi/D_H)/sqrt|Ok|,
    D_L = (1 + z) D_M, D_A = D_M / (1 + z), and the comoving volume
    (Hogg 1999, eqs. 16, 21, 18, 29).
    """

    def __init__(self, h0=65.0, omega_m=0.3, omega_l=0.7, zmax=20.0, nz=20001):
        self.h0, self.omega_m, self.omega_l = float(h0), float(omega_m), float(omega_l)
        self.h = self.h0 / 100.0
        self.omega_k = 1.0 - self.omega_m - self.omega_l
        self.zmax = float(zmax)
        self.d_h = C_KMS / self.h0
        grid = cache.arrays("cosmology", [1, self.h0, self.omega_m, self.omega_l, self.zmax,
                                          int(nz)], lambda: self._build(nz))
        self.z_grid, self.chi_grid = grid["z"], grid["chi"]

    @cached_property
    def astropy(self):
        """astropy's LambdaCDM with these parameters (imported on first use)."""
        from astropy.cosmology import LambdaCDM

        return LambdaCDM(H0=self.h0, Om0=self.omega_m, Ode0=self.omega_l, Tcmb0=0.0)

    def _build(self, nz):
        """z and comoving distance on a grid uniform in ln(1 + z), from astropy's E(z)."""
        lz = np.linspace(0.0, np.log1p(self.zmax), nz)
        z = np.expm1(lz)
        # d chi / d ln(1+z) = D_H (1+z) / E(z) is smooth in ln(1+z): a fine uniform
        # grid there and the trapezoid rule give chi to ~1e-9 relative
        f = self.d_h * (1.0 + z) / self.astropy.efunc(z)
        dl = lz[1] - lz[0]
        chi = np.zeros_like(lz)
        chi[1:] = np.cumsum(0.5 * dl * (f[1:] + f[:-1]))
        return {"z": z, "chi": chi}

    def _transverse(self, chi):
        ok = self.omega_k
        if abs(ok) < 1e-12:
            return chi
        s = np.sqrt(abs(ok)) / self.d_h
        return (np.sinh(s * chi) if ok > 0 else np.sin(s * chi)) / s

    # -- distances (Mpc) ---------------------------------------------------------
    def _check(self, z):
        z = np.asarray(z, dtype=float)
        if np.any(z > self.zmax * (1 + 1e-12)) or np.any(z < 0):
            raise KsbValueError(f"outside the tabulated range [0, {self.zmax}]", "z")
        return z

    def comoving_distance(self, z):
        """Line-of-sight comoving distance chi(z) [Mpc]."""
        z = self._check(z)
        return np.interp(np.log1p(z), np.log1p(self.z_grid), self.chi_grid)

    def transverse_distance(self, z):
        """Transverse comoving distance D_M(z) [Mpc]."""
        return self._transverse(self.comoving_distance(z))

    def luminosity_distance(self, z):
        """D_L = (1 + z) D_M [Mpc]."""
        return (1.0 + np.asarray(z, dtype=float)) * self.transverse_distance(z)

    def angular_distance(self, z):
        """Angular-diameter distance D_A = D_M / (1 + z) [Mpc]."""
        return self.transverse_distance(z) / (1.0 + np.asarray(z, dtype=float))

    def distmod(self, z):
        """Distance modulus mu = 5 log10(D_L / 10 pc) [mag]; -inf at z = 0."""
        with np.errstate(divide="ignore"):
            return 5.0 * np.log10(self.luminosity_distance(z)) + 25.0

    def comoving_volume(self, z):
        """Comoving volume per steradian inside redshift z [Mpc^3 / sr]."""
        return self._volume_at(self.comoving_distance(z))

    def _volume_at(self, chi):
        # Hogg (1999) eq. 29, divided by 4 pi
        dm = self._transverse(np.asarray(chi, dtype=float))
        ok = self.omega_k
        if abs(ok) < 1e-12:
            return dm ** 3 / 3.0
        x = dm / self.d_h
        s = np.sqrt(abs(ok))
        inv = np.arcsinh(s * x) if ok > 0 else np.arcsin(s * x)
        return self.d_h ** 3 / (2.0 * ok) * (x * np.sqrt(1.0 + ok * x * x) - inv / s)

    def z_at_comoving(self, chi):
        """Inverse of :meth:`comoving_distance` [Mpc -> z]."""
        return np.expm1(np.interp(chi, self.chi_grid, np.log1p(self.z_grid)))

    # -- Stuff's slices ------------------------------------------------------------
    def slices(self, depth, zmax=None):
        """Redshift slices of constant comoving depth from 0 to ``zmax``.

        Parameters
        ----------
        depth : float
            Comoving depth of a slice [Mpc] (Stuff: 5 h^-1 Mpc).
        zmax : float, optional
            Far edge of the last slice (default: the table's ``zmax``); the
            last slice is shortened to end there.

        Returns
        -------
        zlo, zhi : arrays
            Near and far redshift of each slice.
        volume : array
            Comoving volume of each slice per steradian [Mpc^3 / sr].
        """
        zmax = self.zmax if zmax is None else min(float(zmax), self.zmax)
        chimax = float(self.comoving_distance(zmax))
        edges = np.arange(0.0, chimax, depth)
        edges = np.append(edges, chimax)
        z = self.z_at_comoving(edges)
        z[-1] = zmax
        vol = self._volume_at(edges)
        return z[:-1], z[1:], np.diff(vol)
