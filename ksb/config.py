"""Options, declared once: on the library's frozen config dataclasses.

Every configurable parameter is a field of a config dataclass of the module
that uses it (:class:`ksb.measure.MeasureConfig`, :class:`ksb.detect.FindConfig`,
...), declared with :func:`param`: default, unit, help, bounds, choices.
Everything else is derived from that one declaration:

* :meth:`Config.options` -- the :class:`Option` table of a dataclass, from
  which :mod:`ksb.cli.common` builds the click options and ``--help``, and
  the docs build their option tables;
* :func:`load` -- validation of a YAML file against a tool's options;
* :func:`resolve` -- the precedence *command line > config file > default*;
* :func:`from_values` -- the dataclass from a flat ``{name: value}`` mapping;
* ``Config.__post_init__`` -- every value checked against its declaration
  (type, finite, bounds, choices, length) whenever a config is made, from
  the command line or in Python; cross-field checks (``rf_max > rf_min``)
  are the dataclass's own ``check`` method.  Both raise :class:`ConfigError`.

Names: a field's option name is its attribute name (``box_factor``, flag
``--box-factor``), or the ``name`` given to :func:`param` (``lf.phistar``);
the fields of a nested config dataclass (:func:`nested`) get the nested
field's name as a dotted prefix (``psf.seeing``, flag ``--psf-seeing``),
or none when the nesting is ``flat``.

A config file is a YAML mapping.  Keys are option names of the tool, or the
name of a tool section (``measure:``, ``findpeaks:``, ...) holding such keys,
so one file can configure the whole chain.  Nested mappings inside a section
are flattened with dots (``psf: {defocus: 0.3}`` is the option
``psf.defocus``).  Unknown keys are an error.

This module is imported by every tool at start-up: it needs only the
standard library (YAML is imported when a file is read).
"""

import dataclasses
import math
import os
import stat
from dataclasses import dataclass, field

from .errors import ConfigError

#: Section names a shared config file may hold, one per tool.
SECTIONS = ("stuff", "skymaker", "findpeaks", "measure", "psffit", "metacal", "shear")

_PARAM = "ksb.param"
_NESTED = "ksb.nested"


@dataclass(frozen=True)
class Option:
    """One configurable parameter.

    Parameters
    ----------
    name : str
        Option name (``box_factor``, ``psf.seeing``); the flag is
        ``--box-factor``, ``--psf-seeing``.
    type : type
        ``float``, ``int``, ``str``, ``bool`` or ``tuple`` (a sequence of
        ``item``).
    default : object
        Default value; ``None`` means "not set" (e.g. estimated from data).
    unit : str
        Unit shown in --help ("pix", "rg", "ADU", "" ...).
    help : str
        One or two sentences for --help; say the convention.
    choices : tuple, optional
        Allowed values.
    ge, gt, le, lt : float, optional
        Bounds (>=, >, <=, <) checked on every value (each item of a tuple).
    item : type
        Item type of a ``tuple`` option (``float`` or ``str``).
    length : int or tuple of int, optional
        Allowed lengths of a ``tuple`` option.
    path : tuple of str
        Attribute path from the config dataclass to the field (set by
        :meth:`Config.options`; empty for options that are not fields).
    """

    name: str
    type: type
    default: object
    unit: str
    help: str
    choices: tuple = ()
    ge: float = None
    gt: float = None
    le: float = None
    lt: float = None
    item: type = float
    length: object = None
    path: tuple = ()

    @property
    def flag(self):
        return "--" + self.name.replace("_", "-").replace(".", "-")

    def convert(self, value, source):
        """Parse and check one value (a string from the command line, a YAML
        value, or a Python value); ``source`` names where it came from.

        Returns the value in the option's type (a tuple for ``tuple``
        options), or None for None.  Raises :class:`ConfigError`.
        """
        if value is None:
            return None
        where = f"{source}: {self.name}" if source else self.name
        if self.type is tuple:
            if isinstance(value, str):
                value = [v for v in value.replace(",", " ").split() if v]
            elif not isinstance(value, (list, tuple)):
                value = [value]
            value = tuple(_scalar(self.item, v, where) for v in value)
        else:
            value = _scalar(self.type, value, where)
        self.check(value, where)
        return value

    def check(self, value, where=None):
        """Raise :class:`ConfigError` unless ``value`` (already of the option's
        type) is finite, within the bounds and among the choices."""
        if value is None:
            return
        where = where or self.name
        if self.type is tuple and self.length is not None:
            allowed = (self.length,) if isinstance(self.length, int) else tuple(self.length)
            if len(value) not in allowed:
                want = " or ".join(str(n) for n in allowed)
                raise ConfigError(f"needs {want} value{'s' if allowed != (1,) else ''}, "
                                  f"not {len(value)}", where)
        for v in (value if self.type is tuple else (value,)):
            if self.choices and v not in self.choices:
                raise ConfigError(
                    f"{v!r} is not one of {', '.join(map(str, self.choices))}", where)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                continue
            if not math.isfinite(v):
                raise ConfigError(f"{v} is not a finite number", where)
            if self.ge is not None and v < self.ge:
                raise ConfigError(f"{v:g} is below the minimum {self.ge:g}", where)
            if self.gt is not None and v <= self.gt:
                raise ConfigError(f"{v:g} must be above {self.gt:g}", where)
            if self.le is not None and v > self.le:
                raise ConfigError(f"{v:g} is above the maximum {self.le:g}", where)
            if self.lt is not None and v >= self.lt:
                raise ConfigError(f"{v:g} must be below {self.lt:g}", where)

    def default_text(self):
        """The default as --help and the docs show it."""
        if self.default is None:
            return "none"
        if isinstance(self.default, tuple):
            return ",".join(f"{v:g}" if isinstance(v, float) else str(v)
                            for v in self.default)
        return str(self.default)


