"""KSB weighted moments, ellipticity and polarisabilities (KSB 1995 appendix).

Notation follows Erben et al. (2001, sect. 2) and Hoekstra et al. (1998).
With offsets (x, y) from the weighted centroid, the Gaussian weight of scale
rg (``s2 = rg**2``)::

    W = exp(-r^2 / 2 s2),   W' = dW/d(r^2) = -W / (2 s2),   W'' = W / (4 s2^2)

and the spin-2 combinations ``x2_1 = x^2 - y^2``, ``x2_2 = 2 x y``, the
quantities are sums over the pixels of the integration box
``|x|, |y| <= box_factor * rg`` (the paper: 3 rg; pixels straddling its
edge count by the fraction of them inside, :func:`box_fraction`):

* ``Q_ij = sum I W x_i x_j``; ``chi = (Q11 - Q22, 2 Q12) / Tr Q``;
* shear polarisability ``P^sh = X^sh / Tr Q - chi e^sh`` with
  ``X^sh_ab = sum I [2 W r^2 delta_ab + 2 W' x2_a x2_b]`` and
  ``e^sh_a = sum I [2 W x2_a + 2 W' r^2 x2_a] / Tr Q``;
* smear polarisability ``P^sm = 1/2 (X^sm / Tr Q - chi e^sm)`` with
  ``X^sm_ab = sum I [(2 W + 4 W' r^2) delta_ab + 2 W'' x2_a x2_b]`` and
  ``e^sm_a = sum I [4 W' + 2 W'' r^2] x2_a / Tr Q``.

These are IMCAT's ``getshape.c`` sums (with its "factor 2 fix" in P^sm),
except that *every* term is evaluated at the same sub-pixel offsets from the
centroid: IMCAT evaluates W at sub-pixel offsets but the polynomial factors
of the polarisabilities at integer offsets, which biases P^sh and P^sm for
small objects.

With this normalisation a shear g changes chi by ``P^sh g`` and a small
anisotropic smearing kernel q with ``p_a = int q(phi) phi2_a d^2phi``
changes it by ``P^sm p`` (tests check both by finite differences).

Everything the polarisabilities need is a polynomial of degree <= 4 times
W, so all of them follow from the moments ``M_pq = sum I W x^p y^q``
(p + q <= 4).  Because both the weight and the square box factorise in x
and y, ``M_pq = (w_y y^q)^T I (w_x x^p)`` is two small matrix products per
object: :func:`weighted_moments` does that for a whole batch of stamps at
once.  :func:`reference_ksb` is the plain, readable evaluation of the sums
above, kept to test the fast path against.
"""

import numpy as np

#: index pairs (p, q) of the moments M_pq = sum I W x^p y^q used below
ORDER = 4


def box_fraction(d, half_box):
    """Fraction of a unit pixel at offset ``d`` inside ``|x| <= half_box``.

    The paper integrates over ``|dx|, |dy| <= 3 rg``.  Counting each pixel in
    or out by its centre makes every moment jump when the centroid or rg
    moves a pixel across the box edge (for profiles with wings, such as de
    Vaucouleurs, enough to change a measured shear by several per cent, and
    to make the centroid iteration hop between two points); weighting the
    edge pixels by the fraction of their width inside the box makes the sums
    continuous, as the integral is.
    """
    return np.clip(half_box - np.abs(d) + 0.5, 0.0, 1.0)


def axis_weights(offsets, rg, half_box, order):
    """Per-axis Gaussian weight times powers of the offset, box-truncated.

    Parameters
    ----------
    offsets : ndarray (N, n)
        Pixel-centre coordinate minus centroid along one axis.
    rg : ndarray (N,)
        Weight scale (sigma of W), pixels.
    half_box : ndarray (N,)
        Half-size of the integration box, pixels (``box_factor * rg``);
        edge pixels count by the fraction inside (:func:`box_fraction`).
    order : int
        Highest power of the offset.

    Returns
    -------
    ndarray (N, n, order + 1)
        ``w(d) d^k`` for k = 0..order, zero outside the box.
    """
    d = offsets
    w = np.exp(-0.5 * (d / rg[:, None]) ** 2)
    w *= box_fraction(d, half_box[:, None])
    out = np.empty(d.shape + (order + 1,))
    out[..., 0] = w
    for k in range(1, order + 1):
        out[..., k] = out[..., k - 1] * d
    return out


def weighted_moments(stamps, dx, dy, rg, half_box, order=ORDER):
    """All weighted moments ``M[:, p, q] = sum I W x^p y^q`` for a batch.

    Parameters
    ----------
    stamps : ndarray (N, ny, nx)
        Sky-subtracted pixel values, bad pixels set to 0.
    dx : ndarray (N, nx)
        x offset of each stamp column from the centroid (pixels).
    dy : ndarray (N, ny)
        y offset of each stamp row from the centroid (pixels).
    rg, half_box : ndarray (N,)
        Weight scale and box half-size (pixels).
    order : int
        Highest total order needed.

    Returns
    -------
    ndarray (N, order + 1, order + 1), indexed [object, p (x power), q (y power)].
    Entries with p + q > order are computed too (they come for free).
    """
    bx = axis_weights(dx, rg, half_box, order)   # (N, nx, K)
    by = axis_weights(dy, rg, half_box, order)   # (N, ny, K)
    t = np.matmul(stamps, bx)                    # (N, ny, K): sum over x
    m = np.matmul(by.transpose(0, 2, 1), t)      # (N, K_y, K_x)
    return m.transpose(0, 2, 1)


