"""The shared tool frame: options, config, errors, exit codes, provenance.

Every console script is a :class:`Tool`.  ``Tool.main(argv)`` never raises
and returns the exit status, so tests call it directly:

* 0 success (an empty output table is a success);
* 2 bad input or usage: one line ``TOOL: error: FILE: problem`` on stderr,
  and no output file;
* 1 an internal error (a bug): one line, or the traceback with
  ``KSB_DEBUG=1``;
* 130 interrupted; 143 terminated (SIGTERM: a batch system cancelling it).

Every tool also takes ``--threads N`` (FFT workers and BLAS threads,
:mod:`ksb.threads`; default the CPUs this process may use), ``--max-memory
GB`` (a run whose estimated memory exceeds it is refused before it starts,
:mod:`ksb.memory`; default the machine's memory), ``-v`` and ``-q``
(:class:`ksb.progress.RunLog`: off a terminal, timestamped start and end
lines).

Before any work the frame checks the files: every input exists; every
output can be written (:func:`ksb.outputs.check`: its directory exists and
is writable, its name is not too long, it is not a directory or a device)
and is none of the inputs (config files and the ``--mask``, ``--weight``
and ``--flag-map`` maps included) nor another output, compared by identity
(:func:`ksb.outputs.same_file`: a symbolic or hard link to an input is that
input).  Python warnings raised during a run never reach stderr as
tracebacks: with ``-v`` each is one line, otherwise they are dropped (the
run's own messages and its one-line error say what matters).

With ``KSB_FAILURE_FILE`` set, a run that fails (status 1 or 2)
writes there one JSON line: the tool, the status and its one-line error
(how a grid records which step of a field failed and why).
"""

import json
import os
import signal
import sys
import threading
import traceback
import warnings

import click
import numpy as np

from .. import __version__, memory, outputs, progress, provenance, threads
from .. import config as cfg
from ..config import Option
from ..errors import ConfigError, InputError, KsbError

CONVENTIONS = (
    "Conventions: x, y are 1-based FITS pixel coordinates (x along NAXIS1, the "
    "centre of the first pixel is (1, 1)); sizes in pixels; angles in degrees "
    "counter-clockwise from +x; ellipticity 1 along x/y, 2 along the diagonals. "
    "Options may also come from -c FILE.yaml (a command-line option beats the "
    "file). Bad input: one-line error, exit status 2, no output written."
)


#: options shared by several tools, declared here once
MASK = Option("mask", str, None, "", "FITS image of the same shape, non-zero = bad pixel")

#: options that name input files (pixel maps): never an output's name
FILE_OPTIONS = ("mask", "weight", "flag_map")


def _click_option(o):
    unit = f"{o.unit}; " if o.unit else ""
    text = f"{o.help} [{unit}default: {o.default_text()}]"
    name = o.name.replace(".", "__")
    if o.type is bool:
        base = o.flag[2:]
        return click.option(f"--{base}/--no-{base}", name, default=None, help=text)
    if o.choices and o.type is not tuple:
        ctype = click.Choice(list(o.choices))
    else:
        ctype = {float: float, int: int, str: str, tuple: str}[o.type]
    return click.option(o.flag, name, type=ctype, default=None, help=text,
                        metavar=o.unit.upper() if o.unit and o.type in (float, int) else None)


def _print_version(ctx, param, value):
    if value and not ctx.resilient_parsing:
        click.echo(f"{ctx.info_name}, version {provenance.version()}"
                   + (f" (installed {__version__})" if provenance.version() != __version__
                      else ""))
        ctx.exit()


class _Terminated(KeyboardInterrupt):
    """SIGTERM received."""


def _terminate(signum, frame):
    raise _Terminated()


