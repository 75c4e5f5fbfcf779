"""The ``momsafe`` command line: a thin layer that parses, calls the library and prints.

Subcommands live in their own modules and are imported only when used, so that
``momsafe --help`` stays fast (no numpy/numba/h5py import).  Library errors
(:class:`momsafe_cli.errors.MomsafeError`) become one clean line and an exit code here.
"""

from __future__ import annotations

import importlib

import click

from momsafe_cli.cli.options import common_options

#: name -> "module:attribute" of every subcommand (imported lazily).
COMMANDS = {
    "synth": "momsafe_cli.cli.synth:synth",
    "ingest": "momsafe_cli.cli.ingest:ingest",
    "fit": "momsafe_cli.cli.fit:fit",
    "simulate": "momsafe_cli.cli.simulate:simulate",
    "criteria": "momsafe_cli.cli.criteria:criteria",
    "run": "momsafe_cli.cli.run:run",
    "status": "momsafe_cli.cli.run:status",
    "report": "momsafe_cli.cli.report:report",
    "map": "momsafe_cli.cli.map:map_command",
    "robots": "momsafe_cli.cli.robots:robots",
}


class _CleanError(click.ClickException):
    """A MomsafeError shown as one line with its own exit code."""

    def __init__(self, message: str, exit_code: int):
        super().__init__(message)
        self.exit_code = exit_code  # type: ignore[misc]  # click declares a class default


class LazyGroup(click.Group):
    """A click group that imports a subcommand's module only when it is needed."""

    def list_commands(self, ctx):
        return sorted(set(super().list_commands(ctx)) | set(COMMANDS))

    def get_command(self, ctx, name):
        if name in COMMANDS:
            module, attr = COMMANDS[name].split(":")
            return getattr(importlib.import_module(module), attr)
        return super().get_command(ctx, name)

    def format_commands(self, ctx, formatter):
        """The command list with each command's first paragraph whole (click cuts it at 45
        characters with "...")."""
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is not None and not cmd.hidden:
                rows.append((name, cmd.get_short_help_str(limit=10_000)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx):
        from momsafe_cli.errors import MomsafeError, shorten
        from momsafe_cli.pipeline.executor import pin_numeric_threads

        # Before any command imports numpy: results must not depend on the BLAS thread count.
        pin_numeric_threads()
        try:
            return super().invoke(ctx)
        except MomsafeError as exc:
            raise _CleanError(str(exc), exc.exit_code) from None
        except click.ClickException as exc:   # click's own (a bad choice quotes the value)
            exc.message = shorten(exc.message)
            raise
        except KeyboardInterrupt:
            raise _CleanError("interrupted; finished work is kept (outputs are written "
                              "atomically): run the same command again to resume", 130) from None
        except OSError as exc:  # one the library did not name (e.g. an unreadable input)
            raise _CleanError(*_os_error(exc)) from None


def _os_error(exc: OSError) -> tuple[str, int]:
    """One line and an exit code for an OSError: 2 for what the user gave (a path that cannot
    be read or is missing), else 1."""
    from momsafe_cli.atomic import is_disk_full

    reason = "no space left on device" if is_disk_full(exc) else exc.strerror
    if reason:
        reason = reason[:1].lower() + reason[1:]
        text = f"{exc.filename}: {reason}" if exc.filename else reason
    else:
        text = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    user = (PermissionError, FileNotFoundError, IsADirectoryError, NotADirectoryError)
    return text, 2 if isinstance(exc, user) else 1


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]},
             invoke_without_command=True)
@common_options
@click.pass_context
def cli(ctx: click.Context) -> None:
    """momsafe: is a clamped human kept safe by a momentum-bounding robot controller?

    \b
    The whole study on the bundled data (writes
    out/upper_arm_validation/upper_arm_validation.pdf and prints the verdict):
      momsafe run
    Stage by stage:
      momsafe ingest data/raw -o out/run/store.h5
      momsafe fit out/run/store.h5 --out-dir out/run/fits
      momsafe criteria --body-region upper_arm_elbow --contact transient \\
          -o out/run/criteria.json
      momsafe simulate --tissue out/run/fits/S01/fit.json --body-region upper_arm_elbow \\
          -o out/run/sims/S01/adjust.h5          (for every subject; other cases optional)
      momsafe report out/run                   (writes out/run/run.pdf)

    -v, -q and --version work on every command; `momsafe COMMAND -h` shows its options.
    """
    if ctx.invoked_subcommand is None:  # `momsafe` alone: the help, and exit 0
        click.echo(ctx.get_help())


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="momsafe")