def ksb_from_moments(m, rg):
    """Ellipticity and polarisabilities from the moments of :func:`weighted_moments`.

    Parameters
    ----------
    m : ndarray (N, K, K), K >= 5
        ``m[:, p, q] = sum I W x^p y^q`` about the centroid.
    rg : ndarray (N,)
        Weight scale (pixels).

    Returns
    -------
    dict of ndarray
        ``m00`` (sum I W), ``trq`` (Tr Q), ``q11 q12 q22``, ``e`` (N, 2),
        ``psm`` (N, 2, 2) in pix^-2, ``psh`` (N, 2, 2).  Where Tr Q <= 0 the
        ellipticity and polarisabilities are NaN.
    """
    s2 = np.asarray(rg, dtype=float) ** 2
    m00 = m[:, 0, 0]
    q11, q12, q22 = m[:, 2, 0], m[:, 1, 1], m[:, 0, 2]
    trq = q11 + q22
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = np.where(trq > 0, 1.0 / trq, np.nan)
    e = np.stack([(q11 - q22) * inv, 2.0 * q12 * inv], axis=1)

    # degree-4 sums: D_ab = sum I W x2_a x2_b, R_a = sum I W r^2 x2_a
    m40, m31, m22, m13, m04 = m[:, 4, 0], m[:, 3, 1], m[:, 2, 2], m[:, 1, 3], m[:, 0, 4]
    d11 = m40 - 2.0 * m22 + m04
    d22 = 4.0 * m22
    d12 = 2.0 * (m31 - m13)
    big_d = np.stack([np.stack([d11, d12], -1), np.stack([d12, d22], -1)], -2)
    big_r = np.stack([m40 - m04, 2.0 * (m31 + m13)], axis=1)
    eye = np.eye(2)[None]

    # shear: X^sh = 2 TrQ delta - D / s2 ; e^sh = 2 e - R / (s2 TrQ)
    xsh = 2.0 * trq[:, None, None] * eye - big_d / s2[:, None, None]
    esh = 2.0 * e - big_r * (inv / s2)[:, None]
    psh = xsh * inv[:, None, None] - e[:, :, None] * esh[:, None, :]

    # smear: X^sm = (2 M00 - 2 TrQ / s2) delta + D / (2 s2^2) ;
    #        e^sm = -2 e / s2 + R / (2 s2^2 TrQ)
    xsm = (2.0 * m00 - 2.0 * trq / s2)[:, None, None] * eye + big_d / (2.0 * s2**2)[:, None, None]
    esm = -2.0 * e / s2[:, None] + big_r * (inv / (2.0 * s2**2))[:, None]
    psm = 0.5 * (xsm * inv[:, None, None] - e[:, :, None] * esm[:, None, :])
    return {"m00": m00, "trq": trq, "q11": q11, "q12": q12, "q22": q22,
            "e": e, "psm": psm, "psh": psh}


def reference_ksb(stamp, xc, yc, rg, box_factor=3.0):
    """Plain per-pixel evaluation of the KSB sums for one stamp (for tests).

    Parameters
    ----------
    stamp : ndarray (ny, nx)
        Sky-subtracted image; pixel (i, j) has its centre at (x, y) = (j, i).
    xc, yc : float
        Centroid in the same coordinates.
    rg : float
        Weight scale.
    box_factor : float
        Box half-size in units of rg.

    Returns
    -------
    dict with ``e`` (2,), ``psm`` (2, 2), ``psh`` (2, 2), ``m00``, ``trq``.
    """
    ny, nx = stamp.shape
    yy, xx = np.mgrid[0:ny, 0:nx].astype(float)
    x = xx - xc
    y = yy - yc
    hb = box_factor * rg
    f = stamp * box_fraction(x, hb) * box_fraction(y, hb)
    r2 = x * x + y * y
    s2 = rg * rg
    w = np.exp(-0.5 * r2 / s2)
    wp = -0.5 * w / s2
    wpp = 0.25 * w / s2**2
    x2 = [x * x - y * y, 2.0 * x * y]

    q11, q22, q12 = (f * w * x * x).sum(), (f * w * y * y).sum(), (f * w * x * y).sum()
    trq = q11 + q22
    e = np.array([(q11 - q22) / trq, 2.0 * q12 / trq])
    xsh = np.zeros((2, 2))
    xsm = np.zeros((2, 2))
    esh = np.zeros(2)
    esm = np.zeros(2)
    for a in range(2):
        esh[a] = (f * (2.0 * w * x2[a] + 2.0 * wp * r2 * x2[a])).sum() / trq
        esm[a] = (f * (4.0 * wp + 2.0 * wpp * r2) * x2[a]).sum() / trq
        for b in range(2):
            delta = 1.0 if a == b else 0.0
            xsh[a, b] = (f * (2.0 * w * r2 * delta + 2.0 * wp * x2[a] * x2[b])).sum()
            xsm[a, b] = (f * ((2.0 * w + 4.0 * wp * r2) * delta
                              + 2.0 * wpp * x2[a] * x2[b])).sum()
    psh = xsh / trq - np.outer(e, esh)
    psm = 0.5 * (xsm / trq - np.outer(e, esm))
    return {"e": e, "psm": psm, "psh": psh, "m00": (f * w).sum(), "trq": trq}
