"""Hostile input, class 3 of issue 12: non-finite and out-of-range values in options
and YAML.

Every numeric option is finite and inside its documented range, checked in
one place, the option declarations (:func:`ksb.config.param` and the
tools' :class:`ksb.config.Option`): a declaration without both bounds fails
here.  The rows: hand-written cases first (lists with a NaN inside, YAML
``.nan``, overflowing integers, cross-field rules), then the sweep over
every numeric option of every tool -- NaN, -inf, above its maximum, below
its minimum on the command line, and ``.inf`` in a YAML file -- each row
naming the option and the value it tries.
"""

import math
import os

import pytest

from ksb.testing.hostile import COMMANDS, Case, play

#: each tool's shortest valid command (files of the hostile fixture)
BASE = COMMANDS
SECTION = {"skytable": None}  # skytable reads flat keys only


def tool_options(tool):
    import importlib
    return importlib.import_module(f"ksb.cli.{tool}").TOOL.options


def numeric(tool):
    return [o for o in tool_options(tool)
            if o.type in (int, float) or (o.type is tuple and o.item in (int, float))]


def yaml_file(name, text):
    def setup(d):
        with open(os.path.join(d, name), "w") as fh:
            fh.write(text)
    return setup


def C(id, what, tool, extra, source, problem, **kw):
    return Case(id, what, tool, BASE[tool] + list(extra), source, problem, **kw)


