"""``momsafe report``: the validation report (PDF + summary.json + summary.csv) of a run."""

from __future__ import annotations

import click


@click.command()
@click.argument("run_dir", type=click.Path(file_okay=False))
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              help="PDF to write [default: reports/<RUN_DIR name>.pdf]; NAME.summary.json and "
                   "NAME.summary.csv go beside it.")
@click.option("--title", default=None, help="Cover title [default: momsafe validation report].")
@click.option("--json", "as_json", is_flag=True, help="Print the summary (summary.json).")
@click.option("--strict", is_flag=True,
              help="Exit 1 when any check fails (default: exit 0 and print the verdict).")
def report(run_dir, out, title, as_json, strict):
    """Build the validation report of RUN_DIR (the outputs of ingest, fit, criteria, simulate).

    One PDF: cover, verdict table, tissue fits against Table I and the truth, the criterion,
    the closed loop (paper Fig. 7 style), observer validation against the true momentum and
    eq. 16, the strategy comparison and the full configuration.  A check that fails is shown
    as failed; the exit code is 0 unless --strict is given.

    \b
    Examples:
      momsafe run pipelines/upper_arm_validation.toml -o out/upper_arm_validation
      momsafe report out/upper_arm_validation -o reports/upper_arm_validation.pdf
      momsafe report out/upper_arm_validation -o reports/uav.pdf --json
      momsafe report out/upper_arm_validation --strict   # exit 1 if a check fails
    """
    import json
    from pathlib import Path

    from momsafe_cli.report import build_report

    if out is None:
        out = str(Path("reports") / f"{Path(run_dir).resolve().name}.pdf")
    summary = build_report(run_dir, out, title=title)
    v = summary["verdict"]
    if as_json:
        doc = {k: x for k, x in summary.items() if k not in ("outputs", "render_s")}
        click.echo(json.dumps(doc, indent=2, ensure_ascii=False))
    else:
        o = summary["outputs"]
        click.echo(f"report written to {o['pdf']} ({len(summary['pages'])} pages, "
                   f"{summary['render_s']:.1f} s); numbers in {o['summary_json']} and "
                   f"{o['summary_csv']}")
        status = "all passed" if v["all_passed"] else "FAILED: " + ", ".join(v["failed_checks"])
        click.echo(f"verdict: {v['passed']} of {v['n_checks']} checks passed, {v['failed']} "
                   f"failed ({status})")
    if strict and not v["all_passed"]:
        raise SystemExit(1)
