"""The FFTs of the scale space, without the cost of importing scipy.fft.

``import scipy.fft`` takes 0.2-0.3 s (it pulls in scipy.special and scipy's
array-API layer), a fifth of a ksb-findpeaks run on a 2048^2 field, while
the transforms themselves come from one compiled module, scipy's
``pypocketfft``.  This module loads that compiled module by itself and calls
it exactly as scipy.fft's functions do (same arguments, same normalisation
codes), so every number is the same as with scipy.fft; where it cannot (a
scipy whose layout differs, or a self-check that fails) it falls back to
scipy.fft itself.  The module is registered under its own name, so a later
``import scipy.fft`` uses the same instance.

Only what :mod:`ksb.scalespace` and :mod:`ksb.detect` use is here:
:func:`rfft2`, :func:`irfft2`, :func:`fft`, :func:`ifft`, :func:`rfft`,
:func:`irfft`, :func:`next_fast_len`, :func:`fftfreq`, :func:`rfftfreq`,
with scipy.fft's signatures for the arguments used.  Set ``KSB_SCIPY_FFT=1``
to always go through scipy.fft (tests compare the two).
"""

import importlib.machinery
import importlib.util
import os
import sys

import numpy as np

#: the compiled module's name inside scipy
_NAME = "scipy.fft._pocketfft.pypocketfft"
#: pocketfft's normalisation codes: none, 1/sqrt(n), 1/n
_NORM = {None: 0, "backward": 0, "ortho": 1, "forward": 2}

_core = None      # the compiled module, or False once it failed (scipy.fft then)


def _load():
    """The compiled pocketfft module of scipy, loaded without scipy.fft (None: not possible)."""
    if os.environ.get("KSB_SCIPY_FFT"):
        return None
    if _NAME in sys.modules:
        return sys.modules[_NAME]
    try:
        spec = importlib.util.find_spec("scipy")  # locates scipy, does not import it
        folder = os.path.join(os.path.dirname(spec.origin), "fft", "_pocketfft")
        suffixes = tuple(importlib.machinery.EXTENSION_SUFFIXES)
        name = next(f for f in sorted(os.listdir(folder))
                    if f.startswith("pypocketfft.") and f.endswith(suffixes))
        path = os.path.join(folder, name)
        loader = importlib.machinery.ExtensionFileLoader(_NAME, path)
        mod = importlib.util.module_from_spec(
            importlib.util.spec_from_file_location(_NAME, path, loader=loader))
        loader.exec_module(mod)
        # the calls below, checked on a small case with a known answer
        x = np.array([1.0, 2.0, 0.0, -1.0])
        ok = np.allclose(mod.r2c(x, (0,), True, 0, None, 1), [2, 1 - 3j, 0])
        ok &= np.allclose(mod.c2r(mod.r2c(x, (0,), True, 0, None, 1), (0,), 4, False, 2,
                                  None, 1), x)
        ok &= np.allclose(mod.c2c(x + 0j, (0,), True, 0, None, 1), np.fft.fft(x))
        ok &= mod.good_size(1000, True) == 1000 and mod.good_size(1001, True) == 1024
        if not ok:
            return None
    except Exception:  # any other layout: use scipy.fft
        return None
    sys.modules[_NAME] = mod
    return mod


def _pfft():
    global _core
    if _core is None:
        _core = _load() or False
    return _core or None


def _scipy():
    import scipy.fft
    return scipy.fft


def _float(x):
    """x as scipy.fft takes it: floating or complex, native byte order, aligned."""
    x = np.asarray(x)
    if x.dtype == np.float16:
        return x.astype(np.float32)
    if x.dtype.kind not in "fc":
        return x.astype(np.float64)
    dt = x.dtype.newbyteorder("=")
    return np.array(x, dtype=dt, copy=True if not x.flags["ALIGNED"] else None)


