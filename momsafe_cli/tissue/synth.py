"""Synthetic compression/force logs in the canonical raw format (docs/model.md §1.4).

Each subject gets parameters spread log-normally around Table I; each trial is a ramp-hold
indentation: rest, approach at the test velocity, ramp to the target compression, a hold of at
least 6 s, a retraction at the same velocity and a rest.  The force is the rate-form model
(docs/model.md §1) integrated on a grid ``oversample`` times finer than the logged rate and sampled
at the logged rate with a random sub-sample contact instant (so the fit never sees its own
discretisation), plus a constant sensor bias and AR(1) load-cell noise (anti-alias filtered).
The true parameters are written to ``[truth]``.  Deterministic from the seed: subject ``i`` of
seed ``s`` uses ``numpy.random.default_rng([s, i])``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from momsafe_cli.atomic import write_bytes_atomic
from momsafe_cli.errors import InputError
from momsafe_cli.tissue.model import PARAM_NAMES, TABLE_I, TissueParams, rate_form_force


@dataclass(frozen=True)
class SynthConfig:
    """Protocol and sensor settings of the synthetic trials.

    Parameters
    ----------
    n_trials : int
        Trials per subject [-].
    velocity_mm_s : float
        Approach, ramp and retraction speed [mm/s].
    max_compression_mm : float
        Target compression [mm].
    hold_s : tuple of float
        Range of hold durations [s] (lower bound >= 6 s).
    rate_hz : float
        Logged sampling rate [Hz] (1–2 kHz for a load cell).
    noise_N : tuple of float
        Range of the noise standard deviation [N].
    noise_ar1 : tuple of float
        Range of the noise lag-1 autocorrelation [-].
    bias_N : float
        Sensor bias drawn uniformly in ±bias_N [N].
    spread : float
        Log-normal standard deviation of each parameter around Table I [-].
    approach_mm : float
        Start of the approach, before skin contact [mm].
    rest_s : float
        Rest before the approach and after the retraction [s].
    oversample : int
        Integration grid refinement over the logged rate [-].
    """

    n_trials: int = 3
    velocity_mm_s: float = 250.0
    max_compression_mm: float = 32.0
    hold_s: tuple = (6.0, 6.5)
    rate_hz: float = 1000.0
    noise_N: tuple = (0.05, 0.15)
    noise_ar1: tuple = (0.3, 0.6)
    bias_N: float = 0.8
    spread: float = 0.15
    approach_mm: float = 20.0
    rest_s: float = 0.25
    oversample: int = 8


def synth_params(rng: np.random.Generator, spread: float = 0.15) -> TissueParams:
    """Table I with each parameter multiplied by exp(N(0, spread²)) [Table I units]."""
    return TissueParams.from_array(TABLE_I.as_array() * np.exp(rng.normal(0.0, spread, 5)))


def synth_trial(params: TissueParams, rng: np.random.Generator, cfg: SynthConfig = SynthConfig(),
                *, noise_N: float = 0.1, ar1: float = 0.4, bias_N: float = 0.0,
                hold_s: float = 6.0):
    """One synthetic ramp-hold trial.

    Parameters
    ----------
    params : TissueParams
        True parameters [N/mm^3, N/mm^4, N/mm^4, N*s/mm, N*s/mm].
    rng : numpy.random.Generator
        Random source (noise and sub-sample timing).
    cfg : SynthConfig
        Protocol and sensor settings.
    noise_N : float
        Noise standard deviation [N].
    ar1 : float
        Noise lag-1 autocorrelation [-].
    bias_N : float
        Sensor bias added to every sample [N].
    hold_s : float
        Hold duration [s].

    Returns
    -------
    t, position, force : numpy.ndarray
        Time [s], impactor position (0 at contact, increasing into the tissue) [mm] and
        measured force [N].
    """
    v, xmax = cfg.velocity_mm_s, cfg.max_compression_mm
    fs = cfg.rate_hz
    t_contact = cfg.rest_s + cfg.approach_mm / v + rng.uniform(0.0, 1.0) / fs
    t_hold = t_contact + xmax / v
    t_retract = t_hold + hold_s
    t_out = t_retract + (xmax + cfg.approach_mm) / v
    t_end = t_out + cfg.rest_s
    knots_t = [0.0, t_contact - cfg.approach_mm / v, t_contact, t_hold, t_retract, t_out, t_end]
    knots_x = [-cfg.approach_mm, -cfg.approach_mm, 0.0, xmax, xmax, -cfg.approach_mm,
               -cfg.approach_mm]
    n = int(np.floor(t_end * fs)) + 1
    t = np.arange(n) / fs
    fine = np.arange((n - 1) * cfg.oversample + 1) / (fs * cfg.oversample)
    pos_fine = np.interp(fine, knots_t, knots_x)
    force_fine = rate_form_force(fine, pos_fine, params)
    pos = pos_fine[:: cfg.oversample]
    clean = force_fine[:: cfg.oversample]
    e = np.empty(n)
    w = rng.normal(0.0, noise_N, n)
    e[0] = w[0]
    scale = np.sqrt(1.0 - ar1 ** 2)
    for i in range(1, n):
        e[i] = ar1 * e[i - 1] + scale * w[i]
    return t, pos, clean + bias_N + e


def trial_csv_bytes(t, pos, force) -> bytes:
    """Canonical CSV (``time_s,position_mm,force_N``) with fixed formats."""
    lines = ["time_s,position_mm,force_N"]
    lines += [f"{a:.6f},{b:.4f},{c:.4f}" for a, b, c in zip(t, pos, force)]
    return ("\n".join(lines) + "\n").encode()


def subject_toml_text(subject_id: str, params: TissueParams, cfg: SynthConfig, seed: int,
                      index: int, sensor: dict) -> str:
    """subject.toml for a synthetic subject, with the true parameters in ``[truth]``."""
    truth = "\n".join(f"{n} = {getattr(params, n)!r}" for n in PARAM_NAMES)
    return (
        f'# SYNTHETIC subject generated by `momsafe synth` (seed {seed}, subject index {index}).\n'
        f'# Not measured data: the force is the rate-form tissue model plus bias and noise.\n'
        f'subject_id = "{subject_id}"\n'
        f'body_region = "upper_arm_elbow"\n'
        f'synthetic = true\n\n'
        f'[protocol]\n'
        f'velocity_mm_s = {cfg.velocity_mm_s!r}\n'
        f'max_compression_mm = {cfg.max_compression_mm!r}\n'
        f'contact_position_mm = 0.0\n'
        f'hold_s = {sensor["hold_min_s"]!r}\n\n'
        f'[sensor]\n'
        f'rate_hz = {cfg.rate_hz!r}\n'
        f'noise_N = {sensor["noise_N"]!r}\n'
        f'noise_ar1 = {sensor["ar1"]!r}\n'
        f'bias_N = {sensor["bias_N"]!r}\n\n'
        f'[truth]\n{truth}\n')


#: The raw format's summary in the generated README (the full guide is docs/data.md).
README_FORMAT = """
## The format, and your own data

