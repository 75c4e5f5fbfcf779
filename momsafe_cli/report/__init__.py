"""The validation report (``momsafe report``): one PDF that compares the observer with ground
truth, the tissue fits with the truth and Table I, and the safety strategies.

Public API::

    from momsafe_cli.report import build_report
    summary = build_report("out/upper_arm_validation", "reports/upper_arm_validation.pdf")

Modules: :mod:`~momsafe_cli.report.collect` (read and check a run directory),
:mod:`~momsafe_cli.report.checks` (the verdict as data, bounds as named constants),
:mod:`~momsafe_cli.report.analysis` (observer metrics, eq. 16, lag),
:mod:`~momsafe_cli.report.figures` (one function per page, the house style),
:mod:`~momsafe_cli.report.render` (pages drawn in parallel, reused when unchanged),
:mod:`~momsafe_cli.report.pdfjoin` (one-page PDFs joined into one),
:mod:`~momsafe_cli.report.build` (the summary, the pages, the files, written atomically).
"""


def build_report(run_dir, output, *, title=None, progress=None, workers=None, cache=True):
    """See :func:`momsafe_cli.report.build.build_report`."""
    from momsafe_cli.report.build import build_report as _build

    return _build(run_dir, output, title=title, progress=progress, workers=workers,
                  cache=cache)
