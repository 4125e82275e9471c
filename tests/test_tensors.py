"""ksb.tensors: the 2x2 algebra and the table <-> (N, 2, 2) packing."""

import numpy as np

from ksb import schema, tensors


def _batch(seed=8, n=50):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(n, 2, 2)), rng.normal(size=(n, 2))


def test_columns_follow_the_schema():
    """The names are the schema's, row index first (psm12 is P^sm_12)."""
    assert tensors.columns("psm") == ("psm11", "psm12", "psm21", "psm22")
    for table, prefix in (("shapes", "psm"), ("shapes", "psh"), ("stars", "psm"),
                          ("shear", "pg")):
        names = schema.empty(table, 0).dtype.names
        assert set(tensors.columns(prefix)) <= set(names)


def test_packing_round_trip_keeps_every_element_in_place():
    a, _ = _batch()
    t = schema.empty("shapes", len(a))
    assert tensors.to_columns(a, "psh", t) is t
    np.testing.assert_array_equal(t["psh12"], a[:, 0, 1])
    np.testing.assert_array_equal(t["psh21"], a[:, 1, 0])
    np.testing.assert_array_equal(tensors.from_columns(t, "psh"), a)
    cols = tensors.to_columns(a, "pg")
    assert list(cols) == list(tensors.columns("pg"))
    np.testing.assert_array_equal(tensors.from_columns(cols, "pg"), a)
    # one row of a table gives one matrix
    np.testing.assert_array_equal(tensors.from_columns(t[3], "psh"), a[3])


def test_algebra_matches_numpy():
    a, b = _batch()
    c, _ = _batch(seed=9)
    np.testing.assert_allclose(tensors.solve(a, b), np.linalg.solve(a, b[..., None])[..., 0],
                               rtol=1e-10)
    np.testing.assert_allclose(tensors.det(a), np.linalg.det(a), rtol=1e-12)
    np.testing.assert_allclose(tensors.trace(a), np.trace(a, axis1=1, axis2=2), rtol=1e-15)
    np.testing.assert_allclose(tensors.matvec(a, b), (a @ b[..., None])[..., 0], rtol=1e-13)
    np.testing.assert_allclose(tensors.matmul(a, c), a @ c, rtol=1e-13)


def test_singular_systems_give_nan():
    a = np.zeros((2, 2, 2))
    a[1] = [[1.0, 2.0], [np.inf, 1.0]]
    assert np.isnan(tensors.solve(a, np.ones((2, 2)))).all()