Each subject folder holds a `subject.toml` and one file per trial (`T1.csv`, ...; the trial name
is the file stem) with the header `time_s,position_mm,force_N`: time [s], impactor position [mm]
(increasing into the tissue, 0 at skin contact) and the load cell's compressive force [N], bias
included.  `subject.toml`:

| table | keys |
|---|---|
| top level | `subject_id`, `body_region` (an ISO/TS 15066 region), `synthetic`, `notes`, `description` |
| `[protocol]` | `velocity_mm_s`, `max_compression_mm` (required; each trial must agree within 20 %), `contact_position_mm` (default 0), `hold_s` (the shortest hold: each trial's, as found, must last at least 80 % of it), `tared` (force zeroed before the test: no bias estimated) |
| `[trials.<name>]` | any `[protocol]` key for one trial, e.g. a second depth |
| `[columns]` | how a lab's own export is written: `time`, `position`, `force` (header names in any language, or 0-based indices), `time_unit`, `position_unit`, `force_unit`, `position_sign`, `force_sign`, `encoding`, `delimiter`, `decimal`, `units_row` |
| `[sensor]` | `rate_hz` (checked against the files), `noise_N`, `noise_ar1`, `bias_N` |
| `[truth]` | synthetic data only: `gamma1`, `gamma2`, `gamma3`, `c2`, `c3` |

Testing-machine exports (legacy encodings, units rows, decimal commas, tared force, `.xlsx`)
are read as they are: docs/data.md has a worked example, every key and the errors one meets.
`momsafe ingest FOLDER --check` says what it detects in each file.
"""


def _check_out(out: Path) -> None:
    """Refuse to overwrite real (non-synthetic) subjects."""
    if not out.exists():
        return
    if not out.is_dir():
        raise InputError("output exists and is not a directory", path=out)
    if (out / "subject.toml").exists():
        raise InputError("is a subject folder; give the raw tree that should hold the "
                         "synthetic subjects (e.g. its parent)", path=out)
    for toml in out.glob("*/subject.toml"):
        text = toml.read_text(encoding="utf-8", errors="replace")
        if "synthetic = true" not in text:
            raise InputError("refusing to overwrite a subject that is not synthetic", path=toml)


def write_synth(out, n_subjects: int = 6, seed: int = 0, cfg: SynthConfig = SynthConfig(),
                command: str | None = None, progress=None) -> list[Path]:
    """Write ``n_subjects`` synthetic subjects in the canonical raw format.

    Parameters
    ----------
    out : path-like
        Output raw tree; ``<out>/S01/subject.toml``, ``<out>/S01/T1.csv``, ...
    n_subjects : int
        Number of subjects [-].
    seed : int
        Random seed (subject i uses ``default_rng([seed, i])``).
    cfg : SynthConfig
        Protocol and sensor settings.
    command : str, optional
        The command line recorded in ``<out>/README.md``.
    progress : callable, optional
        Called with each finished subject id.

    Returns
    -------
    list of Path
        Subject folders written.
    """
    if n_subjects < 1:
        raise InputError("--subjects must be >= 1")
    if cfg.hold_s[0] < 6.0:
        raise InputError("hold must be at least 6 s")
    if not 1000.0 <= cfg.rate_hz <= 2000.0:
        raise InputError("sampling rate must be within 1–2 kHz (a load cell)")
    out = Path(out)
    _check_out(out)
    written = []
    rows = []
    for i in range(n_subjects):
        sid = f"S{i + 1:02d}"
        rng = np.random.default_rng([seed, i])
        params = synth_params(rng, cfg.spread)
        sensor = {"noise_N": float(rng.uniform(*cfg.noise_N)),
                  "ar1": float(rng.uniform(*cfg.noise_ar1)),
                  "bias_N": float(rng.uniform(-cfg.bias_N, cfg.bias_N))}
        holds = rng.uniform(cfg.hold_s[0], cfg.hold_s[1], cfg.n_trials)
        sensor["hold_min_s"] = float(np.round(holds.min(), 3))
        folder = out / sid
        for k in range(cfg.n_trials):
            t, pos, force = synth_trial(params, rng, cfg, noise_N=sensor["noise_N"],
                                        ar1=sensor["ar1"], bias_N=sensor["bias_N"],
                                        hold_s=float(holds[k]))
            write_bytes_atomic(folder / f"T{k + 1}.csv", trial_csv_bytes(t, pos, force),
                               allow_raw=True)
        write_bytes_atomic(folder / "subject.toml",
                           subject_toml_text(sid, params, cfg, seed, i, sensor).encode(),
                           allow_raw=True)
        written.append(folder)
        rows.append(f"| {sid} | " + " | ".join(f"{getattr(params, n):.4g}" for n in PARAM_NAMES)
                    + f" | {sensor['noise_N']:.3f} | {sensor['bias_N']:+.3f} |")
        if progress is not None:
            progress(sid)
    cmd = command or f"momsafe synth --out-dir {out} --subjects {n_subjects} --seed {seed}"
    readme = (
        "# Synthetic raw data (not measurements)\n\n"
        "Every subject here is **synthetic**: generated by the rate-form tissue model "
        "(docs/model.md) with parameters spread around the paper's Table I, plus a sensor bias "
        "and AR(1) load-cell noise. Each `subject.toml` says `synthetic = true` and holds the "
        "true parameters in `[truth]`.\n\n"
        f"Regenerate (deterministic) with:\n\n    {cmd}\n\n"
        f"Protocol: {cfg.n_trials} trials per subject, {cfg.velocity_mm_s:g} mm/s to "
        f"{cfg.max_compression_mm:g} mm, hold {cfg.hold_s[0]:g}–{cfg.hold_s[1]:g} s, approach "
        f"from −{cfg.approach_mm:g} mm, retraction, {cfg.rate_hz:g} Hz.\n\n"
        "| subject | gamma1 [N/mm^3] | gamma2 [N/mm^4] | gamma3 [N/mm^4] | c2 [N*s/mm] | "
        "c3 [N*s/mm] | noise [N] | bias [N] |\n|---|---|---|---|---|---|---|---|\n"
        + "\n".join(rows) + "\n" + README_FORMAT)
    write_bytes_atomic(out / "README.md", readme.encode(), allow_raw=True)
    return written
