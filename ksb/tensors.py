"""Batches of 2x2 tensors: the polarisabilities P^sm, P^sh, P^g and their algebra.

KSB's polarisabilities are 2x2 matrices per object (Erben et al. 2001,
sect. 2); the code holds a batch of them as an (N, 2, 2) array and a
table holds one column per component, ``<prefix>11 <prefix>12 <prefix>21
<prefix>22`` (``psm11`` .. ``psm22``: row index first).  :func:`from_columns`
and :func:`to_columns` are the only places that convert between the two.

The algebra is written out for 2x2 matrices: a closed form works on the
whole batch at once, gives NaN (not an exception) for a singular matrix,
and fixes the floating-point expression in one place.
"""

import numpy as np

#: component suffixes in column order (row index first)
COMPONENTS = ("11", "12", "21", "22")
_INDEX = ((0, 0), (0, 1), (1, 0), (1, 1))


def columns(prefix):
    """The table column names of a tensor: ``columns("psm")`` -> psm11 psm12 psm21 psm22."""
    return tuple(prefix + c for c in COMPONENTS)


def from_columns(table, prefix):
    """(N, 2, 2) float array from the columns ``<prefix>11`` .. ``<prefix>22`` of ``table``.

    Parameters
    ----------
    table : structured ndarray (or a row, or a mapping of columns)
    prefix : str
        ``"psm"``, ``"psh"``, ``"pg"``.
    """
    c11, c12, c21, c22 = (table[name] for name in columns(prefix))
    return np.stack([np.stack([c11, c12], -1), np.stack([c21, c22], -1)], -2).astype(float)


def to_columns(tensor, prefix, out=None):
    """The components of an (N, 2, 2) array as table columns.

    Parameters
    ----------
    tensor : ndarray (..., 2, 2)
    prefix : str
    out : structured ndarray, optional
        Filled in place (its columns ``<prefix>11`` .. ``<prefix>22``).

    Returns
    -------
    ``out`` if given, else a dict column name -> ndarray (...).
    """
    cols = {name: tensor[..., i, j] for name, (i, j) in zip(columns(prefix), _INDEX)}
    if out is None:
        return cols
    for name, values in cols.items():
        out[name] = values
    return out


def det(a):
    """Determinant of each matrix of ``a`` (..., 2, 2)."""
    return a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]


def trace(a):
    """Trace of each matrix of ``a`` (..., 2, 2)."""
    return a[..., 0, 0] + a[..., 1, 1]


def solve(a, b):
    """x = a^-1 b for a batch of 2x2 systems; NaN where a is singular.

    Parameters
    ----------
    a : ndarray (N, 2, 2)
    b : ndarray (N, 2)

    Returns
    -------
    ndarray (N, 2)
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    d = det(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where((d != 0) & np.isfinite(d), 1.0 / d, np.nan)
        x0 = (a[:, 1, 1] * b[:, 0] - a[:, 0, 1] * b[:, 1]) * inv
        x1 = (a[:, 0, 0] * b[:, 1] - a[:, 1, 0] * b[:, 0]) * inv
    return np.stack([x0, x1], axis=-1)


def matvec(a, v):
    """a v for a batch: (N, 2, 2) x (N, 2) -> (N, 2)."""
    return np.einsum("nab,nb->na", a, v)


def matmul(a, b):
    """a b for a batch: (N, 2, 2) x (N, 2, 2) -> (N, 2, 2)."""
    return np.einsum("nab,nbc->nac", a, b)
