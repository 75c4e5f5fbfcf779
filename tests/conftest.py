"""Fixtures shared by several test modules."""

from __future__ import annotations

import pytest
from study_helpers import make_study, run_study

STUDY_TITLE = "Test study"


@pytest.fixture(scope="session")
def study(tmp_path_factory):
    """The bundled study (pipelines/upper_arm_validation.toml) on S01 and S02 — ingest, fit,
    the upper-arm criterion, the four cases and the report — run cold once for the session.

    Shared by every test that only reads a finished run: do not change it (work on a
    ``study_helpers.copy_study`` of it).
    """
    # Named as the report tests title their own build of it: the two summaries must match.
    study = run_study(make_study(tmp_path_factory.mktemp("study") / "proj", name=STUDY_TITLE))
    assert study.name == STUDY_TITLE
    assert not study.first.failures, [(it.id, it.message) for it in study.first.failures]
    return study
