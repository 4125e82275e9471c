"""Options: one table per tool drives defaults, validation, YAML and --help.

Each tool declares a tuple of :class:`Option`.  From it :mod:`ksb.cli.common`
builds the click options (``--box-factor``), :func:`load` validates a YAML
file against it, and :func:`resolve` merges the three sources with the
precedence *command line > config file > default*.

A config file is a YAML mapping.  Keys are option names of the tool, or the
name of a tool section (``measure:``, ``findpeaks:``, ...) holding such keys,
so one file can configure the whole chain.  Nested mappings inside a
section are flattened with dots (``psf: {defocus: 0.3}`` is the option
``psf.defocus``, flag ``--psf-defocus``).  Unknown keys are an error.
"""

import os
from dataclasses import dataclass, field

import yaml

from .errors import ConfigError

#: Section names a shared config file may hold, one per tool.
SECTIONS = ("stuff", "skymaker", "findpeaks", "measure", "psffit", "shear")


@dataclass(frozen=True)
class Option:
    """One configurable parameter of a tool.

    Parameters
    ----------
    name : str
        Python / YAML name (``box_factor``); the flag is ``--box-factor``.
    type : type
        ``float``, ``int``, ``str``, ``bool`` or ``list`` (a list of floats).
    default : object
        Default value; ``None`` means "not set" (e.g. estimated from data).
    unit : str
        Unit shown in --help ("pix", "rg", "ADU", "" ...).
    help : str
        One or two sentences for --help; say the convention.
    choices : tuple, optional
        Allowed values for a ``str`` option.
    vmin, vmax : float, optional
        Inclusive bounds checked on every value.
    """

    name: str
    type: type
    default: object
    unit: str
    help: str
    choices: tuple = field(default=())
    vmin: float = None
    vmax: float = None

    @property
    def flag(self):
        return "--" + self.name.replace("_", "-").replace(".", "-")

    def convert(self, value, source):
        """Check and convert one value; ``source`` names where it came from."""
        if value is None:
            return None
        where = f"{source}: {self.name}"
        try:
            if self.type is bool:
                if isinstance(value, str):
                    low = value.lower()
                    if low not in ("true", "false", "yes", "no", "1", "0"):
                        raise ValueError(value)
                    value = low in ("true", "yes", "1")
                elif not isinstance(value, (bool, int)):
                    raise ValueError(value)
                value = bool(value)
            elif self.type is list:
                if isinstance(value, str):
                    value = [v for v in value.replace(",", " ").split() if v]
                if not isinstance(value, (list, tuple)):
                    value = [value]
                value = [float(v) for v in value]
            elif self.type is int:
                if isinstance(value, float) and not value.is_integer():
                    raise ValueError(value)
                if isinstance(value, bool):
                    raise ValueError(value)
                value = int(value)
            elif self.type is float:
                if isinstance(value, bool):
                    raise ValueError(value)
                value = float(value)
            else:
                value = self.type(value)
        except (TypeError, ValueError):
            raise ConfigError(
                f"{value!r} is not a valid {self.type.__name__}", where
            ) from None
        if self.choices and value not in self.choices:
            raise ConfigError(f"{value!r} is not one of {', '.join(map(str, self.choices))}",
                              where)
        vals = value if isinstance(value, list) else [value]
        for v in vals:
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                if self.vmin is not None and v < self.vmin:
                    raise ConfigError(f"{v} is below the minimum {self.vmin}", where)
                if self.vmax is not None and v > self.vmax:
                    raise ConfigError(f"{v} is above the maximum {self.vmax}", where)
        return value


def _flatten(mapping, prefix=""):
    out = {}
    for key, value in mapping.items():
        key = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, key + "."))
        else:
            out[key] = value
    return out


def load(path, options, section):
    """Read a YAML config file and validate it for one tool.

    Parameters
    ----------
    path : str
        The YAML file.
    options : sequence of Option
        The tool's option table.
    section : str
        The tool's section name (``"measure"`` for ksb-measure).

    Returns
    -------
    dict
        Option name -> converted value, only for keys present in the file.

    Raises
    ------
    ConfigError
        Missing or unreadable file, not a mapping, unknown key, bad value.
    """
    if not os.path.isfile(path):
        raise ConfigError("no such config file", path)
    try:
        with open(path) as fh:
            data = yaml.safe_load(fh)
    except (OSError, yaml.YAMLError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"not valid YAML ({first})", path) from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError("a config file must be a YAML mapping of option: value", path)
    known = {o.name: o for o in options}
    flat = {}
    for key, value in data.items():
        key = str(key)
        if key in SECTIONS:
            if key != section:
                continue  # another tool's section
            if value is None:
                continue
            if not isinstance(value, dict):
                raise ConfigError(f"section {key!r} must be a mapping", path)
            flat.update(_flatten(value))
        elif isinstance(value, dict) and not any(n.startswith(key + ".") for n in known):
            raise ConfigError(f"unknown section {key!r} (known: {', '.join(SECTIONS)})", path)
        elif isinstance(value, dict):
            flat.update(_flatten(value, key + "."))
        else:
            flat[key] = value
    out = {}
    for key, value in flat.items():
        if key not in known:
            raise ConfigError(f"unknown option {key!r} for ksb-{section}", path)
        out[key] = known[key].convert(value, path)
    return out


def resolve(options, from_file, from_cli):
    """Merge defaults, config file and command line (highest wins).

    Returns a plain dict holding every option of the table.
    """
    out = {o.name: o.default for o in options}
    out.update(from_file)
    out.update({k: v for k, v in from_cli.items() if v is not None})
    return out


def dump(values):
    """``key = value`` strings in option order, for provenance."""
    return [f"{k} = {v!r}" if isinstance(v, str) else f"{k} = {v}" for k, v in values.items()]
