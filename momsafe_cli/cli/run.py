"""``momsafe run`` and ``momsafe status``: batch pipelines over subjects and sweep points."""

from __future__ import annotations

import contextlib

import click

from momsafe_cli.cli.options import (
    common_options,
    out_dir_option,
    progress_bar,
    say,
    verbosity,
)
from momsafe_cli.wording import counted

_pipeline_arg = click.argument("pipeline", required=False, default=None,
                               type=click.Path(dir_okay=False))
_out_opt = out_dir_option("Output folder of the run [default: out/<pipeline name> in the "
                          "project root].")
_report_opt = click.option("--report", "report_file", type=click.Path(dir_okay=False),
                           default=None, metavar="FILE",
                           help="The run's report PDF [default: [report] output, else "
                                "<out-dir>/<pipeline name>.pdf].")


def _load(pipeline, report_file):
    """The pipeline spec (the default study of the project around the current folder when none
    is named) with its report where ``--report`` says; its deprecation notes on stderr."""
    from momsafe_cli.pipeline.spec import find_default_pipeline, load_spec

    spec = load_spec(pipeline if pipeline is not None else find_default_pipeline())
    for note in spec.deprecations:
        say(f"warning: {spec.path}: {note}", err=True)
    return spec.with_report(report_file) if report_file is not None else spec


def _out_dir(spec, out):
    return out or spec.default_out


def _departed_lines(report, done: bool) -> list[str]:
    """What left the study (removed, or that a run would remove) and the reports kept from
    earlier runs that are no longer rebuilt."""
    from momsafe_cli.pipeline.runner import departed_line, unbuilt_line

    return ([departed_line(what, files, done) for what, files in report.departed.items()]
            + [unbuilt_line(pdf, why) for pdf, why in report.unbuilt.items()])


def _table(report, verbose: bool) -> str:
    lines = _departed_lines(report, done=True)
    counts = report.counts()
    lines.append(f"{'stage':<14} {'ran':>5} {'reused':>7} {'failed':>7} {'skipped':>8} "
                 f"{'time':>8}")
    for stage, c in counts.items():
        secs = report.stage_seconds.get(stage, 0.0)
        lines.append(f"{stage:<14} {c.get('ran', 0):>5} {c.get('reused', 0):>7} "
                     f"{c.get('failed', 0):>7} {c.get('skipped', 0):>8} {secs:>7.2f}s")
    for it in report.items:
        if it.status == "ran" and verbose:
            lines.append(f"  ran     {it.id}: {it.decision.reason}")
        if it.message:
            lines.append(f"  {it.status:<7} {it.id}: {it.message}")
    return "\n".join(lines)


def _status_table(report) -> str:
    """One row per item; the reason only when it says more than the status (why it would
    run), not "up to date" twice."""
    lines = [*_departed_lines(report, done=False), f"{'item':<34} {'status':<11} reason"]
    for it in report.items:
        reason = it.decision.reason if it.decision.run else ""
        lines.append(f"{it.id:<34} {it.status:<11} {reason}".rstrip())
    n = sum(1 for it in report.items if it.decision.run)
    lines.append(f"{n} of {counted(len(report.items), 'item')} would run")
    if report.report_path is not None:
        lines.append(f"report: {report.report_path}")
    if report.foreign:
        lines.append(f"a run would refuse: {report.foreign_line()}")
    return "\n".join(lines)


def _print_status(report, as_json: bool) -> None:
    import json

    if as_json:
        click.echo(json.dumps(report.to_dict(), indent=1))
    else:
        say(_status_table(report))


def _progress_factory():
    """A progress bar per stage on a terminal; elsewhere (a log file, CI) one line on stderr
    per stage as it finishes, so that a long run is not silent."""
    import sys
    import time

    @contextlib.contextmanager
    def progress(stage, total):
        started = time.perf_counter()
        with progress_bar(total=total, desc=f"{stage:<9}", unit="item") as bar:
            yield bar
        if stage != "pages" and not sys.stderr.isatty():  # the report's pages: its stage's
            say(f"{stage}: {counted(total, 'item')} finished in "
                f"{time.perf_counter() - started:.1f} s", err=True)

    return progress


