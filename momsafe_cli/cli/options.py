"""What every command shares: ``-v``/``-q``/``--version``, logging, progress bars and the old
spellings of renamed options (accepted for one release, with a deprecation warning on stderr).

Light on purpose (click and the standard library only): ``momsafe --help`` imports it.
"""

from __future__ import annotations

import functools
import logging
import sys

import click
from click.core import ParameterSource

from momsafe_cli import __version__

#: Where the verbosity of the current command line is counted (``-v`` +1, ``-q`` -1, summed
#: over the group and the command, so ``momsafe -v run -v`` is ``-vv``).
_VERBOSITY = "momsafe.verbosity"
_FORMAT = "%(levelname)s %(name)s: %(message)s"


class _StderrHandler(logging.StreamHandler):
    """A handler that writes to whatever ``sys.stderr`` is now (click's test runner and pytest
    replace it between invocations; a handler bound to the old stream would write nowhere)."""

    def __init__(self):
        super().__init__()
        self.setFormatter(logging.Formatter(_FORMAT))

    @property
    def stream(self):
        return sys.stderr

    @stream.setter
    def stream(self, value):
        pass  # always the current sys.stderr


def _apply(verbosity: int) -> None:
    """momsafe's loggers at WARNING, INFO with -v, DEBUG with -vv, ERROR with -q; libraries
    (matplotlib, fontTools, dask) stay at WARNING whatever the verbosity."""
    root = logging.getLogger()  # at WARNING unless the embedding program says otherwise
    if not any(isinstance(h, _StderrHandler) for h in root.handlers):
        root.addHandler(_StderrHandler())
    level = min(max(logging.WARNING - 10 * verbosity, logging.DEBUG), logging.ERROR)
    logging.getLogger("momsafe_cli").setLevel(level)


def _count(ctx: click.Context, param: click.Parameter, value: int) -> int:
    meta = ctx.find_root().meta
    meta[_VERBOSITY] = meta.get(_VERBOSITY, 0) + (value if param.name == "verbose" else -value)
    _apply(meta[_VERBOSITY])
    return value


def verbosity() -> int:
    """The verbosity of the running command line: > 0 with ``-v``, < 0 with ``-q``."""
    ctx = click.get_current_context(silent=True)
    return ctx.find_root().meta.get(_VERBOSITY, 0) if ctx is not None else 0


def progress_bar(iterable=None, **kwargs):
    """A tqdm progress bar: on stderr, shown on a terminal only, never with ``-q``, gone when
    done.

    Without tqdm's monitor thread (started by the first bar, shown or not, and alive long
    after): a process with a second thread starts the report's page workers by spawn instead
    of fork (:class:`momsafe_cli.report.render.PagePool`), and every report ``momsafe run``
    built after its other stages' bars took seconds longer, each worker importing anew."""
    from tqdm import tqdm

    tqdm.monitor_interval = 0
    return tqdm(iterable, file=sys.stderr, disable=True if verbosity() < 0 else None,
                leave=False, **kwargs)


def quiet() -> bool:
    """Whether ``-q`` was given (and not outweighed by ``-v``)."""
    return verbosity() < 0


def say(message: str = "", err: bool = False) -> None:
    """Print what a command tells the user along the way (tables, "wrote ...", warnings):
    nothing with ``-q``, which keeps only errors, ``--json`` output and the verdict line."""
    if not quiet():
        click.echo(message, err=err)


#: What ``-q`` leaves (the help of every command and docs/cli.md say the same).
QUIET_HELP = ("Quiet: errors only (and the verdict line of run and report; --json output "
              "is still printed); no progress bars, warnings or tables.")


def common_options(f):
    """``-v``/``-vv``, ``-q`` and ``--version``: the same on the group and on every command."""
    f = click.option("-q", "--quiet", count=True, expose_value=False, callback=_count,
                     help=QUIET_HELP)(f)
    f = click.option("-v", "--verbose", count=True, expose_value=False, callback=_count,
                     help="More logging: -v what each stage read, wrote and how long it took; "
                          "-vv debug.")(f)
    return click.version_option(__version__, "--version", prog_name="momsafe")(f)


def warn_deprecated(old: str, new: str) -> None:
    """One line on stderr: ``old`` still works in this release; say what to write instead."""
    say(f"warning: {old} is deprecated and will be removed in the next release; use {new}",
        err=True)


def renamed(param_decorator, hidden_name: str, *, old: str, new: str, dest: str,
            convert=None):
    """Accept an old spelling of parameter ``dest`` for one release.

    ``param_decorator`` declares the old spelling (a hidden option, or an optional argument)
    under the parameter name ``hidden_name``; when the user gives it, its value (through
    ``convert``) becomes ``dest``'s with a deprecation warning, and giving both spellings is a
    usage error.
    """
    def decorate(f):
        @functools.wraps(f)
        def wrapper(*args, **kwargs):
            value = kwargs.pop(hidden_name)
            if value is not None:
                ctx = click.get_current_context()
                if ctx.get_parameter_source(dest) is ParameterSource.COMMANDLINE:
                    raise click.UsageError(f"give {new} only ({old} is its old spelling)")
                warn_deprecated(old, new)
                kwargs[dest] = convert(value) if convert is not None else value
            return f(*args, **kwargs)

        return param_decorator(wrapper)

    return decorate