CL = "command line"
NOTFINITE = "is not a (finite number|valid int)"
CASES = [
    # lists with one bad item
    C("list-scales-1-nan-3", "--scales 1,nan,3: the NaN in the middle of a list", "psffit",
      ["--scales", "1,nan,3"], CL, "scales: nan is not a finite number"),
    C("list-scales-inf", "--scales 1,2,inf", "psffit", ["--scales", "1,2,inf"], CL,
      "scales: inf is not a finite number"),
    C("list-scales-negative", "--scales 1,-2: below the minimum", "psffit",
      ["--scales", "1,-2"], CL, "scales: -2 is below the minimum"),
    C("list-scales-huge", "--scales 1e9: a filter scale beyond any image", "psffit",
      ["--scales", "1e9"], CL, "scales: 1e\\+09 is above the maximum"),
    C("list-scales-text", "--scales 1,two", "psffit", ["--scales", "1,two"], CL,
      "'two' is not a valid float"),
    C("list-scales-duplicate", "--scales 2,2: distinct scales", "psffit",
      ["--scales", "2,2"], "--scales", "distinct"),
    C("list-defocus-nan", "--psf-defocus 0,nan,0", "skymaker", ["--psf-defocus", "0,nan,0"],
      CL, "psf.defocus: nan is not a finite number"),
    C("list-defocus-two-values", "--psf-defocus 0.1,0.2: 1 or 3 values", "skymaker",
      ["--psf-defocus", "0.1,0.2"], CL, "needs 1 or 3 values"),
    C("list-mag-limits-inf", "--mag-limits 16,inf", "stuff", ["--mag-limits", "16,inf"], CL,
      "mag_limits: inf is not a finite number"),
    C("list-mag-limits-decreasing", "--mag-limits 28,16: bright first", "stuff",
      ["--mag-limits", "28,16"], "--mag-limits", "increasing"),
    C("list-bt-nan", "--bt with a NaN entry", "stuff", ["--bt", "1,0.5,nan,0.1,0.0,0.0"], CL,
      "bt: nan is not a finite number"),
    C("list-hubble-t-short", "--hubble-t of 2 types and 6 per-type values", "stuff",
      ["--hubble-t", "1,2"], None, "entries for 2 galaxy types"),
    # YAML
    C("yaml-nan", "nu_min: .nan in a YAML file", "findpeaks", ["-c", "nan.yaml"], "nan.yaml",
      "nu_min: nan is not a finite number"),
    C("yaml-inf", "nu_min: .inf in a YAML file", "findpeaks", ["-c", "inf.yaml"], "inf.yaml",
      "nu_min: inf is not a finite number"),
    C("yaml-huge", "nu_min: 1e300 in a YAML file", "findpeaks", ["-c", "huge.yaml"],
      "huge.yaml", "nu_min: 1e\\+300 is above the maximum"),
    C("yaml-list-nan", "scales: [1, .nan, 3] in a psffit section", "psffit",
      ["-c", "list_nan.yaml"], "list_nan.yaml", "scales: nan is not a finite number"),
    C("yaml-section-nan", "measure: {box_factor: .nan}", "measure",
      ["-c", "section_nan.yaml"], "section_nan.yaml", "box_factor: nan is not a finite"),
    C("yaml-nested-inf", "skymaker: {psf: {seeing: .inf}}: a nested mapping", "skymaker",
      ["-c", "nested_inf.yaml"], "nested_inf.yaml", "psf.seeing: inf is not a finite"),
    C("yaml-text-for-number", "nu_min: four", "findpeaks", ["-c", "string_number.yaml"],
      "string_number.yaml", "'four' is not a valid float"),
    C("yaml-bool-for-number", "nu_min: true (a YAML bool is not a number)", "findpeaks",
      ["-c", "bool_number.yaml"], "bool_number.yaml", "True is not a valid float"),
    C("yaml-not-a-mapping", "a YAML list as config", "findpeaks", ["-c", "not_mapping.yaml"],
      "not_mapping.yaml", "must be a YAML mapping"),
    C("yaml-syntax", "a YAML syntax error", "findpeaks", ["-c", "bad_yaml.yaml"],
      "bad_yaml.yaml", "not valid YAML"),
    C("yaml-unknown-key", "an unknown option in YAML", "findpeaks", ["-c", "unknown.yaml"],
      "unknown.yaml", "unknown option 'no_such_option'"),
    C("yaml-nan-cli-wins", "a NaN in YAML is refused even when the command line gives "
      "the option too (the file must be valid)", "findpeaks", ["-c", "nan.yaml",
                                                               "--nu-min", "5"],
      "nan.yaml", "nu_min: nan is not a finite number"),
    # integers
    C("int-overflow", "--nx 10**30: an integer beyond any image", "stuff",
      ["--nx", str(10**30)], CL, "nx: 1e\\+30 is above the maximum"),
    C("int-exponent", "--nx 1e30: not an integer for click", "stuff", ["--nx", "1e30"], None,
      "Invalid value for '--nx': '1e30' is not a valid integer"),
    C("int-not-integer", "--nx 2.5", "skymaker", ["--nx", "2.5"], None,
      "Invalid value for '--nx': '2.5' is not a valid integer"),
    C("int-yaml-float", "nx: 2.5 in YAML: not an integer", "skymaker", ["-c", "opt.yaml"],
      "opt.yaml", "nx: 2.5 is not a valid int", setup=yaml_file("opt.yaml", "nx: 2.5\n")),
    C("int-yaml-1e400", "ny: 1e400 in YAML: a float overflow", "skymaker", ["-c", "opt.yaml"],
      "opt.yaml", "ny: ('1e400'|inf) is not a valid (int|float)",
      setup=yaml_file("opt.yaml", "ny: 1e400\n")),
    C("seed-negative", "--seed -1", "stuff", ["--seed", "-1"], CL, "seed: -1 is below"),
    C("seed-huge", "--seed 10**30: beyond a FITS integer", "stuff", ["--seed", str(10**30)],
      CL, "seed: 1e\\+30 is above the maximum"),
    C("threads-zero", "--threads 0", "findpeaks", ["--threads", "0"], None,
      "Invalid value for '--threads'"),
    C("threads-huge", "--threads 100000: not a thread per CPU of a galaxy", "findpeaks",
      ["--threads", "100000"], None, "Invalid value for '--threads'"),
    C("max-memory-nan", "--max-memory nan", "findpeaks", ["--max-memory", "nan"],
      "--max-memory", "not a positive number"),
    C("max-memory-zero", "--max-memory 0", "measure", ["--max-memory", "0"], "--max-memory",
      "not a positive number"),
    C("max-memory-negative", "--max-memory -1", "shear", ["--max-memory", "-1"],
      "--max-memory", "not a positive number"),
    C("max-memory-inf", "--max-memory inf", "psffit", ["--max-memory", "inf"],
      "--max-memory", "not a positive number"),
    # the values the issue names
    C("pixscale-nan-skymaker", "--pixscale nan blames the option, not the catalogue",
      "skymaker", ["--pixscale", "nan"], CL, "pixscale: nan is not a finite number"),
    C("pixscale-zero-stuff", "--pixscale 0", "stuff", ["--pixscale", "0"], CL,
      "pixscale: 0 is below the minimum"),
    C("pixscale-huge-stuff", "--pixscale 1e300: overflowed the field area", "stuff",
      ["--pixscale", "1e300"], CL, "pixscale: 1e\\+300 is above the maximum"),
    C("seeing-negative", "--psf-seeing -1", "skymaker", ["--psf-seeing", "-1"], CL,
      "psf.seeing: -1 is below the minimum"),
    C("seeing-inf", "--psf-seeing inf", "skymaker", ["--psf-seeing", "inf"], CL,
      "psf.seeing: inf is not a finite"),
    C("shear-nan", "--g1 nan", "stuff", ["--g1", "nan"], CL, "g1: nan is not a finite"),
    C("shear-too-large", "--g1 0.8 --g2 0.7: |g| >= 1", "stuff", ["--g1", "0.8", "--g2", "0.7"],
      "g1, g2", "must be below 1"),
    C("rotate-nan", "--rotate nan", "stuff", ["--rotate", "nan"], CL, "rotate: nan"),
    C("rotate-huge", "--rotate 1e300: sin and cos of it are noise", "stuff",
      ["--rotate", "1e300"], CL, "rotate: 1e\\+300 is above the maximum"),
    C("wcs-rotation-inf", "--wcs-rotation inf", "skymaker", ["--wcs-rotation", "inf"], CL,
      "wcs.rotation: inf"),
    C("rf-min-nan", "--rf-min nan: a filter radius", "findpeaks", ["--rf-min", "nan"], CL,
      "rf_min: nan"),
    C("rf-max-below-rf-min", "--rf-min 5 --rf-max 2", "findpeaks",
      ["--rf-min", "5", "--rf-max", "2"], "--rf-max", "must exceed rf_min"),
    C("rg-nan", "--rg nan: a weight radius", "measure", ["--rg", "nan"], CL, "rg: nan"),
    C("rg-huge", "--rg 1e6: a weight radius beyond any image", "measure", ["--rg", "1e6"], CL,
      "rg: 1e\\+06 is above the maximum"),
    C("sky-width-huge", "--sky-width 1e9: an annulus of 1e18 pixels", "measure",
      ["--sky-width", "1e9"], CL, "sky_width: 1e\\+09 is above"),
    C("sky-mag-overflow", "--sky-mag -100: lam value too large before", "skymaker",
      ["--sky-mag", "-100"], CL, "sky_mag: -100 is below the minimum"),
    C("sky-too-bright", "--sky-mag -5 --magzp 100: a sky beyond the photon noise draws",
      "skymaker", ["--sky-mag", "-5", "--magzp", "100"], "--sky-mag",
      "above the 1e\\+17 e- whose photon noise"),
    C("stars-too-bright", "--stars-bright -10 --magzp 60: a star beyond the photon noise "
      "draws", "skymaker", ["--stars-bright", "-10", "--magzp", "60"], "--stars-bright",
      "above the 1e\\+17 e-"),
    C("stars-faint-before-bright", "--stars-bright 25 --stars-faint 20", "skymaker",
      ["--stars-bright", "25", "--stars-faint", "20"], "--stars-faint", "must be fainter"),
    C("magzp-huge", "--magzp 1e300: overflowed before", "skymaker", ["--magzp", "1e300"], CL,
      "magzp: 1e\\+300 is above"),
    C("nboot-huge", "--nboot 10**9: 15 GB of bootstrap means before", "shear",
      ["--nboot", str(10**9)], CL, "nboot: 1e\\+09 is above"),
    C("knn-huge", "--knn 10**8", "shear", ["--knn", str(10**8)], CL, "knn: 1e\\+08 is above"),
    C("pg-min-huge", "--pg-min 1e300: every galaxy cut, NaN means before", "shear",
      ["--pg-min", "1e300"], CL, "pg_min: 1e\\+300 is above"),
    C("rh-min-above-rh-max", "--rh-min 5 --rh-max 1", "psffit",
      ["--rh-min", "5", "--rh-max", "1"], "--rh-min", "must be below rh_max"),
    C("clip-iter-huge", "--clip-iter 10**8", "psffit", ["--clip-iter", str(10**8)], CL,
      "clip_iter: 1e\\+08 is above"),
    C("order-7", "--order 7: above the maximum 6", "psffit", ["--order", "7"], CL,
      "order: 7 is above the maximum 6"),
    C("flag-bits-zero", "--flag-bits 0", "measure", ["--flag-bits", "0"], CL,
      "flag_bits: 0 is below"),
    C("reject-flags-huge", "--reject-flags 10**12: beyond the 32 flag bits", "shear",
      ["--reject-flags", str(10**12)], CL, "reject_flags: 1e\\+12 is above"),
    C("skytable-nboot-huge", "skytable --nboot 10**9", "skytable", ["--nboot", str(10**9)],
      CL, "nboot: 1e\\+09 is above"),
    C("optics-size-huge", "--psf-optics-size 200000: 7.5 TiB before", "skymaker",
      ["--psf-optics-size", "200000"], CL, "psf.optics_size: 200000 is above"),
    C("aureole-radius-huge", "--aureole-radius 10**8: 40 TiB before", "skymaker",
      ["--aureole-radius", str(10**8)], CL, "aureole.radius: 1e\\+08 is above"),
    C("stars-density-huge", "--stars-density 1e300: lam value too large before",
      "skymaker", ["--stars-density", "1e300"], CL, "stars.density: 1e\\+300 is above"),
    C("jitter-huge", "--psf-jitter 1e300", "skymaker", ["--psf-jitter", "1e300"], CL,
      "psf.jitter: 1e\\+300 is above"),
    C("gain-huge", "--gain 1e300", "skymaker", ["--gain", "1e300"], CL, "gain: 1e\\+300"),
    C("no-universe", "--omega-m 10 --omega-l 10: H(z)^2 < 0 before zmax (arange crashed)",
      "stuff", ["--omega-m", "10", "--omega-l", "10"], "--omega-l", "give no universe"),
    C("obstruction-larger", "--psf-m2 100 with m1 3.5: no light (lam value too large)",
      "skymaker", ["--psf-m2", "100"], "--psf-m2", "must be smaller than the primary"),
    C("obstruction-equal", "--psf-m2 3.5 = m1", "skymaker", ["--psf-m2", "3.5"], "--psf-m2",
      "must be smaller"),
    C("arms-cover-pupil", "100 spider arms of 10 m", "skymaker",
      ["--psf-arms", "100", "--psf-arm-width", "10000"], "--psf-arm-width",
      "cover the whole pupil"),
    C("filters-larger-than-image", "--rf-min 9000 --rf-max 10000 on a 384^2 image: no "
      "level can be filtered (a crash before)", "findpeaks",
      ["--rf-min", "9000", "--rf-max", "10000"], "image.fits",
      "every filter radius .* is too large for a 384 x 384 image"),
]


