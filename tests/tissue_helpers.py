"""Helpers shared by the tissue tests (synthetic subjects written to temporary folders)."""

from __future__ import annotations

import shutil
from pathlib import Path

from momsafe_cli.tissue.synth import SynthConfig, write_synth

REPO = Path(__file__).resolve().parents[1]
RAW = REPO / "data" / "raw"


def make_tree(path, n_subjects=2, seed=7, **cfg):
    """Write a small synthetic raw tree; return its path."""
    write_synth(path, n_subjects, seed, SynthConfig(**cfg))
    return Path(path)


def copy_subject(src, dst):
    shutil.copytree(src, dst)
    return Path(dst)


def rewrite_csv(path, fn):
    """Apply ``fn(lines) -> lines`` to a CSV's text lines."""
    p = Path(path)
    lines = p.read_text().splitlines()
    p.write_text("\n".join(fn(lines)) + "\n")


def snapshot(folder):
    """{relative path: (size, mtime_ns)} of every file under ``folder``."""
    folder = Path(folder)
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns)
            for p in sorted(folder.rglob("*")) if p.is_file()}