@click.command()
@common_options
@_pipeline_arg
@_out_opt
@_report_opt
@click.option("--workers", type=int, default=1, show_default=True,
              help="Worker processes (local) or Dask workers (local cluster).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="Where the independent items run.")
@click.option("--scheduler", default=None,
              help="Dask scheduler address (with --executor dask; default: a local cluster).")
@click.option("--force", is_flag=True,
              help="Recompute every stage; take over files at its output paths that momsafe "
                   "did not write (refused otherwise).")
@click.option("--dry-run", is_flag=True, help="Say what would run and why; run nothing.")
@click.option("--strict", is_flag=True,
              help="Exit 1 when a check of the report fails (default: exit 0 and print the "
                   "verdict).")
@click.option("--json", "as_json", is_flag=True, help="Print the run record as JSON.")
@click.option("--no-wait", is_flag=True,
              help="Exit 1 at once if another run is using the output folder (default: wait "
                   "for it, saying who it is).")
def run(pipeline, out_dir, report_file, workers, executor, scheduler, force, dry_run, strict,
        as_json, no_wait):
    """Run a pipeline: ingest, fit, criteria, simulate (and sweep), report; print the verdict.

    Stages whose inputs, options and momsafe version are unchanged are reused; every rerun
    says why.  A failing subject or sweep point does not stop the others: the run ends with
    the list of failures and exit code 1.  Killed runs, and runs stopped by a full disk, resume
    where they stopped; a second run on the same output folder waits for the first (--no-wait:
    exit 1 at once).  The report
    goes into the output folder as <pipeline name>.pdf unless [report] output or --report says
    otherwise; the last line is what its checks found.  Without PIPELINE, the project's
    pipelines/upper_arm_validation.toml (found from any folder inside the project).

    \b
    Examples:
      momsafe run                  # -> out/upper_arm_validation/upper_arm_validation.pdf
      momsafe run pipelines/lindex_velocity_sweep.toml --workers 2
      momsafe run --out-dir out/other --report reports/other.pdf
      momsafe run --dry-run
      momsafe run --strict         # exit 1 if a check fails
      momsafe run --executor dask --scheduler tcp://scheduler.example.org:8786
    """
    import json

    from momsafe_cli.cli.verdict import all_passed, read_summary, verdict_line
    from momsafe_cli.errors import PipelineFailed
    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.executor import Executor

    spec = _load(pipeline, report_file)
    out = _out_dir(spec, out_dir)
    pool = Executor(executor, workers, scheduler)   # checks the options; starts nothing yet
    if dry_run:
        report = runner.status(spec, out, force=force)
        _print_status(report, as_json)
        return
    with pool as ex:
        report = runner.run(spec, out, ex, force=force, progress=_progress_factory(),
                            wait=not no_wait)
    # The summary beside the PDF, whether the report ran now or was reused.
    summary = read_summary(report.report_path) if report.report_path else None
    if as_json:
        doc = report.to_dict()
        doc["verdict"] = summary["verdict"] if summary else None
        doc["verdict_line"] = verdict_line(summary) if summary else None
        click.echo(json.dumps(doc, indent=1))
    else:
        say(_table(report, verbosity() > 0))
        if summary is not None:
            say(f"report: {report.report_path}")
            click.echo(f"verdict: {verdict_line(summary)}")  # with -q too
    if report.failures:
        names = ", ".join(it.id for it in report.failures)
        raise PipelineFailed(f"{counted(len(report.failures), 'item')} failed or "
                             f"{'was' if len(report.failures) == 1 else 'were'} skipped: {names}")
    if strict and summary is not None and not all_passed(summary):
        raise SystemExit(1)


@click.command()
@common_options
@_pipeline_arg
@_out_opt
@_report_opt
@click.option("--json", "as_json", is_flag=True, help="Print as JSON.")
def status(pipeline, out_dir, report_file, as_json):
    """Say, for each stage item of a pipeline's run, whether it would run and why.

    The run is the one in --out-dir (default out/<pipeline name>); its report is the one that
    run builds (give the same --report as the run, if it had one).

    \b
    Examples:
      momsafe status
      momsafe status --out-dir out/other
      momsafe status pipelines/lindex_velocity_sweep.toml --json
    """

    from momsafe_cli.pipeline import runner

    spec = _load(pipeline, report_file)
    report = runner.status(spec, _out_dir(spec, out_dir))
    _print_status(report, as_json)
