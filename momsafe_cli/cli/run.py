"""``momsafe run`` and ``momsafe status``: batch pipelines over subjects and sweep points."""

from __future__ import annotations

import contextlib

import click

DEFAULT_PIPELINE = "pipelines/upper_arm_validation.toml"

_pipeline_arg = click.argument("pipeline", required=False, default=DEFAULT_PIPELINE,
                               type=click.Path(dir_okay=False))
_out_opt = click.option("-o", "--out", "out", type=click.Path(file_okay=False), default=None,
                        help="Output directory [default: out/<pipeline name>].")


def _out_dir(spec, out):
    return out or spec.default_out


def _table(report, verbose: bool) -> str:
    lines = []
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
    lines = [f"{'item':<34} {'status':<11} reason"]
    for it in report.items:
        lines.append(f"{it.id:<34} {it.status:<11} {it.decision.reason}")
    n = sum(1 for it in report.items if it.decision.run)
    lines.append(f"{n} of {len(report.items)} items would run")
    return "\n".join(lines)


def _progress_factory():
    from tqdm import tqdm

    @contextlib.contextmanager
    def progress(stage, total):
        with tqdm(total=total, desc=f"{stage:<9}", unit="item", leave=False,
                  disable=None) as bar:
            yield bar

    return progress


@click.command()
@_pipeline_arg
@_out_opt
@click.option("--workers", type=int, default=1, show_default=True,
              help="Worker processes (local) or Dask workers (local cluster).")
@click.option("--executor", type=click.Choice(["local", "dask"]), default="local",
              show_default=True, help="Where the independent items run.")
@click.option("--scheduler", default=None,
              help="Dask scheduler address (with --executor dask; default: a local cluster).")
@click.option("--force", is_flag=True, help="Recompute every stage.")
@click.option("--dry-run", is_flag=True, help="Say what would run and why; run nothing.")
@click.option("--json", "as_json", is_flag=True, help="Print the run record as JSON.")
@click.pass_context
def run(ctx, pipeline, out, workers, executor, scheduler, force, dry_run, as_json):
    """Run a pipeline: ingest, fit, criteria, simulate (and sweep), report.

    Stages whose inputs, options and momsafe version are unchanged are reused; every rerun
    says why.  A failing subject or sweep point does not stop the others: the run ends with
    the list of failures and exit code 1.  Killed runs resume where they stopped.

    \b
    Examples:
      momsafe run                                   # pipelines/upper_arm_validation.toml
      momsafe run pipelines/lindex_velocity_sweep.toml --workers 2
      momsafe run --dry-run
      momsafe run --executor dask --scheduler tcp://scheduler.example.org:8786
    """
    import json

    from momsafe_cli.errors import PipelineFailed
    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.executor import Executor
    from momsafe_cli.pipeline.spec import load_spec

    spec = load_spec(pipeline)
    out_dir = _out_dir(spec, out)
    if dry_run:
        report = runner.status(spec, out_dir, force=force)
        click.echo(json.dumps(report.to_dict(), indent=1) if as_json else _status_table(report))
        return
    with Executor(executor, workers, scheduler) as ex:
        report = runner.run(spec, out_dir, ex, force=force, progress=_progress_factory())
    verbose = ctx.find_root().params.get("verbose", 0) > 0
    click.echo(json.dumps(report.to_dict(), indent=1) if as_json else _table(report, verbose))
    if report.report_path and report.report_path.exists() and not as_json:
        click.echo(f"report: {report.report_path}")
    if report.failures:
        names = ", ".join(it.id for it in report.failures)
        raise PipelineFailed(f"{len(report.failures)} item(s) failed or were skipped: {names}")


@click.command()
@_pipeline_arg
@_out_opt
@click.option("--json", "as_json", is_flag=True, help="Print as JSON.")
def status(pipeline, out, as_json):
    """Say, for each stage item of a pipeline, whether it would run and why.

    \b
    Examples:
      momsafe status
      momsafe status pipelines/lindex_velocity_sweep.toml --json
    """
    import json

    from momsafe_cli.pipeline import runner
    from momsafe_cli.pipeline.spec import load_spec

    spec = load_spec(pipeline)
    report = runner.status(spec, _out_dir(spec, out))
    click.echo(json.dumps(report.to_dict(), indent=1) if as_json else _status_table(report))
