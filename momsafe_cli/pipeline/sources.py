"""The momsafe source a stage runs, from the package's import graph (for cache keys).

A stage's outputs depend on every momsafe module its stage function can execute.  That set is
computed, not listed by hand: the module defining the stage function, every momsafe module it
imports (at the top or inside a function, absolute or relative), transitively, and the
``__init__`` of every package on the way (importing ``momsafe_cli.sim.kernel`` runs
``momsafe_cli/sim/__init__.py``).  The fingerprint is the sha256 of those files' names and
bytes, so editing any of them reruns exactly the stages that reach it, and a file no stage
reaches (the CLI, the runner itself) reruns nothing.

The graph is read statically (``ast``): nothing is imported, and an import inside a function
counts although it runs only when called, which can only make a key more conservative.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from pathlib import Path

PACKAGE = "momsafe_cli"
_ROOT = Path(__file__).resolve().parents[1]


def module_file(name: str, root: Path = _ROOT) -> Path | None:
    """The file of momsafe module ``name`` (a package's ``__init__.py``), or None."""
    parts = name.split(".")
    if parts[0] != PACKAGE:
        return None
    base = root.joinpath(*parts[1:])
    for candidate in (base / "__init__.py", base.with_suffix(".py")):
        if candidate.is_file():
            return candidate
    return None


def _is_package(name: str, root: Path) -> bool:
    f = module_file(name, root)
    return f is not None and f.name == "__init__.py"


@functools.cache
def _imported(name: str, root: Path) -> frozenset[str]:
    """momsafe modules named by the import statements of module ``name``.  Read once per
    process, as :func:`reached_modules` is (the stages reach mostly the same modules: parsed
    once each, the graph of a process's first plan takes 0.16 s instead of 0.71 s)."""
    path = module_file(name, root)
    assert path is not None, name  # only modules module_file found are followed
    tree = ast.parse(path.read_bytes(), filename=str(path))
    package = name if _is_package(name, root) else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.add(mod)
            # ``from pkg import sub`` imports the submodule ``pkg.sub`` when there is one.
            found.update(f"{mod}.{a.name}" for a in node.names)
    return frozenset(m for m in found if module_file(m, root) is not None)


def _with_parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


@functools.cache
def reached_modules(module: str, root: Path = _ROOT) -> tuple[str, ...]:
    """Every momsafe module that importing ``module`` can execute, sorted.

    Parameters
    ----------
    module : str
        Dotted module name, e.g. ``"momsafe_cli.stages.fit"``.
    root : pathlib.Path
        Folder of the ``momsafe_cli`` package (the installed one by default).
    """
    if module_file(module, root) is None:
        raise ValueError(f"{module} is not a momsafe module")
    seen: set[str] = set()
    todo = [module]
    while todo:
        name = todo.pop()
        for m in _with_parents(name):
            if m not in seen and module_file(m, root) is not None:
                seen.add(m)
                todo.extend(_imported(m, root))
    return tuple(sorted(seen))


def fingerprint(modules, root: Path = _ROOT, read=None) -> str:
    """sha256 over the names and source bytes of ``modules``.

    ``read(path) -> bytes`` replaces reading the file (tests edit a module in memory).
    """
    read = read or Path.read_bytes
    h = hashlib.sha256()
    for name in sorted(modules):
        h.update(name.encode() + b"\0")
        path = module_file(name, root)
        if path is None:
            raise ValueError(f"{name} is not a momsafe module")
        h.update(read(path))
        h.update(b"\0")
    return h.hexdigest()


def all_modules(root: Path = _ROOT) -> list[str]:
    """Every module of the momsafe package, as dotted names."""
    out = []
    for f in sorted(root.rglob("*.py")):
        rel = f.relative_to(root).with_suffix("")
        parts = [PACKAGE, *rel.parts]
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out.append(".".join(parts))
    return out
