"""``momsafe synth``: write synthetic compression/force logs in the canonical raw format."""

from __future__ import annotations

import click

from momsafe_cli.cli.options import common_options, renamed, say
from momsafe_cli.wording import counted


@click.command()
@common_options
@click.option("--out-dir", "out_dir", type=click.Path(file_okay=False), default=None,
              metavar="DIR", help="Folder to write the subjects into (required).")
@renamed(click.argument("old_out", metavar="[OUT]", required=False,
                        type=click.Path(file_okay=False)),
         "old_out", old="the positional OUT", new="--out-dir DIR", dest="out_dir")
@click.option("--subjects", "n_subjects", type=click.IntRange(min=1), default=6, show_default=True,
              help="Number of subjects.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Random seed (output is deterministic from it).")
@click.option("--trials", "n_trials", type=click.IntRange(min=1), default=3, show_default=True,
              help="Trials per subject.")
@click.option("--rate", "rate_hz", type=click.FloatRange(1000, 2000), default=1000.0,
              show_default=True, help="Sampling rate [Hz].")
@click.option("--hold", "hold_s", type=click.FloatRange(min=6.0), default=6.0, show_default=True,
              help="Minimum hold duration [s] (each trial draws from [hold, hold + 0.5]).")
@click.option("--json", "as_json", is_flag=True, help="Print a JSON summary.")
def synth(out_dir, n_subjects, seed, n_trials, rate_hz, hold_s, as_json):
    """Write synthetic subjects (rate-form model + bias + noise, truth in subject.toml).

    Parameters are spread log-normally (15 %) around the paper's Table I; each trial is a
    250 mm/s ramp to 32 mm with a hold, an approach and a retraction.  (The folder used to be
    the positional OUT; it is still accepted in this release, with a warning.)

    \b
    Example (the bundled data set):
      momsafe synth --out-dir data/raw --subjects 6 --seed 2026
    """
    import json

    from momsafe_cli.tissue.synth import SynthConfig, write_synth

    if out_dir is None:
        raise click.UsageError("give the folder to write: --out-dir DIR")
    out = out_dir
    cfg = SynthConfig(n_trials=n_trials, rate_hz=rate_hz, hold_s=(hold_s, hold_s + 0.5))
    cmd = f"momsafe synth --out-dir {out} --subjects {n_subjects} --seed {seed}"
    if n_trials != 3:
        cmd += f" --trials {n_trials}"
    if rate_hz != 1000.0:
        cmd += f" --rate {rate_hz:g}"
    if hold_s != 6.0:
        cmd += f" --hold {hold_s:g}"
    folders = write_synth(out, n_subjects, seed, cfg, command=cmd)
    if as_json:
        click.echo(json.dumps({"out": str(out), "subjects": [f.name for f in folders],
                               "seed": seed, "trials_per_subject": n_trials}))
    else:
        say(f"wrote {counted(len(folders), 'synthetic subject')} x "
            f"{counted(n_trials, 'trial')} to {out}")