def _above(o):
    bound = o.le if o.le is not None else o.lt
    value = bound + max(1.0, abs(bound)) if o.le is not None else bound
    return int(value) if (o.type is int or o.item is int) and o.type is not float else value


def _below(o):
    bound = o.ge if o.ge is not None else o.gt
    value = bound - max(1.0, abs(bound)) if o.ge is not None else bound
    return int(value) if (o.type is int or o.item is int) and o.type is not float else value


def _text(v):
    return repr(v) if isinstance(v, float) else str(v)


def _many(o, value):
    """``value`` as the option's command-line text (as many items as a list needs)."""
    k = 1
    if o.type is tuple and o.length is not None:
        k = o.length if isinstance(o.length, int) else min(o.length)
    return ",".join([value] * k)


SWEEP = []
for tool in BASE:
    section = SECTION.get(tool, tool)
    for o in numeric(tool):
        f = o.flag
        n = o.name
        if (o.le is None and o.lt is None) or (o.ge is None and o.gt is None):
            continue  # test_every_numeric_option_declares_its_range fails for it
        # click parses an integer option itself and names the flag
        bad_src, bad = (None, f"Invalid value for '{f}': '(nan|-inf)' is not a valid integer"
                        ) if o.type is int else (CL, f"{n}: (nan|-inf) is not a finite number")
        yaml = f"{n}: [{_many(o, '.inf')}]" if o.type is tuple else f"{n}: .inf"
        yaml = f"{section}:\n  {yaml}\n" if section else yaml + "\n"
        SWEEP += [
            C(f"sweep-{tool}-{f[2:]}-nan", f"{f} nan: not finite", tool,
              [f, _many(o, "nan")], bad_src, bad),
            C(f"sweep-{tool}-{f[2:]}-minus-inf", f"{f} -inf: not finite", tool,
              [f, _many(o, "-inf")], bad_src, bad),
            C(f"sweep-{tool}-{f[2:]}-above", f"{f} {_above(o)}: above its maximum", tool,
              [f, _many(o, _text(_above(o)))], CL,
              f"{n}: .* (is above the maximum|must be below)"),
            C(f"sweep-{tool}-{f[2:]}-below", f"{f} {_below(o)}: below its minimum", tool,
              [f, _many(o, _text(_below(o)))], CL,
              f"{n}: .* (is below the minimum|must be above)"),
            C(f"sweep-{tool}-{f[2:]}-yaml-inf", f"{n}: .inf in YAML: not finite", tool,
              ["-c", "opt.yaml"], "opt.yaml", f"{n}: inf {NOTFINITE}",
              setup=yaml_file("opt.yaml", yaml)),
        ]


