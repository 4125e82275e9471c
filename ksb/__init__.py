"""ksb: weak-lensing shear with the KSB method, as set out by Erben et al. (2001).

The chain, one console script per step (see README.md)::

    ksb-stuff -> ksb-skymaker -> ksb-findpeaks -> ksb-measure -> ksb-psffit -> ksb-shear

The same steps from Python (:mod:`ksb.api`: arrays or ``FILE[EXT]`` names,
options as keyword arguments, the header keys and the WCS read as the tools
read them)::

    import ksb
    peaks = ksb.findpeaks("field.fits", nu_min=5)
    shapes = ksb.measure("field.fits", peaks)
    psf = ksb.psffit(shapes, "field.fits")
    result = ksb.shear(shapes, psf.model, header=psf.header)
    image = ksb.simulate(catalogue, ksb.SkyConfig(), seed=1).image

Every numerical step is an importable function on arrays (``ksb.detect``,
``ksb.measure.measure``, ``ksb.psf.build``, ``ksb.shear.estimate``); the
``ksb.cli`` modules are thin wrappers that read FITS, call :mod:`ksb.api`,
and write FITS.  Nothing heavy is imported by ``import ksb`` itself: each
name below is imported when first used.
"""

try:
    from ._version import version as __version__
except ImportError:  # a source tree that was never installed
    __version__ = "0.0.0+unknown"

#: the documented API: name -> module it comes from (imported on first use)
_API = {
    "findpeaks": "ksb.api",
    "measure": "ksb.measure",   # a callable module: ksb.api.measure
    "psffit": "ksb.api",
    "shear": "ksb.shear",       # a callable module: ksb.api.shear
    "simulate": "ksb.sim.skymaker",
    "make_catalogue": "ksb.sim.stuff",
    "FindConfig": "ksb.detect",
    "MeasureConfig": "ksb.measure",
    "SelectionConfig": "ksb.selection",
    "StarSelectConfig": "ksb.psf",
    "FitConfig": "ksb.psf",
    "ShearConfig": "ksb.shear",
    "SkyConfig": "ksb.sim.skymaker",
    "StuffConfig": "ksb.sim.stuff",
    "read_image": "ksb.fits",
    "read_table": "ksb.fits",
    "InputError": "ksb.errors",
    "KsbError": "ksb.errors",
}

__all__ = [*sorted(_API), "__version__"]


def __getattr__(name):
    if name not in _API:
        raise AttributeError(f"module 'ksb' has no attribute {name!r}")
    import importlib

    module = importlib.import_module(_API[name])
    if name in ("measure", "shear"):
        return module
    return getattr(module, name)


def __dir__():
    return sorted(set(globals()) | set(_API))
