"""The one-line verdict that ``momsafe run`` and ``momsafe report`` print, from a report summary
(``NAME.summary.json``: its ``verdict`` counts and its ``checks``)."""

from __future__ import annotations

import json
import re
from pathlib import Path


def _subject_ranges(subjects: list) -> str:
    """``S01, S02, S03, S05`` -> ``S01–S03, S05``: three or more consecutive numbers with the
    same prefix and width become a range."""
    groups: list[list] = []
    prev = None
    for name in subjects:
        m = re.fullmatch(r"(.*?)(\d+)", str(name))
        key = (m.group(1), len(m.group(2)), int(m.group(2))) if m else None
        if groups and key and prev and key[:2] == prev[:2] and key[2] == prev[2] + 1:
            groups[-1].append(name)
        else:
            groups.append([name])
        prev = key
    parts = []
    for g in groups:
        parts.extend([f"{g[0]}–{g[-1]}"] if len(g) >= 3 else [str(n) for n in g])
    return ", ".join(parts)


def _lower_first(text: str) -> str:
    # "Peak true |L_c|" -> "peak true |L_c|", but "RMS" stays "RMS".
    return text[0].lower() + text[1:] if len(text) > 1 and text[1].islower() else text


def verdict_line(summary: dict) -> str:
    """What the study found, in one line.

    E.g. ``54 of 60 checks passed, 6 failed: peak true |L_c| (adjust) for S01–S06``; pipeline
    items missing from the report are counted at the end.

    Parameters
    ----------
    summary : dict
        A report summary: ``verdict`` (``passed``, ``n_checks``, ``pipeline_failures``) and
        ``checks`` (each with ``name``, ``subject``, ``passed``).
    """
    v = summary["verdict"]
    line = f"{v['passed']} of {v['n_checks']} checks passed"
    failed: dict[str, list] = {}  # check name -> subjects, in the report's order
    for check in summary["checks"]:
        if not check["passed"]:
            failed.setdefault(check["name"], []).append(check.get("subject"))
    if failed:
        line += f", {v['failed']} failed: " + "; ".join(
            _lower_first(name) + (f" for {_subject_ranges([s for s in subs if s])}"
                                  if any(subs) else "")
            for name, subs in failed.items())
    n = v.get("pipeline_failures") or 0
    if n:
        line += f"; {n} pipeline item{'s' if n != 1 else ''} failed (not in the report)"
    return line


def all_passed(summary: dict) -> bool:
    """True when every check passed and no pipeline item is missing from the report."""
    return bool(summary["verdict"]["all_passed"])


def read_summary(pdf) -> dict | None:
    """The summary written beside report ``pdf`` (``NAME.summary.json``), None if absent."""
    from momsafe_cli.layout import report_summary_paths

    path = report_summary_paths(Path(pdf))[0]
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