_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")


def _scalar(kind, value, where):
    """``value`` as a ``kind`` (float, int, str, bool), or ConfigError."""
    bad = ConfigError(f"{value!r} is not a valid {kind.__name__}", where)
    if kind is bool:
        if isinstance(value, str) and value.lower() in _TRUE + _FALSE:
            return value.lower() in _TRUE
        if isinstance(value, (bool, int)) and value in (0, 1):
            return bool(value)
        raise bad
    if kind is str:
        if not isinstance(value, str):
            raise bad
        return value
    if isinstance(value, (bool, list, tuple, dict)) or value is None:
        raise bad
    try:
        number = float(value)
    except (TypeError, ValueError, OverflowError):
        raise bad from None
    if kind is float:
        return number
    if isinstance(value, str):  # "12" or "1e3"
        try:
            return int(value.strip())
        except ValueError:
            pass
    if not number.is_integer():
        raise bad
    return int(number)


# -- declaring options on dataclasses -------------------------------------------------

def param(default, unit, help, *, ge=None, gt=None, le=None, lt=None, choices=(),
          item=float, length=None, name=None):
    """A config-dataclass field that is a user option.

    Parameters
    ----------
    default : object
        The default (``None``: not set, e.g. found from the data; tuples for
        sequences).
    unit : str
        Unit for --help ("pix", "rg", "ADU", "mag", "" ...).
    help : str
        What it does and its convention, for --help and the docs.
    ge, gt, le, lt : float, optional
        Bounds: >=, >, <=, <.
    choices : tuple, optional
        Allowed values.
    item : type
        Item type of a tuple field.
    length : int or tuple of int, optional
        Allowed lengths of a tuple field.
    name : str, optional
        Option name when it is not the attribute name (``"lf.phistar"``).
    """
    spec = dict(unit=unit, help=help, ge=ge, gt=gt, le=le, lt=lt, choices=tuple(choices),
                item=item, length=length, name=name)
    return field(default=default, metadata={_PARAM: spec})


def nested(cls, prefix=None):
    """A config-dataclass field holding another config dataclass.

    Its options appear as ``PREFIX.name``; ``prefix`` defaults to the field's
    own name, and ``""`` puts them in the parent's namespace.
    """
    return field(default_factory=cls, metadata={_NESTED: prefix})


class Config:
    """Base of the config dataclasses: validation, option table, conversions.

    Subclasses are ``@dataclass(frozen=True)``; their fields declared with
    :func:`param` (options) or :func:`nested`; other fields are internal
    (not options, not checked).  A subclass adds cross-field checks by
    overriding :meth:`check` (raise :class:`ConfigError` naming the option).
    """

    def __post_init__(self):
        for f in dataclasses.fields(self):
            spec = f.metadata.get(_PARAM)
            if spec is None:
                continue
            opt = _option(f, spec, "", ())
            value = getattr(self, f.name)
            if opt.type is tuple and isinstance(value, list):
                value = tuple(value)
                object.__setattr__(self, f.name, value)
            opt.check(value)
        self.check()

    def check(self):
        """Cross-field checks (override; raise ConfigError)."""

    @classmethod
    def options(cls, exclude=()):
        """The :class:`Option` of every user option of ``cls``, nested ones included
        (except the names in ``exclude``)."""
        return tuple(o for o in _options(cls, "", ()) if o.name not in exclude)

    @classmethod
    def from_values(cls, mapping, **overrides):
        """See :func:`from_values`."""
        return from_values(cls, mapping, **overrides)

    def values(self):
        """Option name -> value, for every option (provenance, --print-config)."""
        out = {}
        for opt in self.options():
            obj = self
            for attr in opt.path:
                obj = getattr(obj, attr)
            out[opt.name] = obj
        return out


