"""ksb.selection: the paper's object cuts, one planted failure each."""

import numpy as np

from ksb import flags as F
from ksb import schema
from ksb.selection import SelectionConfig, border_distance, nearest_neighbour, positions, select

SHAPE = (200, 300)  # (ny, nx)


def _table():
    """A grid of 12 good, isolated objects (rg = 2 px)."""
    t = schema.empty("shapes", 12)
    xs, ys = np.meshgrid(np.linspace(40, 260, 4), np.linspace(40, 160, 3))
    t["x"], t["y"] = xs.ravel(), ys.ravel()
    t["xin"], t["yin"] = t["x"], t["y"]
    t["rg"] = 2.0
    for name in ("e1", "e2", "psm12", "psm21", "psh12", "psh21"):
        t[name] = 0.0
    t["psm11"] = t["psm22"] = 0.1
    t["psh11"] = t["psh22"] = 1.5
    t["flux"], t["snr"], t["a2"], t["b2"], t["dpos"] = 100.0, 20.0, 3.0, 2.0, 0.01
    t["flags"] = 0
    return t


def test_good_objects_pass():
    sel = select(_table(), SHAPE)
    assert sel.keep.all()
    assert (sel.reasons == 0).all()
    assert sum(sel.counts.values()) == 0


def test_each_cut_removes_its_planted_object():
    t = _table()
    t["x"][0] = 5.0                   # 4.5 px from the border < 3 rg
    t["b2"][1] = -0.1                 # negative eigenvalue of Q
    t["flux"][2] = -5.0               # negative flux
    t["dpos"][3] = 0.15               # centroid offset > 0.1 px
    t["x"][5], t["y"][5] = t["x"][4] + 5.0, t["y"][4]   # 4 and 5 are neighbours
    t["flags"][6] = F.MASKED          # a measurement flag
    t["e1"][7] = np.nan               # failed measurement
    t["flags"][8] = F.NEGEIG          # ksb-measure's own verdict counts too
    sel = select(t, SHAPE)
    assert sel.keep.tolist() == [False] * 9 + [True] * 3
    assert sel.counts == {"border": 1, "negeig": 2, "negflux": 1, "dpos": 1, "neighbour": 2,
                          "flags": 1, "nonfinite": 1}
    assert sel.reasons[0] & F.SEL_BORDER and sel.reasons[1] & F.NEGEIG
    assert sel.reasons[2] & F.NEGFLUX and sel.reasons[3] & F.SEL_DPOS
    assert sel.reasons[4] & F.SEL_NEIGHBOUR and sel.reasons[5] & F.SEL_NEIGHBOUR


def test_counts_are_sequential_and_reasons_complete():
    t = _table()
    t["x"][0] = 5.0
    t["dpos"][0] = 0.5                # fails two cuts
    sel = select(t, SHAPE)
    assert sel.counts["border"] == 1 and sel.counts["dpos"] == 0
    assert sel.reasons[0] == F.SEL_BORDER | F.SEL_DPOS


def test_cuts_can_be_switched_off():
    t = _table()
    t["x"][0] = 5.0
    t["dpos"][3] = 0.15
    t["x"][5], t["y"][5] = t["x"][4] + 5.0, t["y"][4]
    t["flags"][6] = F.SATURATED
    sel = select(t, SHAPE, SelectionConfig(border=None, max_dpos=None, neighbour=None,
                                           reject_flags=0))
    assert sel.keep.all()
    sel = select(t, SHAPE, SelectionConfig(neighbour=1.0))  # 5 px > 1 rg
    assert sel.keep[4] and sel.keep[5]


def test_snr_cut_is_optional():
    t = _table()
    t["snr"][2] = 1.0
    assert select(t, SHAPE).keep[2]
    sel = select(t, SHAPE, SelectionConfig(snr_min=2.0))
    assert not sel.keep[2] and sel.counts["snr"] == 1


def test_candidates_mask_keeps_all_rows_as_neighbours():
    t = _table()
    t["x"][5], t["y"][5] = t["x"][4] + 5.0, t["y"][4]
    mask = np.zeros(len(t), bool)
    mask[4] = True
    sel = select(t, SHAPE, mask=mask)
    assert sel.keep.tolist() == [False] * 4 + [False] + [False] * 7
    assert sel.counts["neighbour"] == 1


def test_border_distance_in_fits_coordinates():
    d = border_distance(np.array([1.0, 150.0, 300.0]), np.array([100.0, 1.0, 100.0]), SHAPE)
    np.testing.assert_allclose(d, [0.5, 0.5, 0.5])


def test_nearest_neighbour_and_positions():
    x = np.array([0.0, 3.0, 10.0, np.nan])
    y = np.array([0.0, 4.0, 0.0, 0.0])
    np.testing.assert_allclose(nearest_neighbour(x, y), [5.0, 5.0, np.hypot(7, 4), np.inf])
    # only the objects 'among' count as neighbours; every object is measured
    among = np.array([True, False, True, True])
    np.testing.assert_allclose(nearest_neighbour(x, y, among=among), [10.0, 5.0, 10.0, np.inf])
    np.testing.assert_allclose(nearest_neighbour(x, y, among=np.array([True, False, False, True])),
                               [np.inf, 5.0, 10.0, np.inf])
    t = _table()
    t["x"][0] = np.nan
    t["xin"][0] = 77.0
    assert positions(t)[0][0] == 77.0
