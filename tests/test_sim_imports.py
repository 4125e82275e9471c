"""The simulator does not import the analysis.

Each module of ksb.sim, imported by itself in a fresh interpreter, may pull
in ksb.sim and the shared core only (errors, config, schema, FITS I/O and
its atomic outputs, flags, cache, provenance, progress, threads, the WCS,
memory housekeeping and limits): the simulations that test the analysis
must not share its code.
"""

import json
import pkgutil
import subprocess
import sys

import ksb.sim

CORE = {"ksb", "ksb.errors", "ksb.config", "ksb.schema", "ksb.fits", "ksb.flags", "ksb.cache",
        "ksb.provenance", "ksb.progress", "ksb.threads", "ksb.wcs", "ksb.memory",
        "ksb._version", "ksb.outputs"}
MODULES = ["ksb.sim"] + sorted(f"ksb.sim.{m.name}" for m in pkgutil.iter_modules(ksb.sim.__path__))
PROBE = ("import json, sys; import {0}; "
         "print(json.dumps(sorted(m for m in sys.modules if m.startswith('ksb'))))")


def test_sim_modules_import_only_sim_and_the_core():
    assert len(MODULES) > 10   # the listing found the modules
    procs = {name: subprocess.Popen([sys.executable, "-c", PROBE.format(name)],
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for name in MODULES}
    outside = {}
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, f"import {name} failed: {err}"
        loaded = json.loads(out)
        assert name in loaded
        bad = [m for m in loaded if m not in CORE and not (m == "ksb.sim"
                                                            or m.startswith("ksb.sim."))]
        if bad:
            outside[name] = bad
    assert not outside, f"ksb.sim imports the analysis: {outside}"
