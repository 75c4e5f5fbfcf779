"""Universal-testing-machine exports written by the project from the synthetic model.

Not anyone's data: the force is the rate-form tissue model (:func:`synth_trial`) with known
parameters, written the way a testing machine's software exports a ramp-and-hold test: a legacy
encoding, header names in the lab's language, a units row or units in the header, quoted numbers
or a decimal comma, 50 Hz over a 30-minute hold, and a force channel tared before the test (the
first sample is already at contact, the force there is only noise).

Two export styles, between them every ``[columns]`` option:

* ``"gbk"``: GBK, Chinese headers with an extra strain column, a units row ``(s),(mm),(N),(%)``,
  quoted numbers, comma-delimited (sniffed).  Columns by name; units from the units row (the
  position's also declared, agreeing).
* ``"semicolon"``: Latin-1, German headers with units in brackets, ``;`` and a decimal comma,
  time in ms, force in kN and negative in compression, position decreasing into the tissue, no
  units row.  Columns by index and by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from momsafe_cli.tissue.model import PARAM_NAMES, TissueParams, rate_form_force
from momsafe_cli.tissue.synth import SynthConfig, synth_params, synth_trial

RATE_HZ = 50.0
VELOCITY_MM_S = 10.0
HOLD_S = 1800.0
NOISE_N = 0.03


@dataclass
class LabTrial:
    """One exported trial: name, true compression history and force."""

    name: str
    t: np.ndarray         # [s]
    position: np.ndarray  # [mm], 0 at contact, increasing into the tissue
    force: np.ndarray     # [N], tared (no bias)
    depth_mm: float


def lab_trials(params: TissueParams, seed: int, depths=(32.0, 40.0), hold_s: float = HOLD_S,
               velocity: float = VELOCITY_MM_S, rate_hz: float = RATE_HZ,
               noise_N: float = NOISE_N) -> list[LabTrial]:
    """Tared ramp-and-hold trials at ``depths`` [mm]: the machine starts at contact (no approach,
    no rest), ramps at ``velocity`` [mm/s], holds ``hold_s`` [s] and returns."""
    rng = np.random.default_rng(seed)
    out = []
    for depth in depths:
        cfg = SynthConfig(velocity_mm_s=velocity, max_compression_mm=depth, rate_hz=rate_hz,
                          approach_mm=0.0, rest_s=0.0)
        t, pos, force = synth_trial(params, rng, cfg, noise_N=noise_N, ar1=0.3, bias_N=0.0,
                                    hold_s=hold_s)
        pos = pos + 0.0  # no "-0.0000" at the start (the approach knot is -0.0)
        out.append(LabTrial(f"relax_{depth:g}mm", t, pos, force, depth))
    return out


@dataclass(frozen=True)
class Motion:
    """How a displacement-controlled machine moves the crosshead (all optional defects off).

    Parameters
    ----------
    overshoot : float
        The ramp runs past the target depth by this fraction of it, then the controller
        settles back [-] (0.017: 40.71 mm for a 40 mm target).
    settle_s : float
        Time constant of the settling back to the target [s].
    creep_mm : float
        Drift of the held position over the hold (machine compliance as the force relaxes),
        approached with a 300 s time constant [mm]; negative: back out of the tissue.
    hold : bool
        False: a load-unload test, unloading at the peak (no hold).
    retract_mm_s : float or None
        Retraction speed [mm/s] (None: the ramp's).
    """

    overshoot: float = 0.0
    settle_s: float = 2.5
    creep_mm: float = 0.0
    hold: bool = True
    retract_mm_s: float | None = None


def machine_position(t, depth: float, velocity: float, hold_s: float, motion: Motion):
    """Crosshead position [mm] at times ``t`` [s]: ramp from contact at ``velocity``
    [mm/s] to ``depth`` (1 + overshoot) [mm], settling to ``depth`` and creeping over a hold of
    ``hold_s`` [s] (none without ``motion.hold``), retraction to contact."""
    t = np.asarray(t, float)
    top = depth * (1.0 + motion.overshoot)
    t_peak = top / velocity
    hold = hold_s if motion.hold else 0.0
    t_ret = t_peak + hold
    after = np.maximum(t - t_peak, 0.0)
    held = (depth + (top - depth) * np.exp(-after / motion.settle_s)
            + motion.creep_mm * -np.expm1(-after / 300.0))
    level = (depth + (top - depth) * math.exp(-hold / motion.settle_s)
             + motion.creep_mm * -math.expm1(-hold / 300.0))
    v_ret = motion.retract_mm_s or velocity
    out = np.where(t <= t_peak, velocity * t, held)
    return np.where(t > t_ret, np.maximum(level - v_ret * (t - t_ret), 0.0), out), \
        t_ret + level / v_ret


def machine_trial(params: TissueParams, rng, depth: float, motion: Motion,
                  hold_s: float = HOLD_S, velocity: float = VELOCITY_MM_S,
                  rate_hz: float = RATE_HZ, noise_N: float = NOISE_N,
                  oversample: int = 4) -> LabTrial:
    """A tared trial of a displacement-controlled machine moving as ``motion`` says; the force
    is the rate form integrated on a grid ``oversample`` times finer than the log."""
    _, t_end = machine_position(np.zeros(1), depth, velocity, hold_s, motion)
    n = int(np.floor(t_end * rate_hz)) + 1
    fine = np.arange((n - 1) * oversample + 1) / (rate_hz * oversample)
    pos_fine, _ = machine_position(fine, depth, velocity, hold_s, motion)
    force = rate_form_force(fine, pos_fine, params)[::oversample]
    e = np.empty(n)
    w = rng.normal(0.0, noise_N, n)
    e[0] = w[0]
    for i in range(1, n):
        e[i] = 0.3 * e[i - 1] + math.sqrt(1.0 - 0.09) * w[i]
    return LabTrial(f"relax_{depth:g}mm", fine[::oversample], pos_fine[::oversample] + 0.0,
                    force + e, depth)


def gbk_export(tr: LabTrial) -> bytes:
    """GBK CSV: Chinese header + strain column, units row, every number quoted."""
    strain = 100.0 * tr.position / 50.0  # a 50 mm thick sample [%]
    lines = ["时间,位移,力,应变", "(s),(mm),(N),(%)"]
    lines += [f'"{a:.2f}","{b:.4f}","{c:.4f}","{d:.3f}"'
              for a, b, c, d in zip(tr.t, tr.position, tr.force, strain)]
    return ("\r\n".join(lines) + "\r\n").encode("gbk")


def semicolon_export(tr: LabTrial) -> bytes:
    """Latin-1 CSV: ``;``, decimal comma, ms, kN negative in compression, position negative."""
    lines = ["Zeit [ms];Verlängerung [mm];Kraft [kN]"]
    lines += [f"{a * 1e3:.1f};{-b:.4f};{-c * 1e-3:.7f}".replace(".", ",")
              for a, b, c in zip(tr.t, tr.position, tr.force)]
    return ("\n".join(lines) + "\n").encode("latin-1")


COLUMNS = {
    "gbk": ('[columns]\ntime = "时间"\nposition = "位移"\nforce = "力"\nencoding = "gbk"\n'
            'position_unit = "mm"\n'),
    "semicolon": ('[columns]\ntime = 0\nposition = "Verlängerung"\nforce = 2\n'
                  'time_unit = "ms"\nforce_unit = "kN"\nposition_sign = -1\nforce_sign = -1\n'
                  'encoding = "latin-1"\n'
                  'delimiter = ";"\ndecimal = ","\nunits_row = false\n'),
}
EXPORTS = {"gbk": gbk_export, "semicolon": semicolon_export}


def write_lab_subject(folder, style: str, seed: int = 1, depths=(32.0, 40.0),
                      hold_s: float = HOLD_S, subject_id: str | None = None,
                      motion: Motion | None = None, protocol_extra: str = "") -> TissueParams:
    """A subject folder of ``style`` exports (one trial per depth); returns the true parameters.

    The first depth is the subject's ``max_compression_mm``; every other trial overrides it in
    ``[trials.<name>]``.  With ``motion``, the machine moves as it says (:func:`machine_trial`);
    ``protocol_extra`` is appended to ``[protocol]`` (``"hold_s = 1800.0\n"``).
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    params = synth_params(np.random.default_rng([seed, 99]))
    if motion is None:
        trials = lab_trials(params, seed, depths, hold_s)
    else:
        rng = np.random.default_rng(seed)
        trials = [machine_trial(params, rng, d, motion, hold_s) for d in depths]
    for tr in trials:
        (folder / f"{tr.name}.csv").write_bytes(EXPORTS[style](tr))
    overrides = "".join(f"\n[trials.{tr.name}]\nmax_compression_mm = {tr.depth_mm!r}\n"
                        for tr in trials[1:])
    truth = "\n".join(f"{n} = {getattr(params, n)!r}" for n in PARAM_NAMES)
    toml = (f'# Written by the test suite from the synthetic model ({style} export style).\n'
            f'subject_id = "{subject_id or "LAB_" + style.upper()}"\n'
            'body_region = "upper_arm_elbow"\nsynthetic = true\n\n'
            f'[protocol]\nvelocity_mm_s = {VELOCITY_MM_S!r}\n'
            f'max_compression_mm = {depths[0]!r}\ntared = true\n{protocol_extra}\n'
            f'[sensor]\nrate_hz = {RATE_HZ!r}\n\n'
            f'{COLUMNS[style]}{overrides}\n[truth]\n{truth}\n')
    (folder / "subject.toml").write_text(toml, encoding="utf-8")
    return params