def _fit(x, shape, axes):
    """x cut or zero-padded to ``shape`` along ``axes``."""
    if all(x.shape[a] >= n for a, n in zip(axes, shape)):
        index = [slice(None)] * x.ndim
        for a, n in zip(axes, shape):
            index[a] = slice(0, n)
        return x[tuple(index)]
    full = list(x.shape)
    for a, n in zip(axes, shape):
        full[a] = n
    out = np.zeros(full, x.dtype)
    index = tuple(slice(0, min(x.shape[a], full[a])) for a in range(x.ndim))
    out[index] = x[index]
    return out


def _axis(x, axis):
    return axis % x.ndim


def rfft2(x, workers=1):
    """``scipy.fft.rfft2(x, workers=workers)`` (last two axes)."""
    core = _pfft()
    if core is None:
        return _scipy().rfft2(x, workers=workers)
    x = _float(x)
    if x.dtype.kind == "c":
        raise TypeError("x must be a real sequence")
    axes = (x.ndim - 2, x.ndim - 1)
    return core.r2c(x, axes, True, 0, None, int(workers))


def irfft2(x, s, workers=1, overwrite_x=False):
    """``scipy.fft.irfft2(x, s=s, workers=workers)`` (last two axes)."""
    core = _pfft()
    if core is None:
        return _scipy().irfft2(x, s=s, workers=workers, overwrite_x=overwrite_x)
    x = _float(x)
    if x.dtype.kind != "c":
        x = x + 0j
    axes = (x.ndim - 2, x.ndim - 1)
    shape = (int(s[0]), int(s[1]) // 2 + 1)
    return core.c2r(_fit(x, shape, axes), axes, int(s[1]), False, 2, None, int(workers))


def _c2c(forward, x, axis, norm, workers):
    core = _pfft()
    if core is None:
        f = _scipy().fft if forward else _scipy().ifft
        return f(x, axis=axis, norm=norm, workers=workers)
    x = _float(x)
    inorm = _NORM[norm] if forward else 2 - _NORM[norm]
    return core.c2c(x, (_axis(x, axis),), forward, inorm, None, int(workers))


def fft(x, axis=-1, norm=None, workers=1):
    """``scipy.fft.fft(x, axis=axis, norm=norm, workers=workers)``."""
    return _c2c(True, x, axis, norm, workers)


def ifft(x, axis=-1, norm=None, workers=1):
    """``scipy.fft.ifft(x, axis=axis, norm=norm, workers=workers)``."""
    return _c2c(False, x, axis, norm, workers)


def rfft(x, axis=-1, workers=1):
    """``scipy.fft.rfft(x, axis=axis, workers=workers)``."""
    core = _pfft()
    if core is None:
        return _scipy().rfft(x, axis=axis, workers=workers)
    x = _float(x)
    if x.dtype.kind == "c":
        raise TypeError("x must be a real sequence")
    return core.r2c(x, (_axis(x, axis),), True, 0, None, int(workers))


def irfft(x, n, axis=-1, norm=None, workers=1):
    """``scipy.fft.irfft(x, n=n, axis=axis, norm=norm, workers=workers)``."""
    core = _pfft()
    if core is None:
        return _scipy().irfft(x, n=n, axis=axis, norm=norm, workers=workers)
    x = _float(x)
    if x.dtype.kind != "c":
        x = x + 0j
    ax = _axis(x, axis)
    x = _fit(x, (int(n) // 2 + 1,), (ax,))
    return core.c2r(x, (ax,), int(n), False, 2 - _NORM[norm], None, int(workers))


def next_fast_len(target, real=False):
    """``scipy.fft.next_fast_len(target, real)``."""
    core = _pfft()
    if core is None:
        return _scipy().next_fast_len(target, real)
    return core.good_size(int(target), bool(real))


def fftfreq(n):
    """``scipy.fft.fftfreq(n)`` (numpy's, which scipy's returns for numpy arrays)."""
    return np.fft.fftfreq(n)


def rfftfreq(n):
    """``scipy.fft.rfftfreq(n)``."""
    return np.fft.rfftfreq(n)
