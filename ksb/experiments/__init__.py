"""The paper's experiments (Erben et al. 2001), as importable functions.

* :mod:`.gauss` (the science, no file I/O) and :mod:`.gauss_report` (its
  tables and figures): the Gaussian experiment of sect. 4 (``make gauss``);
* :mod:`.grid`: the layout of the SkyMaker grid of sect. 6 (``make grid``)
  and the true shear its catalogues carry;
* :mod:`.skytable`: table 4 and its figures from the grid
  (``make table``);
* :mod:`.report`: one field's input vs recovered shear (``make demo``).

Their command lines are in :mod:`ksb.cli` (``gauss``, ``skytable``,
``report``); the ``bin/`` scripts and ``make`` targets are thin drivers
over them.  The paper's numbers they compare with are in :mod:`ksb.paper`.
"""
