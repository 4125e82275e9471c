"""Nearest neighbours without a k-d tree (and without importing scipy.spatial).

``import scipy.spatial`` costs ~0.3 s (it pulls in scipy.sparse, linalg and
special), more than the searches the tools make per run; these give the
same neighbours as ``scipy.spatial.cKDTree`` (up to the order of exactly
equidistant points):

* :func:`nearest`: the nearest point within a distance, of every query, or
  of every point the nearest other one (points hashed into square cells,
  each query looking at 3 x 3 cells; ksb-findpeaks' linking across levels,
  the flag footprints, the selection's neighbour cut);
* :func:`knn`: the k nearest points of every point (ksb-shear's weights),
  by brute force in chunks up to :data:`BRUTE_MAX` points, by cKDTree above
  (where its import is small beside the work).
"""

import numpy as np

#: knn() by brute force up to this many points (n^2 distances, in chunks)
BRUTE_MAX = 4000
#: distances per chunk of knn()'s brute force
CHUNK = 1 << 18


def nearest(points, queries=None, dmax=np.inf):
    """The nearest of ``points`` (m, 2) to each of ``queries`` (n, 2), if closer than dmax.

    Returns (dist, idx) as ``scipy.spatial.cKDTree(points).query(queries,
    k=1, distance_upper_bound=dmax)`` does: dist = inf and idx = m where no
    point lies strictly within dmax; of equidistant points the first.  With
    ``queries`` None each point is a query and its own index is skipped (the
    nearest *other* point, ``query(points, k=2)[:, 1]``).

    The points are counted into square cells (about four per point, or of
    side dmax), each query looks at its own and the 8 neighbouring cells:
    array operations over all (query, candidate) pairs.  A candidate no
    further than a cell's side is the nearest point; queries without one
    (or without any) are searched again with cells 4 times as large, until
    the cells are at least dmax or cover all the points.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    others = queries is None
    queries = points if others else np.asarray(queries, dtype=float).reshape(-1, 2)
    m, n = len(points), len(queries)
    dist = np.full(n, np.inf)
    idx = np.full(n, m, dtype=np.int64)
    dmax = float(dmax)
    if m == 0 or n == 0 or not dmax > 0:
        return dist, idx
    px, py = np.ascontiguousarray(points[:, 0]), np.ascontiguousarray(points[:, 1])
    x0, y0 = px.min(), py.min()
    wx, wy = px.max() - x0, py.max() - y0
    span = max(wx, wy) + 1.0
    base = 0.5 * np.sqrt((wx + 1.0) * (wy + 1.0) / m)  # about four cells per point
    cell = min(max(dmax, base) if np.isfinite(dmax) else base, span)
    todo = np.flatnonzero(np.isfinite(queries).all(axis=1))  # a non-finite query: no match
    while len(todo):
        d, j, sure = _cells(px, py, x0, y0, wx, wy, cell, queries[todo], dmax,
                            todo if others else None)
        # every point within dmax was a candidate, or the nearest one is no
        # further than the cells' side from a query in the middle of its 3 x 3
        final = cell >= min(dmax, span)
        done = final | (sure & (d <= cell))
        dist[todo[done]], idx[todo[done]] = d[done], j[done]
        todo = todo[~done]
        cell = min(4.0 * cell, span)
    return dist, idx


def _cells(px, py, x0, y0, wx, wy, cell, queries, dmax, self_index):
    """One pass of :func:`nearest` with cells of side ``cell``.

    Returns (dist, idx, sure) per query; ``sure``: the query lies in its
    home cell (not outside the points' cells, where it is put at the edge).
    """
    m, n = len(px), len(queries)
    dist = np.full(n, np.inf)
    idx = np.full(n, m, dtype=np.int64)
    qx, qy = np.ascontiguousarray(queries[:, 0]), np.ascontiguousarray(queries[:, 1])
    # points in cells 2 .. g + 1 of a table with two cells of margin: a
    # query is put at most one cell outside the points' cells, its
    # neighbours then stay in the table
    gx, gy = int(wx // cell) + 1, int(wy // cell) + 1
    width = gx + 4
    key = (np.floor((py - y0) / cell).astype(np.int64) + 2) * width
    key += np.floor((px - x0) / cell).astype(np.int64) + 2
    order = np.argsort(key)  # within a cell any order: ties are settled by index below
    count = np.bincount(key, minlength=width * (gy + 4))
    start = np.cumsum(count) - count
    fx, fy = np.floor((qx - x0) / cell) + 2, np.floor((qy - y0) / cell) + 2
    cx, cy = np.clip(fx, 1, gx + 2), np.clip(fy, 1, gy + 2)
    sure = (cx == fx) & (cy == fy)
    cx, cy = cx.astype(np.int64), cy.astype(np.int64)
    offsets = np.array([dy * width + dx for dy in (-1, 0, 1) for dx in (-1, 0, 1)])
    cells = ((cy * width + cx)[:, None] + offsets[None, :]).ravel()
    ct = count[cells]
    nz = np.flatnonzero(ct)  # (query, cell) pairs with points, query-major
    if len(nz) == 0:
        return dist, idx, sure
    c = ct[nz]
    if c.max() == 1:  # the usual case: at most one point per cell
        pj, qi = order[start[cells[nz]]], nz // 9
    else:
        total = int(c.sum())
        pj = order[np.repeat(start[cells[nz]] - (np.cumsum(c) - c), c) + np.arange(total)]
        qi = np.repeat(nz // 9, c)
    if self_index is not None:  # the nearest other point
        keep = pj != self_index[qi]
        pj, qi = pj[keep], qi[keep]
        if len(qi) == 0:
            return dist, idx, sure
    dx, dy = px[pj] - qx[qi], py[pj] - qy[qi]
    d = np.sqrt(dx * dx + dy * dy)
    d[~(d < dmax)] = np.inf
    seg = np.flatnonzero(np.r_[True, qi[1:] != qi[:-1]])  # each query's candidates
    best = np.minimum.reduceat(d, seg)
    tie = d == np.repeat(best, np.diff(np.r_[seg, len(d)]))
    pick = np.minimum.reduceat(np.where(tie, pj, m), seg)  # the first of equidistant points
    found = np.isfinite(best)
    dist[qi[seg[found]]] = best[found]
    idx[qi[seg[found]]] = pick[found]
    return dist, idx, sure


def knn(points, k):
    """The k nearest points of every point (itself included): (dist, idx), each (n, k).

    As ``scipy.spatial.cKDTree(points).query(points, k=k)``: sorted by
    distance (equal distances by index), the squared distance summed over
    the coordinates in order.  ``points``: (n,) or (n, d) finite values.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1:
        pts = pts[:, None]
    n = len(pts)
    k = int(min(k, n))
    if n == 0 or k == 0:
        return np.zeros((n, k)), np.zeros((n, k), dtype=np.int64)
    if n > BRUTE_MAX:
        from scipy.spatial import cKDTree
        dist, idx = cKDTree(pts).query(pts, k=k)
        return np.asarray(dist).reshape(n, k), np.asarray(idx).reshape(n, k)
    dist = np.empty((n, k))
    idx = np.empty((n, k), dtype=np.int64)
    step = max(1, CHUNK // n)
    for a in range(0, n, step):
        b = min(a + step, n)
        d2 = np.subtract(pts[a:b, 0, None], pts[None, :, 0])
        np.square(d2, out=d2)  # (0 + dx^2) + dy^2 ... is dx^2 + dy^2 exactly
        for j in range(1, pts.shape[1]):
            diff = np.subtract(pts[a:b, j, None], pts[None, :, j])
            np.square(diff, out=diff)
            d2 += diff
        part = np.argpartition(d2, k - 1, axis=1)[:, :k] if k < n else \
            np.broadcast_to(np.arange(n), (b - a, n))
        dk = np.take_along_axis(d2, part, axis=1)
        order = np.lexsort((part, dk), axis=1)
        idx[a:b] = np.take_along_axis(part, order, axis=1)
        dist[a:b] = np.sqrt(np.take_along_axis(dk, order, axis=1))
    return dist, idx