def _option(f, spec, prefix, path):
    kind = f.type  # a real type: config modules do not use postponed annotations
    name = spec["name"] or f.name
    return Option(prefix + name, kind, f.default, spec["unit"], spec["help"],
                  choices=spec["choices"], ge=spec["ge"], gt=spec["gt"], le=spec["le"],
                  lt=spec["lt"], item=spec["item"], length=spec["length"],
                  path=path + (f.name,))


def _options(cls, prefix, path):
    out = []
    for f in dataclasses.fields(cls):
        if _PARAM in f.metadata:
            out.append(_option(f, f.metadata[_PARAM], prefix, path))
        elif _NESTED in f.metadata:
            sub = f.metadata[_NESTED]
            sub = f.name if sub is None else sub
            out.extend(_options(f.default_factory, prefix + (sub + "." if sub else ""),
                                path + (f.name,)))
    return tuple(out)


def from_values(cls, mapping, **overrides):
    """Build the config dataclass ``cls`` from option values.

    Parameters
    ----------
    cls : type
        A :class:`Config` dataclass.
    mapping : dict
        Option name (dotted for nested options) -> value.  ``None`` values
        keep the default; keys that are not options of ``cls`` are ignored,
        so a tool's one resolved option dict builds each of its configs.
    **overrides
        Attribute name -> value of top-level fields, beating ``mapping``
        (e.g. a saturation level read from the image header).

    Returns
    -------
    An instance of ``cls``, validated (:class:`ConfigError` otherwise).
    """
    tree = {}
    for opt in cls.options():
        value = mapping.get(opt.name)
        if value is None:
            continue
        node = tree
        for attr in opt.path[:-1]:
            node = node.setdefault(attr, {})
        node[opt.path[-1]] = tuple(value) if isinstance(value, list) else value
    return _build(cls, tree, overrides)


def _build(cls, tree, overrides):
    kw = {}
    for f in dataclasses.fields(cls):
        if f.name in overrides:
            kw[f.name] = overrides[f.name]
        elif f.name in tree:
            value = tree[f.name]
            kw[f.name] = _build(f.default_factory, value, {}) if isinstance(value, dict) \
                else value
    return cls(**kw)


# -- YAML files and precedence ----------------------------------------------------------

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
    import yaml

    path = find(path)
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh)
    except UnicodeDecodeError:
        raise ConfigError("not a text file (a YAML config is UTF-8 text)", path) from None
    except OSError as exc:
        raise ConfigError(f"cannot read ({exc.strerror or type(exc).__name__})",
                          path) from None
    except yaml.YAMLError as exc:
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


#: where the configs installed with ksb live (the repository's configs/)
PACKAGED = os.path.join(os.path.dirname(os.path.abspath(__file__)), "configs")


def packaged():
    """Names of the configs installed with ksb (``-c NAME``), sorted."""
    names = []
    for sub in ("", "psf"):
        d = os.path.join(PACKAGED, sub)
        if os.path.isdir(d):
            names += [f[:-5] for f in os.listdir(d) if f.endswith(".yaml")]
    return sorted(names, key=lambda n: (n.rstrip("0123456789"), len(n), n))


def find(name):
    """A config file: ``name`` itself if it is a file, else the installed
    config of that name (``psf5`` -> configs/psf/psf5.yaml)."""
    if os.path.isfile(name):
        return name
    if os.path.isdir(name):
        raise ConfigError("is a directory, not a config file", name)
    if os.path.exists(name):
        if stat.S_ISFIFO(os.stat(name).st_mode):
            return name  # -c <(...): a pipe is read once, like a file
        raise ConfigError("is not a regular file (a device or socket), not a config file",
                          name)
    if os.path.basename(name) == name and not name.endswith((".yaml", ".yml")):
        for sub in ("", "psf"):
            candidate = os.path.join(PACKAGED, sub, name + ".yaml")
            if os.path.isfile(candidate):
                return candidate
    raise ConfigError("no such config file (nor a config installed with ksb: "
                      + ", ".join(packaged()) + ")", name)


def to_yaml(values, section):
    """The options ``values`` as YAML that :func:`load` reads back (one section,
    dotted names nested: ``psf.seeing`` -> ``psf: {seeing: ...}``)."""
    import yaml

    tree = {}
    for key, value in values.items():
        node = tree
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = list(value) if isinstance(value, tuple) else value
    return yaml.safe_dump({section: tree}, sort_keys=False, default_flow_style=False)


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