class Run:
    """What a tool's ``run`` function receives."""

    def __init__(self, tool, inputs, output, config, quiet, argv, verbose=False, nthreads=1,
                 max_memory=None):
        self.tool = tool
        self.inputs = inputs      # role -> path
        self.output = output      # path of -o
        self.config = config      # option name -> value (every option)
        self.quiet = quiet
        self.argv = argv
        self.threads = nthreads   # --threads
        self.max_memory = max_memory  # --max-memory, bytes (None: the machine's)
        self.messages = progress.RunLog(tool.name, quiet, verbose)

    def cards(self, previous=()):
        """Provenance header cards for an output of this run."""
        return provenance.cards(self.tool.name, self.argv, self.inputs, self.config, previous)

    def make(self, cls, **overrides):
        """The config dataclass ``cls`` from this run's option values
        (:func:`ksb.config.from_values`); ``overrides`` beat them."""
        return cfg.from_values(cls, self.config, **overrides)

    def log(self, message):
        """A message for people on stderr: counts, a warning (:class:`ksb.progress.RunLog`)."""
        self.messages.message(message)

    def detail(self, message):
        """A message only with -v: how the work goes."""
        if self.messages.verbose:
            self.messages.message(message)


class Tool:
    """A console script: options table + positional inputs + run function.

    Parameters
    ----------
    name : str
        ``"ksb-measure"``.
    section : str
        Config-file section (``"measure"``).
    summary : str
        First paragraph of --help.
    inputs : sequence of (ROLE, description)
        Positional input files.
    options : sequence of ksb.config.Option
    run : callable(Run) -> None
        Does the work; raises InputError for bad input.
    description : str
        Further --help text (output columns, method), after the summary.
    seed : bool
        Whether the tool takes ``--seed N``.
    outputs : sequence of str or (str, tuple of str)
        Names of the options that are further output files (``truth``,
        ``regions``, ...), or (name, suffixes) for an option that is a
        prefix of several files (``("plot", ("_rhmag.png", ...))``).  With
        -o they must all differ from each other and from the inputs, and
        each must be writable (:func:`ksb.outputs.check`): checked before
        any work is done.
    configs : sequence of Config classes
        The config dataclasses the options make (``MeasureConfig``): each is
        built once before the run, so that its checks fail early and name
        the command-line flag.
    stdout : bool
        Whether -o may be left out: the run then writes its text to stdout
        (``Run.output`` is None).
    estimate : callable(Run) -> sequence of (bytes, what, source), optional
        The parts of the memory the run will need, from its inputs (image
        sizes from their headers, table rows, options): their sum is checked
        against --max-memory before the run starts
        (:func:`ksb.memory.require`), the message naming the largest.
    """

    def __init__(self, name, section, summary, inputs, options, run, description="",
                 seed=False, outputs=(), configs=(), stdout=False, estimate=None):
        self.name = name
        self.section = section
        self.summary = summary
        self.inputs = list(inputs)
        self.options = tuple(options)
        if seed:
            self.options += (Option("seed", int, 0, "", "random seed; same inputs + same "
                                    "seed = identical output", ge=0, le=2**63 - 1),)
        self.run = run
        self.description = description
        self.outputs = tuple(outputs)
        self.configs = tuple(configs)
        self.stdout = stdout
        self.estimate = estimate

    # -- click -----------------------------------------------------------------
    def command(self):
        doc = "\n\n".join(
            [self.summary]
            + [f"{role}: {text}" for role, text in self.inputs]
            + ([self.description] if self.description else [])
            + [CONVENTIONS]
        )

        def callback(**kw):
            return kw

        params = []
        # inputs and -o are checked in _main, so that --print-config needs neither
        for role, _ in self.inputs:
            params.append(click.argument(role.lower(), metavar=role, type=str, required=False))
        params.append(click.option("-o", "--output", "output", type=str, metavar="FILE",
                                   help="output file (written atomically)"
                                   + ("; default: stdout" if self.stdout else "")))
        params.append(click.option("-c", "--config", "config", type=str, metavar="FILE.yaml",
                                   multiple=True, help=f"YAML config: keys are the options "
                                   f"below (or a '{self.section}:' section holding them); "
                                   "repeat -c to layer files, later ones winning; a name "
                                   "without .yaml is a config installed with ksb ("
                                   + ", ".join(cfg.packaged()) + ")"))
        params.append(click.option("--print-config", "print_config", is_flag=True,
                                   default=False, help="print the effective configuration "
                                   "as YAML (which -c reads back) and exit"))
        for o in self.options:
            params.append(_click_option(o))
        params.append(click.option("--threads", "threads", type=click.IntRange(1, 4096),
                                   default=None, metavar="N", help="threads for the FFTs and "
                                   "BLAS [default: the CPUs this process may use (its affinity, "
                                   f"as a batch system sets it), here {threads.available()}]"))
        params.append(click.option("--max-memory", "max_memory", type=float, default=None,
                                   metavar="GB", help="refuse, before it starts, a run whose "
                                   "estimated memory exceeds this many GB (1e9 bytes) "
                                   "[default: the memory of this machine or of its control "
                                   f"group, here {memory.available() / memory.GB:.3g}]"))
        params.append(click.option("-q", "--quiet", is_flag=True, default=False,
                                   help="no progress or messages on stderr"))
        params.append(click.option("-v", "--verbose", is_flag=True, default=False,
                                   help="more on stderr: messages as they come, and off a "
                                   "terminal progress lines"))
        params.append(click.option("--version", is_flag=True, expose_value=False,
                                   is_eager=True, callback=_print_version,
                                   help="show the version (git describe of the source "
                                   "when run from a checkout) and exit"))
        f = callback
        for p in reversed(params):
            f = p(f)
        return click.command(name=self.name, help=doc,
                             context_settings={"help_option_names": ["-h", "--help"],
                                               "max_content_width": 100})(f)

    # -- entry point -----------------------------------------------------------
    def main(self, argv=None):
        """Run the tool; return the exit status (never raises).

        SIGTERM (how a batch system cancels a job) unwinds like Ctrl-C, so
        that no temporary file is left: status 143.
        """
        argv = sys.argv[1:] if argv is None else list(argv)
        main_thread = threading.current_thread() is threading.main_thread()
        previous = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
        try:
            return self._main_status(argv)
        finally:
            if main_thread:
                signal.signal(signal.SIGTERM, previous)

    def _main_status(self, argv):
        try:
            return self._main(argv)
        except _Terminated:
            return self._fail("terminated", 143)
        except KsbError as exc:
            return self._fail(exc.message, 2)
        except click.exceptions.Exit as exc:
            return exc.exit_code
        except click.exceptions.Abort:
            return self._fail("interrupted", 130)
        except click.UsageError as exc:
            return self._fail(" ".join(exc.format_message().split()), 2)
        except KeyboardInterrupt:
            return self._fail("interrupted", 130)
        except Exception as exc:  # a bug: say so in one line
            if os.environ.get("KSB_DEBUG"):
                traceback.print_exc()
            text = " ".join(str(exc).split())[:200]
            return self._fail(f"internal error: {type(exc).__name__}: {text} "
                              "(set KSB_DEBUG=1 for the traceback)", 1)

    def _fail(self, message, status):
        print(f"{self.name}: error: {message}", file=sys.stderr)
        record = os.environ.get("KSB_FAILURE_FILE")
        if record and status in (1, 2):
            try:
                with outputs.atomic_output(record) as tmp, open(tmp, "w") as fh:
                    fh.write(json.dumps({"step": self.name, "status": status,
                                         "error": message}) + "\n")
            except (OSError, InputError):
                pass  # the one-line error above says it all
        return status

    def _output_names(self, output, config):
        """Every file the run will write: -o and the output options."""
        names = [output] if output is not None else []
        for entry in self.outputs:
            name, suffixes = (entry, ("",)) if isinstance(entry, str) else entry
            if config.get(name):
                names += [config[name] + sfx for sfx in suffixes]
        return names

    def _check_outputs(self, outs, inputs):
        """Outputs differ from each other and from every input file (by identity:
        links count), and each can be written (:func:`ksb.outputs.check`)."""
        from ..fits import split_spec

        seen = []
        for path in outs:
            for role, p in inputs.items():
                if outputs.same_file(path, split_spec(p)[0]):
                    raise InputError(f"the output would overwrite an input file ({role})",
                                     path)
            if any(outputs.same_file(path, other) for other in seen):
                raise InputError("two outputs are the same file", path)
            outputs.check(path)
            seen.append(path)

    def _check_configs(self, run):
        """Build every config dataclass the options belong to, so that their
        checks (finite, bounds, cross-field) run before any file is read."""
        for cls in self.configs:
            run.make(cls)

    def _main(self, argv):
        cmd = self.command()
        kw = cmd.main(args=argv, prog_name=self.name, standalone_mode=False)
        if not isinstance(kw, dict):  # --help / --version handled by click
            return 0 if kw is None else int(kw)
        from ..fits import split_spec

        print_config = kw.pop("print_config")
        output = kw.pop("output")
        if output is None and not self.stdout and not print_config:
            raise click.UsageError("Missing option '-o' / '--output'.")
        inputs = {}
        for role, _ in self.inputs:
            path = kw.pop(role.lower())
            if print_config:
                continue
            if path is None:
                raise click.UsageError(f"Missing argument '{role}'.")
            if not os.path.exists(split_spec(path)[0]):  # FILE or FILE[EXT]
                raise InputError("no such file", path)
            inputs[role] = path
        config_path = kw.pop("config") or ()
        quiet, verbose = kw.pop("quiet"), kw.pop("verbose")
        nthreads = kw.pop("threads") or threads.available()
        max_memory = kw.pop("max_memory")
        if max_memory is not None and not (0 < max_memory < float("inf")):
            raise ConfigError(f"{max_memory:g} is not a positive number of GB", "--max-memory")
        max_memory = None if max_memory is None else max_memory * memory.GB
        from_cli = {}
        for o in self.options:
            raw = kw.pop(o.name.replace(".", "__"), None)
            from_cli[o.name] = o.convert(raw, "command line")
        from_file = {}
        for path in config_path:  # layered: later files win
            from_file.update(cfg.load(path, self.options, self.section))
        config = cfg.resolve(self.options, from_file, from_cli)
        if print_config:
            sys.stdout.write(cfg.to_yaml(config, self.section))
            return 0
        files = dict(inputs)
        files.update({f"--{o.replace('_', '-')}": config[o] for o in FILE_OPTIONS
                      if config.get(o)})
        files.update({f"-c {p}": cfg.find(p) for p in config_path})
        self._check_outputs(self._output_names(output, config), files)
        run = Run(self, inputs, output, config, quiet, [self.name, *argv], verbose, nthreads,
                  max_memory)
        flags = {o.name: o.flag for o in self.options}
        try:
            self._check_configs(run)
        except ConfigError as exc:  # a cross-field check: name the flag the user knows
            raise ConfigError(exc.problem, flags.get(exc.source, exc.source)) from None
        if self.estimate is not None:
            # the whole run's memory, named after its largest part
            parts = list(self.estimate(run))
            if parts:
                _, what, source = max(parts, key=lambda p: p[0])
                with memory.limit(max_memory):
                    memory.require(memory.BASE + sum(p[0] for p in parts), what, source)
        progress.set_verbose(verbose)
        run.messages.start(" ".join([*inputs.values(), "->", output or "stdout"])
                           + f", {nthreads} thread{'s' * (nthreads > 1)}"
                           + (f" (BLAS via {threads.blas_control()})" if verbose else ""))
        caught = []
        try:
            with np.errstate(all="ignore"), threads.limit(nthreads), \
                    memory.limit(max_memory), warnings.catch_warnings():
                # a warning is one line with -v, never a traceback-like pair of lines
                warnings.showwarning = lambda message, category, *a, **k: caught.append(
                    f"{category.__name__}: {message}")
                self.run(run)
        except BaseException as exc:
            if not isinstance(exc, KsbError):  # bad input stays one line
                run.messages.flush(start=isinstance(exc, KeyboardInterrupt))
            raise
        for text in dict.fromkeys(caught):  # each once, in order
            run.detail(f"warning: {' '.join(text.split())}")
        run.messages.end()
        return 0
