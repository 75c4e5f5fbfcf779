"""``momsafe report``: the validation report (PDF + summary.json + summary.csv) of a run."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import common_options, say
from momsafe_cli.wording import counted


@click.command()
@common_options
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              metavar="FILE",
              help="PDF to write [default: RUN_DIR/<pipeline name>.pdf, the file `momsafe run` "
                   "writes]; NAME.summary.json and NAME.summary.csv go beside it.")
@click.option("--title", default=None, help="Cover title [default: momsafe validation report].")
@click.option("--json", "as_json", is_flag=True, help="Print the summary (summary.json).")
@click.option("--strict", is_flag=True,
              help="Exit 1 when any check fails (default: exit 0 and print the verdict).")
@click.option("--force", is_flag=True,
              help="Replace the PDF or its summary files even if momsafe did not write them.")
def report(run_dir, out, title, as_json, strict, force):
    """Build the validation report of RUN_DIR (the outputs of ingest, fit, criteria, simulate).

    One PDF: cover, verdict table, tissue fits against Table I and the truth, the criterion,
    the closed loop (paper Fig. 7 style), observer validation against the true momentum and
    eq. 16, the strategy comparison and the full configuration.  A check that fails is shown
    as failed; the exit code is 0 unless --strict is given.  The PDF goes inside RUN_DIR,
    named after the pipeline that made it (RUN_DIR/pipeline.json; RUN_DIR's own name when the
    stages were run one by one), unless -o says otherwise.

    \b
    Examples:
      momsafe run pipelines/upper_arm_validation.toml --out-dir out/upper_arm_validation
      momsafe report out/upper_arm_validation    # out/upper_arm_validation/upper_arm_validation.pdf
      momsafe report out/upper_arm_validation -o reports/uav.pdf --json
      momsafe report out/upper_arm_validation --strict   # exit 1 if a check fails
    """
    import json
    import logging

    from momsafe_cli.cli.verdict import all_passed, verdict_line
    from momsafe_cli.layout import default_report_path, report_summary_paths
    from momsafe_cli.owned import refuse_foreign
    from momsafe_cli.report import build_report

    log = logging.getLogger(__name__)
    if out is None:
        out = str(default_report_path(run_dir))
    refuse_foreign([out, *report_summary_paths(out)], force)   # before reading the run
    log.info("report: reading the run in %s", run_dir)
    summary = build_report(run_dir, out, title=title, progress=_page_bar())
    o = summary["outputs"]
    log.info("report: %s, %s; wrote %s, %s and %s in %.1f s",
             counted(len(summary["subjects"]), "subject"),
             counted(len(summary["checks"]), "check"), o["pdf"], o["summary_json"],
             o["summary_csv"], summary["render_s"])
    if as_json:
        doc = {k: x for k, x in summary.items() if k not in ("outputs", "render_s")}
        click.echo(json.dumps(doc, indent=2, ensure_ascii=False))
    else:
        say(f"report written to {o['pdf']} ({counted(len(summary['pages']), 'page')}, "
            f"{summary['render_s']:.1f} s); numbers in {o['summary_json']} and "
            f"{o['summary_csv']}")
        click.echo(f"verdict: {verdict_line(summary)}")
    if strict and not all_passed(summary):
        raise SystemExit(1)


def _page_bar():
    """A progress bar of the pages drawn (on a terminal; none with -q)."""
    import contextlib

    from momsafe_cli.cli.options import progress_bar
    from momsafe_cli.report.progress import PageProgress

    @contextlib.contextmanager
    def bar(name, total):
        with progress_bar(total=total, desc=name, unit="page") as b:
            yield b

    return PageProgress(bar)

