"""Provenance: every output says which tool made it, how, and from what.

IMCAT's habit: a catalogue carries its own history.  Each tool copies the
HISTORY of its primary input forward and appends its own step: tool and
version, date, the command line, the input files, and the full effective
configuration, one ``key = value`` per line, wrapped at 72 characters.
"""

import datetime
import platform
import shlex
import textwrap

from . import __version__
from .config import dump

WIDTH = 72


def wrap(text, width=WIDTH, indent="  "):
    """Split ``text`` into FITS HISTORY-sized lines (continuations indented)."""
    return textwrap.wrap(text, width=width, subsequent_indent=indent,
                         break_long_words=True, break_on_hyphens=False) or [""]


def history(tool, argv, inputs, config, previous=()):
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
        HISTORY of the primary input, copied forward.

    Returns
    -------
    list of str
    """
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    lines = list(previous)
    lines += wrap(f"{tool} {__version__} run {now} (python {platform.python_version()})")
    lines += wrap(f"{tool} argv: {shlex.join(argv)}")
    for role, name in inputs.items():
        lines += wrap(f"{tool} input {role}: {name}")
    for item in dump(config):
        lines += wrap(f"{tool} config: {item}")
    return lines


def cards(tool, argv, inputs, config, previous=()):
    """Header cards (key, value, comment) carrying the provenance."""
    out = [
        ("KSBTOOL", tool, "ksb tool that wrote this file"),
        ("KSBVERS", __version__, "ksb version"),
        ("DATE", datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S"),
         "UTC date the file was written"),
    ]
    out += [("HISTORY", line, "") for line in history(tool, argv, inputs, config, previous)]
    return out
