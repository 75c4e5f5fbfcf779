"""``momsafe ingest``: validate raw compression logs and write the HDF5 store."""

from __future__ import annotations

import os

import click

from momsafe_cli.cli.options import common_options, say


@click.command()
@common_options
@click.argument("raw", type=click.Path(exists=True))
@click.option("-o", "--out", "out", type=click.Path(dir_okay=False), default=None,
              help="Store to write [default: out/store.h5].")
@click.option("--check", is_flag=True, help="Validate every trial; write nothing.")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary.")
@click.option("--template", is_flag=True,
              help="Print a subject.toml for the subject folder RAW to fill in (columns and "
                   "protocol read from its first trial file); write nothing.")
def ingest(raw, out, check, as_json, template):
    """Validate RAW (a subject folder or a tree of them) and write an HDF5 store.

    Removes each trial's sensor bias (mean of the pre-contact force), computes the
    compression and records every source file's sha256.  Re-ingesting unchanged files
    leaves the store untouched.  --check prints what was detected in each file (encoding,
    delimiter, units, sampling rate, contact, ramp velocity, depth) and, for files whose
    columns do not match subject.toml, a [columns] table that reads them (docs/data.md).

    Each trial's fit window (contact through the hold, however the machine reached it:
    an overshoot settling back, a small creep) is printed by --check with why it ends; a
    sample no machine can produce (a jump in position within one sample, a force spike
    beyond the trial's range) is an error naming its line, until subject.toml drops it
    ([trials.<name>] drop_rows).  --template prints a subject.toml to start from.

    \b
    Examples:
      momsafe ingest data/raw -o out/store.h5
      momsafe ingest data/raw --check
      momsafe ingest lab/raw/LAB01 --template > lab/raw/LAB01/subject.toml
    """
    import json

    if template:
        from momsafe_cli.errors import InputError
        from momsafe_cli.rawdata import subject_toml_template

        if not os.path.isdir(raw):
            raise InputError("--template needs a subject folder (the one holding the trial "
                             "files)", path=raw)
        click.echo(subject_toml_template(raw), nl=False)
        return

    from momsafe_cli.stages.ingest import ingest as ingest_stage

    report = ingest_stage(raw, out, check=check)
    for line in report.failure_lines():
        click.echo(line, err=True)
    n_trials = sum(len(s.trials) for s in report.subjects)
    target = str(report.written[0]) if report.written else None
    suggestions = {}
    if check:
        from momsafe_cli.rawdata import suggest_columns

        suggestions = {name: block for name, _ in report.failures
                       if (block := suggest_columns(name))}
    if as_json:
        doc = {
            "status": report.status, "store": target,
            "subjects": [{"subject": s.subject_id, "trials": [t.name for t in s.trials]}
                         for s in report.subjects],
            "failures": [{"source": name, "error": str(exc)} for name, exc in report.failures]}
        if check:  # what was detected in each file, and the [columns] that would read it
            for entry, s in zip(doc["subjects"], report.subjects):
                entry["detected"] = {t.name: t.detected for t in s.trials}
            for entry in doc["failures"]:
                entry["suggested_columns"] = suggestions.get(entry["source"])
        click.echo(json.dumps(doc))
        report.raise_for_failures("ingest")
        return
    if check:
        from momsafe_cli.rawdata import describe_trial

        for s in report.subjects:
            for t in s.trials:
                say(describe_trial(t))
        for name, block in suggestions.items():
            say(f"{name}: the files do not match its subject.toml; a [columns] table "
                f"that reads them:\n\n{block}\n")
    if check and not report.failures:
        say(f"OK: {_n(len(report.subjects), 'subject')}, {_n(n_trials, 'trial')} valid")
    elif check and report.subjects:
        say(f"{_n(len(report.subjects), 'subject')} valid, "
            f"{_n(len(report.failures), 'subject')} invalid")
    elif target:
        say(f"{report.status}: {target} ({_n(len(report.subjects), 'subject')}, "
            f"{_n(n_trials, 'trial')})")
    report.raise_for_failures("ingest")


def _n(count: int, noun: str) -> str:
    from momsafe_cli.wording import counted

    return counted(count, noun)
