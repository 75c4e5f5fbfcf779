"""Stage caching by content hash, with the reason for every rerun.

Each stage item (e.g. ``fit/S01``) is keyed by the hashes of its inputs, its options and the
momsafe version.  After an item's outputs are written a *stamp* is written atomically to
``OUT/.momsafe/stamps/<stage>/<item>.json`` holding the key, each input's hash, the options and
each output's size and modification time.  A later run reuses the item only if the key matches
and every output is still the file the stamp describes; otherwise it says why it reruns
(DVC/Snakemake users' main complaint is unexplained reruns).

Downstream stages take an upstream item's *key* as the hash of that input, so a change
propagates without rehashing large files.

The stamps are also how a run knows which files in its folder are its own: a file at an output
path that no stamp records was not written by momsafe and is never replaced or removed
(:meth:`Cache.owned`).  Before a run writes, it *claims* the outputs it may write
(``OUT/.momsafe/claims.json``), so that the files of an item killed after its outputs and before
its stamp are still known as momsafe's when the run resumes; a run that ends keeps only the
claims of files that exist without a stamp (:meth:`Cache.settle_claims`).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

from momsafe_cli import __version__
from momsafe_cli.atomic import write_text_atomic

STAMPS_DIR = Path(".momsafe") / "stamps"
#: The reason of an item run because of ``--force``.
FORCED = "forced (--force)"
#: The outputs a run may write, recorded before it writes them (see the module's docstring).
CLAIMS_FILE = Path(".momsafe") / "claims.json"
#: The input ``source:<subject_id>`` of a subject's items: the subject folder it came from
#: (its path relative to the raw root), so that a renamed folder reruns them and says so.
SOURCE_INPUT = "source:"


def canonical_hash(obj) -> str:
    """sha256 of an object's canonical JSON form (sorted keys, no whitespace)."""
    text = json.dumps(obj, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def make_key(inputs: dict, options: dict, version: str = __version__) -> str:
    """The cache key of a stage item: inputs' hashes + options + momsafe version."""
    return canonical_hash({"inputs": inputs, "options": options, "version": version})


@dataclass(frozen=True)
class Decision:
    """Whether a stage item must run, and why (a human-readable reason).

    ``stale``: the item's recorded outputs are known not to be those of its current inputs
    (an input, option, code or version changed), so they must go if the item cannot run now.
    Outputs that are merely missing, edited or forced to rerun are not stale.  ``key`` is None
    when an input cannot be read (the key is then unknown).
    """

    run: bool
    reason: str
    key: str | None
    stale: bool = False


def _normal(path) -> str:
    """An absolute path with ``..`` and ``.`` resolved (not symbolic links: a link at an
    output path is the file there)."""
    return os.path.normpath(os.path.abspath(path))


def _output_fingerprint(path: Path) -> dict | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return {"size": st.st_size, "mtime_ns": st.st_mtime_ns}


def _source_change(old: dict, new: dict) -> str | None:
    """Why the subjects' folders (:data:`SOURCE_INPUT` inputs) changed, if they did (not for a
    stamp from before they were recorded)."""
    if not any(name.startswith(SOURCE_INPUT) for name in old):
        return None
    for name in sorted(set(old) | set(new)):
        if not name.startswith(SOURCE_INPUT) or old.get(name) == new.get(name):
            continue
        sid = name[len(SOURCE_INPUT):]
        if name not in old:
            return f"new subject {sid} (folder {new[name]})"
        if name not in new:
            return f"subject {sid} left the study"
        return f"subject {sid} moved (folder {old[name]} -> {new[name]})"
    return None


def _is_hash(value) -> bool:
    return isinstance(value, str) and len(value) == 64 and all(c in "0123456789abcdef"
                                                               for c in value)


def _diff(old: dict, new: dict, what: str, names: dict | None = None) -> str | None:
    """Why ``old`` and ``new`` differ; an option by ``names[option]`` (the pipeline file's key
    it comes from) where given, and without its values when they are hashes."""
    if what == "input":
        moved = _source_change(old, new)
        if moved:
            return moved
    for name in sorted(set(old) | set(new)):
        if name.startswith("code:") and old.get(name) != new.get(name):
            return f"momsafe's {name[5:]} code changed"
        said = (names or {}).get(name, name)
        if name not in old:
            return f"new {what} {said}"
        if name not in new:
            return f"{what} {said} removed"
        if old[name] != new[name]:
            if what == "option" and not (_is_hash(old[name]) and _is_hash(new[name])):
                return f"option {said} changed ({old[name]!r} -> {new[name]!r})"
            return f"{what} {said} changed"
    return None


class Cache:
    """Stamps of finished stage items under one output directory."""

    def __init__(self, out_dir):
        self.out_dir = Path(out_dir)
        self.root = self.out_dir / STAMPS_DIR

    def _stamp_path(self, stage: str, item: str) -> Path:
        return self.root / stage / f"{item}.json"

    def relative(self, path) -> str:
        """An output's name in the stamp: relative to the output directory when inside it."""
        p = Path(path)
        try:
            return str(p.relative_to(self.out_dir))
        except ValueError:
            return str(p)

    def read(self, stage: str, item: str) -> dict | None:
        try:
            stamp = json.loads(self._stamp_path(stage, item).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None  # absent or unreadable: treated as never run
        return stamp if isinstance(stamp, dict) else None

    def decide(self, stage: str, item: str, inputs: dict, options: dict, outputs,
               force: bool = False, names: dict | None = None) -> Decision:
        """Decide whether ``stage/item`` must run; ``outputs`` are the files it writes;
        ``names``: option -> how the reason names it (the pipeline file's key)."""
        found = self._compare(stage, item, inputs, options, outputs, names)
        if force:
            return Decision(True, FORCED, found.key, found.stale)
        return found

    def _compare(self, stage: str, item: str, inputs: dict, options: dict, outputs,
                 names: dict | None = None) -> Decision:
        key = make_key(inputs, options)
        stamp = self.read(stage, item)
        if stamp is None:
            return Decision(True, "no previous run", key)
        if stamp.get("version") != __version__:
            return Decision(True, f"momsafe version changed ({stamp.get('version')} -> "
                                  f"{__version__})", key, stale=True)
        reason = (_diff(stamp.get("inputs", {}), inputs, "input")
                  or _diff(stamp.get("options", {}), options, "option", names))
        if reason:
            return Decision(True, reason, key, stale=True)
        if stamp.get("key") != key:
            return Decision(True, "cache key changed", key, stale=True)
        recorded = stamp.get("outputs", {})
        for out in outputs:
            rel = self.relative(out)
            now = _output_fingerprint(Path(out))
            if now is None:
                return Decision(True, f"output {rel} missing", key)
            if recorded.get(rel) != now:
                return Decision(True, f"output {rel} changed since it was written", key)
        return Decision(False, "up to date", key)

    def stamped(self, stage: str) -> list[str]:
        """The items of ``stage`` that have a stamp, sorted."""
        try:
            return sorted(p.stem for p in (self.root / stage).glob("*.json") if p.is_file())
        except OSError:
            return []

    def written(self, stage: str, item: str) -> list[Path]:
        """The outputs the stamp of ``stage/item`` records: files momsafe wrote there."""
        stamp = self.read(stage, item) or {}
        outputs = stamp.get("outputs")
        if not isinstance(outputs, dict):
            return []
        return [p if p.is_absolute() else self.out_dir / p for p in map(Path, outputs)]

    def record(self, stage: str, item: str, inputs: dict, options: dict, outputs) -> str:
        """Write the stamp of a finished item (after its outputs are in place); return its key."""
        key = make_key(inputs, options)
        stamp = {
            "stage": stage, "item": item, "key": key, "version": __version__,
            "inputs": inputs, "options": options,
            "outputs": {self.relative(o): _output_fingerprint(Path(o)) for o in outputs},
        }
        write_text_atomic(self._stamp_path(stage, item), json.dumps(stamp, indent=1,
                                                                    sort_keys=True))
        return key

    def intact(self, stage: str, item: str) -> list[Path]:
        """The outputs the stamp of ``stage/item`` records that are still the files momsafe
        wrote there (same size and modification time): the only ones a run may remove."""
        recorded = (self.read(stage, item) or {}).get("outputs")
        if not isinstance(recorded, dict):
            return []
        return [p for p in self.written(stage, item)
                if _output_fingerprint(p) == recorded.get(self.relative(p))
                and _output_fingerprint(p) is not None]

    def _claims(self) -> list[str]:
        try:
            claims = json.loads((self.out_dir / CLAIMS_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return []
        return [c for c in claims if isinstance(c, str)] if isinstance(claims, list) else []

    def _stamped(self) -> set[str]:
        names: list[str] = []
        for stage_dir in sorted(self.root.glob("*")) if self.root.is_dir() else []:
            for stamp in stage_dir.glob("*.json"):
                outputs = (self.read(stage_dir.name, stamp.stem) or {}).get("outputs")
                names += list(outputs) if isinstance(outputs, dict) else []
        return {_normal(self.out_dir / n) for n in names}

    def owned(self) -> set[str]:
        """Every path (absolute, normalised) a stamp or a claim of this folder records: the
        files at an output path that momsafe wrote (or was writing when it was stopped)."""
        return self._stamped() | {_normal(self.out_dir / c) for c in self._claims()}

    def claim(self, paths) -> None:
        """Record ``paths`` as outputs this run may write, before it writes any."""
        before = self._claims()
        claims = sorted(set(before) | {self.relative(p) for p in paths})
        if claims != before:     # a run that writes nothing new leaves the file alone
            write_text_atomic(self.out_dir / CLAIMS_FILE, json.dumps(claims, indent=0))

    def settle_claims(self) -> None:
        """Keep only the claims of files that exist and that no stamp records (an item that
        wrote its outputs and stopped before its stamp); the rest were never written or are
        stamped."""
        stamped, claims = self._stamped(), self._claims()
        keep = [c for c in claims if _normal(self.out_dir / c) not in stamped
                and os.path.lexists(self.out_dir / c)]
        if keep != claims:
            write_text_atomic(self.out_dir / CLAIMS_FILE, json.dumps(keep, indent=0))

    def forget(self, stage: str, item: str) -> None:
        """Remove an item's stamp (its outputs are gone or stale)."""
        try:
            self._stamp_path(stage, item).unlink(missing_ok=True)
        except OSError:
            pass  # e.g. a file where the stamps folder should be: the stamp is unusable anyway
