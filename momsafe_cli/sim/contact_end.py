"""How a contact ended: settled, chattering, released (docs/model.md §5.6).

A pure function of the recorded contact force over the last second of a run: the kernel's
summary has the force of the last step only, which for a contact that breaks and re-makes is
one sample of a cycle (``iso-clamp`` under ``none --no-compensator`` swings 0–179 N at 55 Hz).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The stretch at the end of a run the contact's end is read from [s].
CONTACT_END_WINDOW = 1.0
#: A settled contact's force stays within this fraction of its mean over the window [-] ...
SETTLED_BAND_FRACTION = 0.05
#: ... or within this many newtons, whichever is wider [N] (the escape force: a force that
#: small is released for the outcome rules, so its drift is no unsteadiness).
SETTLED_BAND_FORCE = 0.5
#: Re-contacts (out of contact, then in) within the window that make a contact chattering [-].
CHATTER_MIN_MAKES = 2
#: Largest recording spacing the classification is made from [s]: ≥ 18 samples per period of
#: a 55 Hz chatter, and a contact interval of a few milliseconds is seen.
MAX_CLASSIFY_RECORD_DT = 1e-3
#: How a contact ended (``unresolved``: the record is too sparse to tell, see
#: :data:`MAX_CLASSIFY_RECORD_DT`; ``unsettled``: in contact throughout the window's end, never
#: breaking, but the force outside the band: still loading or relaxing, or oscillating).
CONTACT_ENDS = ("settled", "chattering", "released", "unsettled", "unresolved", "none")


def contact_end(t, force, window: float = CONTACT_END_WINDOW,
                max_record_dt: float = MAX_CLASSIFY_RECORD_DT) -> dict:
    """Classify the end of a contact from its force over the last ``window`` seconds.

    Parameters
    ----------
    t : array_like, shape (n,)
        Sample times, increasing [s].
    force : array_like, shape (n,)
        Contact force magnitude at those times [N] (0 out of contact).
    window : float
        Length of the stretch at the end that is read [s], > 0.
    max_record_dt : float
        Largest sample spacing the classification is made from [s].

    Returns
    -------
    dict
        ``contact_end`` (one of :data:`CONTACT_ENDS`; ``none`` without samples),
        ``final_force_N`` (mean force over the window [N]), ``final_force_range_N``
        ([min, max] over the window [N]), ``contact_share`` (fraction of the window's samples in
        contact [-]), ``chatter_frequency_Hz`` (re-contacts per second over the window's
        chatter, None unless chattering), ``oscillation_frequency_Hz`` (the force's, from its
        crossings of the mean, :func:`oscillation_frequency`; None for a settled, released or
        unresolved contact), ``window_s`` ([start, end] [s]) and
        ``record_dt_s`` (the sample spacing [s]).

    Notes
    -----
    * ``released``: out of contact at the window's last sample and re-made fewer than
      :data:`CHATTER_MIN_MAKES` times in the window.
    * ``chattering``: the contact re-made at least :data:`CHATTER_MIN_MAKES` times in the
      window with a force reaching :data:`SETTLED_BAND_FORCE` (a relaxed tissue flickering
      at hundredths of a newton around δ > 0 is no chatter); the frequency is
      (m − 1) / (t_last make − t_first make) over its m makes.
    * ``settled``: in contact at the end, fewer re-contacts, and max − min ≤
      max(:data:`SETTLED_BAND_FRACTION` × mean, :data:`SETTLED_BAND_FORCE`); else
      ``unsettled``.
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(force, dtype=float)
    out: dict[str, Any] = {"contact_end": "none", "final_force_N": None,
           "final_force_range_N": [None, None],
           "contact_share": None, "chatter_frequency_Hz": None,
           "oscillation_frequency_Hz": None, "window_s": [None, None],
           "record_dt_s": None}
    if t.size == 0:
        return out
    m = t >= t[-1] - window * (1.0 - 1e-9)
    tw, fw = t[m], np.nan_to_num(f[m], nan=0.0)
    spacing = float(np.median(np.diff(tw))) if tw.size > 1 else None
    touching = fw > 0.0
    mean = float(fw.mean())
    out.update(final_force_N=mean, final_force_range_N=[float(fw.min()), float(fw.max())],
               contact_share=float(touching.mean()), window_s=[float(tw[0]), float(tw[-1])],
               record_dt_s=spacing)
    if spacing is None or spacing > max_record_dt * (1.0 + 1e-9):
        out["contact_end"] = "unresolved"
        return out
    makes = np.flatnonzero(~touching[:-1] & touching[1:]) + 1
    if makes.size >= CHATTER_MIN_MAKES and fw.max() >= SETTLED_BAND_FORCE:
        span = tw[makes[-1]] - tw[makes[0]]
        out["contact_end"] = "chattering"
        out["chatter_frequency_Hz"] = float((makes.size - 1) / span) if span > 0 else None
    elif not touching[-1]:
        out["contact_end"] = "released"
    elif fw.max() - fw.min() <= max(SETTLED_BAND_FRACTION * mean, SETTLED_BAND_FORCE):
        out["contact_end"] = "settled"
    else:
        out["contact_end"] = "unsettled"
    if out["contact_end"] in ("chattering", "unsettled"):
        out["oscillation_frequency_Hz"] = oscillation_frequency(tw, fw)
    return out


def oscillation_frequency(t, force) -> float | None:
    """Cycles per second of a force [Hz]: its upward crossings of the mean, each counted once
    it has been below the mean by half the mean's distance to the minimum and then above it by
    half its distance to the maximum (so ripple on a slow drift is no cycle), over the time
    between the first and the last.

    Parameters
    ----------
    t : array_like
        Sample times [s].
    force : array_like
        The force [N].

    Returns
    -------
    float or None
        [Hz]; None with fewer than two crossings (a drift, not an oscillation).
    """
    t = np.asarray(t, dtype=float)
    f = np.asarray(force, dtype=float)
    if f.size < 3:
        return None
    mean = f.mean()
    lo, hi = 0.5 * (mean + f.min()), 0.5 * (mean + f.max())
    below, ups = False, []
    for i, v in enumerate(f):
        if v < lo:
            below = True
        elif v > hi and below:
            below = False
            ups.append(t[i])
    if len(ups) < 2 or ups[-1] <= ups[0]:
        return None
    return float((len(ups) - 1) / (ups[-1] - ups[0]))
