"""Start-up: importing a tool's CLI module loads no heavy library.

Every tool runs once per field and step (four analysis tools x 560 fields per
paper grid), so what a tool imports before its first line of work is paid
thousands of times: scipy, astropy, matplotlib and GalSim are imported where
they are used, inside the functions that need them.
"""

import subprocess
import sys

import pytest

HEAVY = ("scipy", "astropy", "matplotlib", "galsim")
CLIS = ("stuff", "skymaker", "findpeaks", "measure", "psffit", "shear", "skytable", "report",
        "gauss", "slurmgrid")

PROBE = (
    "import sys, ksb.cli.{m} as c\n"
    "heavy = sorted({{n for n in sys.modules if n.split('.')[0] in {heavy!r}}})\n"
    "print(' '.join(heavy))\n"
)


@pytest.mark.parametrize("module", CLIS)
def test_cli_import_loads_no_heavy_module(module):
    out = subprocess.run([sys.executable, "-c", PROBE.format(m=module, heavy=HEAVY)],
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [], f"ksb.cli.{module} imports {out[:5]} at start-up"


def test_help_runs_without_heavy_modules():
    probe = ("import sys\nfrom ksb.cli import measure\nrc = measure.main(['--help'])\n"
             f"print(rc, sorted({{n.split('.')[0] for n in sys.modules}} & set({HEAVY!r})))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True).stdout.strip().splitlines()[-1]
    assert out == "0 []"
