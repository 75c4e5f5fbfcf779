"""Progress of a report build as a bar of pages (kept light: the CLI imports it before the
report's worker processes start)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


class PageProgress:
    """``progress(done, total)`` of :func:`~momsafe_cli.report.build.build_report` shown as a
    bar of pages (``factory(name, total)`` as for stages), opened at the first page."""

    def __init__(self, factory: Callable, name: str = "pages"):
        self.factory, self.name = factory, name
        self._cm: Any = None
        self._bar: Any = None
        self._done = 0

    def __call__(self, done: int, total: int) -> None:
        if self._bar is None:
            self._cm = self.factory(self.name, total)
            self._bar = self._cm.__enter__()
        self._bar.update(done - self._done)
        self._done = done
        if done >= total:
            self._cm.__exit__(None, None, None)
            self._bar = None
            self._done = 0