def out_dir_option(help: str):
    """``--out-dir DIR`` (a command that writes a folder) and its old spelling ``-o/--out``."""
    def decorate(f):
        f = renamed(click.option("-o", "--out", "old_out_dir", hidden=True, default=None,
                                 type=click.Path(file_okay=False)),
                    "old_out_dir", old="-o/--out for a folder", new="--out-dir DIR",
                    dest="out_dir")(f)
        return click.option("--out-dir", "out_dir", type=click.Path(file_okay=False),
                            default=None, metavar="DIR", help=help)(f)
    return decorate


def contact_option(help: str):
    """``--contact transient|quasi-static`` (the pipeline file's ``contact``) and its old
    spelling, the flag pair ``--transient/--quasi-static``."""
    def decorate(f):
        f = renamed(click.option("--transient/--quasi-static", "old_transient", hidden=True,
                                 default=None),
                    "old_transient", old="--transient/--quasi-static",
                    new="--contact transient|quasi-static", dest="contact",
                    convert=lambda transient: "transient" if transient else "quasi-static")(f)
        return click.option("--contact", type=click.Choice(["transient", "quasi-static"]),
                            default="transient", show_default=True, help=help)(f)
    return decorate


#: The strategy cases every command names the same way (``sim.config.CASES``, the pipeline
#: file's ``[simulate] cases`` and ``map --strategy``): here too so that the help and the shell
#: completion need no numpy (a test keeps the two equal).
STRATEGY_CASES = ("adjust", "none", "no-compensator", "safe-stop", "bounded")


class LIndex(click.ParamType):
    """``--l-index``: the momentum limit [N*s], one number for both axes or ``LX,LY``; the same
    type in every command that takes it (a tuple of one or two positive numbers)."""

    name = "l_index"

    def get_metavar(self, param, ctx=None):  # click >= 8.2 passes ctx
        return "L|LX,LY"

    def convert(self, value, param, ctx):
        if isinstance(value, tuple):
            return value
        try:
            vals = tuple(float(v) for v in str(value).split(","))
        except ValueError:
            vals = ()
        if len(vals) not in (1, 2) or not all(v > 0 and v < float("inf") for v in vals):
            from momsafe_cli.errors import ConfigError, quote  # one line, as every bad input

            raise ConfigError(f"--l-index must be one number or LX,LY, each a finite L_index "
                              f"> 0 [N*s], got {quote(value)}")
        return vals


def l_index_option(help: str):
    """``--l-index L|LX,LY`` [N*s] (the pipeline file's ``l_index``)."""
    return click.option("--l-index", "l_index", type=LIndex(), default=None, help=help)


def complete_strategies(ctx, param, incomplete):
    """The strategy cases (for an option that validates them itself, with a one-line error)."""
    return [c for c in STRATEGY_CASES if c.startswith(incomplete)]


def _complete_regions(ctx, param, incomplete):
    from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL

    return [n for n in ISO_TS_15066_BODY_MODEL if n.startswith(incomplete)]


def _complete_scenarios(ctx, param, incomplete):
    """The scenario names with their descriptions; a map's only the planar ones (it runs no
    URDF arm)."""
    from click.shell_completion import CompletionItem

    from momsafe_cli.sim.scenario import scenario_descriptions

    spatial = ctx.command.name != "map"
    return [CompletionItem(n, help=d) for n, d in scenario_descriptions(spatial).items()
            if n.startswith(incomplete)]


def complete_robots(ctx, param, incomplete):
    """The shipped robots' names, each with its source (a URDF path completes as a file)."""
    from click.shell_completion import CompletionItem

    from momsafe_cli.robot.registry import ROBOTS

    return [CompletionItem(n, help=e.source) for n, e in ROBOTS.items()
            if n.startswith(incomplete)]


def _complete_axes(ctx, param, incomplete):
    """``--vary``: the axis names as ``NAME=``, and after ``body_region=`` the regions."""
    from momsafe_cli.criteria import ISO_TS_15066_BODY_MODEL
    from momsafe_cli.maps.axes import AXES

    name, eq, value = incomplete.partition("=")
    if eq and name == "body_region":
        return [f"{name}={v}" for v in ("all", *ISO_TS_15066_BODY_MODEL) if v.startswith(value)]
    return [f"{n}=" for n in AXES if n.startswith(incomplete)]


def body_region_option(help: str, default=None, show_default=False, dest="region"):
    """``--body-region R``: an ISO/TS 15066 body region (completes the region names)."""
    return click.option("--body-region", dest, default=default, show_default=show_default,
                        metavar="REGION", shell_complete=_complete_regions, help=help)


def scenario_option(help: str):
    """``--scenario NAME`` (completes the scenario names, each with its description)."""
    return click.option("--scenario", default="paper-clamp", show_default=True,
                        metavar="NAME", shell_complete=_complete_scenarios, help=help)


def vary_option(help: str):
    """``map --vary AXIS=SPEC``, repeatable (completes the axis names)."""
    return click.option("--vary", "vary", multiple=True, required=True, metavar="AXIS=SPEC",
                        shell_complete=_complete_axes, help=help)