@pytest.fixture(scope="module")
def links(hostile_fixture, tmp_path_factory):
    """A directory of links to the fixture's files: the values cases read, never write."""
    d = tmp_path_factory.mktemp("values")
    for name in os.listdir(hostile_fixture):
        os.symlink(os.path.join(hostile_fixture, name), d / name)
    return str(d)


@pytest.fixture
def in_links(links, monkeypatch):
    monkeypatch.chdir(links)
    yield links
    if os.path.exists(os.path.join(links, "opt.yaml")):
        os.remove(os.path.join(links, "opt.yaml"))


@pytest.mark.parametrize("case", CASES + SWEEP, ids=[c.id for c in CASES + SWEEP])
def test_hostile_values(case, in_links):
    play(case, in_links)


def _every_tool():
    """Every console tool of ksb.cli (a module with a Tool named TOOL)."""
    import importlib
    import pkgutil

    import ksb.cli
    from ksb.cli.common import Tool
    names = [m.name for m in pkgutil.iter_modules(ksb.cli.__path__)]
    return [n for n in names
            if isinstance(getattr(importlib.import_module(f"ksb.cli.{n}"), "TOOL", None), Tool)]


TOOLS_OPTIONS = [(tool, o) for tool in _every_tool() for o in numeric(tool)]


@pytest.mark.parametrize("tool,option", TOOLS_OPTIONS,
                         ids=[f"bounded-{t}-{o.flag[2:]}" for t, o in TOOLS_OPTIONS])
def test_every_numeric_option_declares_its_range(tool, option):
    """bounded-TOOL-OPTION: the option's declaration has a lower and an upper bound
    (one place for the range: the declaration), and its default lies inside."""
    assert option.ge is not None or option.gt is not None, f"{option.name}: no minimum"
    assert option.le is not None or option.lt is not None, f"{option.name}: no maximum"
    default = option.default if isinstance(option.default, tuple) else (option.default,)
    for v in default:
        if v is not None:
            assert math.isfinite(v)
            option.check(option.default)
