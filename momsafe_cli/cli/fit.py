"""``momsafe fit``: fit the 5-element tissue model per subject and write fit.json."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import common_options, out_dir_option, progress_bar, say
from momsafe_cli.wording import counted


def _table(doc: dict) -> str:
    lines = [f"subject {doc['subject']}  model {doc['model']}  trials {doc['n_trials']}  "
             f"RMSE {doc['rmse_N']:.4f} N  R^2 {doc['r2']:.5f}  "
             f"residual lag-1 autocorr {doc['residual_autocorr_lag1']:.2f}"]
    truth = doc.get("truth")
    head = f"  {'param':<7} {'value':>11} {'95% CI low':>11} {'95% CI high':>11}  {'unit':<7}"
    if truth:
        head += f" {'truth':>11} {'err %':>7}"
    lines.append(head)
    for name, p in doc["params"].items():
        row = (f"  {name:<7} {p['value']:>11.5g} {p['ci95'][0]:>11.5g} {p['ci95'][1]:>11.5g}  "
               f"{p['unit']:<7}")
        if truth:
            err = 100.0 * (p["value"] / truth[name] - 1.0)
            row += f" {truth[name]:>11.5g} {err:>+7.2f}"
        lines.append(row)
    lines.append(f"  CI: {doc['ci_method']}")
    for w in doc["warnings"]:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)


@click.command()
@common_options
@click.argument("path", type=click.Path(exists=True))
@out_dir_option("Write DIR/<subject>/fit.json [default: fits/ beside a store, else out/fits].")
@click.option("--model", type=click.Choice(["ode", "closed-form"]), default="ode",
              show_default=True, help="Rate form (any history) or the paper's closed form.")
@click.option("--bootstrap", "n_bootstrap", type=click.IntRange(min=0), default=0,
              show_default=True, help="Bootstrap refits for the CIs (0: ESS-corrected Jacobian).")
@click.option("--bootstrap-method", type=click.Choice(["blocks", "trials"]), default="blocks",
              show_default=True, help="Resample residual blocks or whole trials.")
@click.option("--seed", type=int, default=0, show_default=True, help="Bootstrap seed.")
@click.option("--decimate", type=click.IntRange(min=1), default=1, show_default=True,
              help="Use every N-th sample in the residual (model still integrated at full rate).")
@click.option("--max-evals", "max_nfev", type=click.IntRange(min=1), default=None,
              help="Cap on model evaluations; a fit that hits it fails (exit 3).")
@click.option("--json", "as_json", is_flag=True,
              help="Print fit.json to stdout (a list for a tree).")
@click.option("--no-write", is_flag=True, help="Fit and print only; write no files.")
@click.option("--force", is_flag=True,
              help="Replace a fit.json momsafe did not write (refused otherwise).")
def fit(path, out_dir, model, n_bootstrap, bootstrap_method, seed, decimate, max_nfev, as_json,
        no_write, force):
    """Fit the nonlinear 5-element tissue model to every subject under PATH.

    PATH is a subject folder, a raw tree or a store from `momsafe ingest`.  One global fit per
    subject (shared parameters over all trials) plus per-trial fits; 95 % CIs, RMSE, R^2,
    residual autocorrelation and warnings for poorly identified parameters.

    \b
    Examples:
      momsafe fit out/store.h5 --out-dir out/fits
      momsafe fit data/raw/S01 --json
      momsafe fit data/raw --bootstrap 100 --out-dir out/fits
    """
    import json

    from momsafe_cli.stages.fit import fit as fit_stage

    def bar(items):
        return progress_bar(items, desc="fit", unit="subject")

    report = fit_stage(path, out_dir, model=model, n_bootstrap=n_bootstrap,
                     bootstrap_method=bootstrap_method, seed=seed, max_nfev=max_nfev,
                     decimate=decimate, write=not no_write, progress=bar, force=force)
    docs = [json.loads(r.to_json()) for r in report.results]
    from momsafe_cli.rawdata import is_subject_dir

    if as_json:
        single = is_subject_dir(path) and len(docs) == 1
        click.echo(json.dumps(docs[0] if single else docs, indent=2))
    else:
        for doc in docs:
            say(_table(doc))
        if report.written:
            say(f"wrote {counted(len(report.results), 'fit.json file')}")
    for line in report.failure_lines():
        click.echo(line, err=True)
    report.raise_for_failures("fit")
