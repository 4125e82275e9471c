"""Provenance: every output says which tool made it, how, and from what.

IMCAT's habit: a catalogue carries its own history.  Each tool copies the
HISTORY of *every* input forward (:func:`merge`: catalogue -> image ->
peaks -> shapes -> PSF model -> shear, each step's block once, in the
order the steps ran) and appends its own step: tool and version, date,
the command line, the input files, and the full effective configuration,
one ``key = value`` per line, wrapped at 72 characters.

The version (:func:`version`) is ``git describe --tags --always --dirty``
of the source tree when ksb runs from a git checkout (an editable
install: the commit that really ran), else the installed package's
version, which setuptools-scm derived from ``git describe`` when the
sdist or wheel was built.
"""

import datetime
import functools
import os
import platform
import re
import shlex
import subprocess

from . import __version__
from .config import dump

#: the first HISTORY line of a step: "TOOL VERSION run DATE (python X)"
RUN_LINE = re.compile(r"^\S+ \S+(?: \(git \S+\))? run \d{4}-\d\d-\d\dT")

WIDTH = 72


def wrap(text, width=WIDTH, indent="  "):
    """Split ``text`` into FITS HISTORY-sized lines, losslessly.

    Lines break before a space where possible (else mid-word); continuation
    lines start with ``indent``, so ``"".join`` of the lines with each
    ``"\n" + indent`` removed gives back ``text`` exactly.
    """
    lines = []
    room = width
    while len(text) > room:
        cut = text.rfind(" ", room // 2, room)
        cut = room if cut <= 0 else cut
        lines.append(text[:cut])
        text = text[cut:]
        room = width - len(indent)
    lines.append(text)
    return [lines[0]] + [indent + line for line in lines[1:]]


def unwrap(lines, indent="  "):
    """Join HISTORY lines written by :func:`wrap` back into records."""
    out = []
    for line in lines:
        if out and line.startswith(indent):
            out[-1] += line[len(indent):]
        else:
            out.append(line)
    return out


@functools.lru_cache(maxsize=1)
def version():
    """ksb's version for provenance (see the module docstring)."""
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    if not (os.path.exists(os.path.join(root, ".git"))
            and os.path.isfile(os.path.join(root, "pyproject.toml"))):
        return __version__
    try:
        out = subprocess.run(["git", "-C", root, "describe", "--tags", "--always", "--dirty"],
                             capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return __version__
    described = out.stdout.strip()
    return described if described else __version__


def blocks(lines):
    """Split HISTORY lines into blocks, one per step (a run line starts each);
    lines before the first run line (a camera's own history) are one block."""
    out = []
    for line in lines:
        if not out or RUN_LINE.match(line):
            out.append([])
        out[-1].append(line)
    return out


def merge(*histories):
    """The HISTORY of several inputs as one chain: every block once, in order.

    ``histories`` are lists of lines, or header dicts (their ``HISTORY``).
    An input made from another (shapes from peaks from an image) repeats
    its ancestors' blocks; they are kept once, where they first appear, so
    the chain reads catalogue, image, peaks, shapes, ...
    """
    out, seen = [], set()
    for hist in histories:
        if isinstance(hist, dict):
            hist = hist.get("HISTORY", [])
        for block in blocks(list(hist or ())):
            key = tuple(block)
            if key not in seen:
                seen.add(key)
                out.extend(block)
    return out


def _utc_now():
    return datetime.datetime.now(datetime.timezone.utc).replace(microsecond=0)


def history(tool, argv, inputs, config, previous=(), when=None):
    """HISTORY lines for this step, after the input's own history.

    Parameters
    ----------
    tool : str
        ``"ksb-measure"``.
    argv : list of str
        The command line, program name first.
    inputs : dict
        Role -> file name (``{"IMAGE": "field.fits"}``).
    config : dict
        The effective configuration (every option).
    previous : list of str
        HISTORY of the inputs (:func:`merge`), copied forward.
    when : datetime.datetime, optional
        Time of the run (UTC; default now).

    Returns
    -------
    list of str
    """
    now = (when or _utc_now()).strftime("%Y-%m-%dT%H:%M:%SZ")
    lines = list(previous)
    lines += wrap(f"{tool} {version()} run {now} (python {platform.python_version()})")
    lines += wrap(f"{tool} argv: {shlex.join(argv)}")
    for role, name in inputs.items():
        lines += wrap(f"{tool} input {role}: {name}")
    for item in dump(config):
        lines += wrap(f"{tool} config: {item}")
    return lines


def cards(tool, argv, inputs, config, previous=()):
    """Header cards (key, value, comment) carrying the provenance."""
    when = _utc_now()  # one time for DATE and the HISTORY record
    out = [
        ("KSBTOOL", tool, "ksb tool that wrote this file"),
        ("KSBVERS", version(), "ksb version (git describe of its source)"),
        ("DATE", when.strftime("%Y-%m-%dT%H:%M:%S"), "UTC date the file was written"),
    ]
    out += [("HISTORY", line, "")
            for line in history(tool, argv, inputs, config, previous, when)]
    return out


def config_from_history(lines, tool):
    """The effective configuration a tool recorded in a HISTORY chain.

    The inverse of :func:`history` for the ``TOOL config: key = value``
    lines: continuation lines (indented) are joined back, values parsed as
    Python literals (numbers, None, lists, quoted strings).  If the tool
    ran more than once in the chain, its last run wins.

    Parameters
    ----------
    lines : list of str
        HISTORY of a file.
    tool : str
        ``"ksb-measure"``.

    Returns
    -------
    dict
        Option name -> value; empty if the tool is not in the chain.
    """
    import ast

    joined = unwrap(lines)
    out = {}
    run_marker = f"{tool} "
    prefix = f"{tool} config: "
    for line in joined:
        if line.startswith(run_marker) and " run " in line and not line.startswith(prefix):
            out = {}  # a new run of the tool starts
        if line.startswith(prefix):
            key, _, value = line[len(prefix):].partition(" = ")
            try:
                out[key.strip()] = ast.literal_eval(value.strip())
            except (ValueError, SyntaxError):
                out[key.strip()] = value.strip()
    return out
