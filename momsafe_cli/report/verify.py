"""Check a built report against its summary (what CI runs after building it).

``python -m momsafe_cli.report.verify reports/NAME.pdf`` exits 0 when the PDF opens, has one
page per title listed in the NAME.summary.json beside it, every section title is present, and the
verdict pages show every check's value (4 significant figures, as the cells print it) and as
many PASS / FAIL cells as the summary counts; otherwise it prints each problem and exits 1.
Needs ``pypdf`` (a test dependency).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

#: Section titles every report has.
SECTIONS = ("Verdict", "Tissue identification", "Injury criterion", "Closed loop: tracking",
            "Closed loop: momentum and force", "Observer validation", "Strategy comparison",
            "Appendix: configuration and software")


def verify_report(pdf, summary_json=None) -> list:
    """Problems found in ``pdf`` (an empty list when it is consistent with its summary)."""
    import pypdf

    from momsafe_cli.report.build import summary_paths
    from momsafe_cli.report.checks import fmt

    pdf = Path(pdf)
    summary_json = Path(summary_json) if summary_json else summary_paths(pdf)[0]
    try:
        summary = json.loads(summary_json.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return [f"{summary_json}: cannot read the summary: {exc}"]
    try:
        texts = [p.extract_text() or "" for p in pypdf.PdfReader(str(pdf)).pages]
    except Exception as exc:  # noqa: BLE001 - any reader failure means a broken PDF
        return [f"{pdf}: does not open as a PDF: {exc}"]
    problems = []
    titles = summary.get("pages", [])
    if len(texts) != len(titles):
        problems.append(f"{len(texts)} pages, the summary lists {len(titles)}")
    for s in SECTIONS:
        if not any(s in t for t in texts):
            problems.append(f"section {s!r} missing")
    for i, title in enumerate(titles[:len(texts)]):
        if i and title.split(" (")[0] not in texts[i]:
            problems.append(f"page {i + 1}: title {title!r} not found")
    verdict = [t for t, title in zip(texts, titles) if title.startswith("Verdict")]
    words = " ".join(verdict).split()
    shown = " ".join(verdict)
    for c in summary.get("checks", []):
        value = fmt(c["value"], fixed=c["unit"] != "runs")
        if value not in shown:
            problems.append(f"check {c['subject']} {c['id']}: value {value} not shown")
    v = summary.get("verdict", {})
    if words.count("PASS") != v.get("passed") or words.count("FAIL") != v.get("failed"):
        problems.append(f"verdict pages show {words.count('PASS')} PASS / {words.count('FAIL')} "
                        f"FAIL, the summary counts {v.get('passed')} / {v.get('failed')}")
    return problems


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv:
        print("usage: python -m momsafe_cli.report.verify REPORT.pdf [REPORT.summary.json]")
        return 2
    problems = verify_report(*argv[:2])
    for p in problems:
        print(f"report check failed: {p}")
    if not problems:
        print(f"report check passed: {argv[0]}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
