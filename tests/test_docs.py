"""What the documentation tells a user to type and read: no deprecated spelling anywhere (the
deprecation table of docs/cli.md drives the check), a Quickstart whose test environment is
fresh, and a report guide without stale paths or the performance history."""

import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

#: Every row of docs/cli.md's table of old spellings -> the patterns that find that spelling
#: used (not discussed) in a text.  A new row without patterns fails
#: test_every_deprecation_has_a_pattern.
OLD_SPELLINGS = {
    "`run -o DIR`, `status -o DIR`, `fit -o DIR` (also `--out DIR`)":
        [r"momsafe (?:run|status|fit|map)\b[^\n`|&;]*?\s(?:-o|--out)(?:\s|=)"],
    "`synth OUT` (positional)": [r"momsafe synth\s+(?!-)[^\s`]"],
    "`--transient` / `--quasi-static` (`criteria`, `simulate`)":
        [r"(?<![\w/-])--(?:transient|quasi-static)\b"],
    "`[criteria] velocity_m_s`, `energy_J`, `l_index_Ns`":
        [r"^\s*(?:velocity_m_s|energy_J|l_index_Ns)\s*=",
         r"\[criteria\]\s*`?(?:velocity_m_s|energy_J|l_index_Ns)"],
    "`[sweep] v_c_m_s`, `l_index_Ns`":
        [r"^\s*v_c_m_s\s*=", r"\[sweep\]\s*`?(?:v_c_m_s|l_index_Ns)"],
}

#: What a user reads or runs: the guides, the data's README, the bundled pipelines; the
#: report's text and the commands it prints come from the package's source (its strings).
TEXTS = sorted([REPO / "README.md", *(REPO / "docs").glob("*.md"), REPO / "data/raw/README.md",
                *(REPO / "pipelines").glob("*.toml"), *(REPO / "benchmarks").glob("*.md")])
SOURCES = sorted(p for p in (REPO / "momsafe_cli").rglob("*.py")
                 if p.name != "options.py")  # where the old spellings are declared


def _deprecation_rows() -> list[str]:
    text = (REPO / "docs" / "cli.md").read_text(encoding="utf-8")
    table = text[text.index("| old spelling | now |"):].split("\n\n")[0]
    return [row.split("|")[1].strip() for row in table.splitlines()[2:]]


def _paragraphs(path: Path):
    """Paragraphs that use spellings, not those that name the old ones as old."""
    for para in path.read_text(encoding="utf-8").split("\n\n"):
        if not re.search(r"deprecat|old spelling|still (?:work|read)", para, re.I):
            yield para


def test_every_deprecation_has_a_pattern():
    assert _deprecation_rows() == list(OLD_SPELLINGS)


@pytest.mark.parametrize("row", list(OLD_SPELLINGS))
def test_no_deprecated_spelling_in_the_docs_or_the_report(row):
    hits = []
    for path in TEXTS + SOURCES:
        for para in _paragraphs(path):
            for pattern in OLD_SPELLINGS[row]:
                if path.suffix == ".py" and pattern.startswith("^"):
                    continue  # pipeline keys: the code keeps them as its internal names
                for m in re.finditer(pattern, para, re.M):
                    hits.append(f"{path.relative_to(REPO)}: {m.group(0)!r}")
    assert hits == []


@pytest.mark.parametrize("text, row", [
    ("    momsafe fit out/store.h5 -o out/fits", 0), ("momsafe run --out out/x", 0),
    ("momsafe synth data/raw --subjects 6", 1),
    ("momsafe criteria --body-region chest --transient", 2),
    ("[criteria]\nvelocity_m_s = 0.2", 3), ("[sweep]\nv_c_m_s = [0.1]", 4)])
def test_the_patterns_find_each_old_spelling(text, row):
    patterns = OLD_SPELLINGS[list(OLD_SPELLINGS)[row]]
    assert any(re.search(p, text, re.M) for p in patterns)
    ok = ("momsafe ingest raw -o store.h5 && momsafe fit store.h5 --out-dir fits\n"
          "momsafe synth --out-dir data/raw\nmomsafe criteria --contact quasi-static\n"
          "[criteria]\nvelocity = 0.2\n")
    assert not any(re.search(p, ok, re.M) for p in patterns)


def test_the_quickstart_tests_in_a_fresh_environment():
    text = (REPO / "README.md").read_text(encoding="utf-8")
    block = text[text.index("## Quickstart"):].split("```bash\n")[1].split("```")[0]
    venvs = re.findall(r"python3 -m venv (--clear )?(\S+)", block)
    assert len(venvs) == 2
    (_, first), (clear, second) = venvs
    assert second != first and clear, "the tests' environment must be new every time"
    assert f"/{second}/" in (REPO / ".gitignore").read_text() or \
        f"{second}/" in (REPO / ".gitignore").read_text()


def test_the_report_guide_has_no_stale_path_count_or_history():
    text = (REPO / "docs" / "report.md").read_text(encoding="utf-8")
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    verdict = re.search(r"verdict: (\d+ of \d+ checks passed)", readme).group(1)
    counts = re.findall(r"\d+ of \d+ checks pass", text)
    assert counts and all(c.startswith(verdict[:-2]) for c in counts), counts
    assert "reports/<RUN_DIR" not in text and "verify reports/" not in text
    assert "median of" not in text  # measurements live in docs/performance.md
    perf = (REPO / "docs" / "performance.md").read_text(encoding="utf-8")
    assert "[performance.md](performance.md)" in text and "bench_report.py" in perf


#: Where the code, the tests, the benchmarks and the guides cite the model reference.
CITING = sorted([REPO / "README.md", *(REPO / "docs").glob("*.md"),
                 *(p for d in ("momsafe_cli", "tests", "benchmarks") for p in (REPO / d).rglob("*")
                   if p.suffix in (".py", ".urdf", ".toml", ".md"))])

#: A section reference: § and a number, or a range of two (the paper's sections are roman).
SECTION_REF = re.compile(r"§\s*(\d+(?:\.\d+)*)(?:\s*[–-]\s*(\d+(?:\.\d+)*))?")


def _model_sections() -> set[str]:
    text = (REPO / "docs" / "model.md").read_text(encoding="utf-8")
    return set(re.findall(r"^#{2,4} (\d+(?:\.\d+)*)\.? ", text, re.M))


def _bad_citations(text: str, sections: set[str]) -> list[str]:
    bad = [m.group(0) for m in re.finditer(r"\bMODEL\.md\b", text)]  # the spec, not shipped
    for m in SECTION_REF.finditer(text):
        bad += [m.group(0) for n in m.groups() if n is not None and n not in sections]
    return bad


def test_every_citation_names_a_section_of_the_model_reference():
    sections = _model_sections()
    assert {"1", "1.4", "5.6", "9.1", "10.5"} <= sections
    hits = [f"{p.relative_to(REPO)}: {b!r}" for p in CITING
            if p.name != "test_docs.py"  # its examples below are wrong on purpose
            for b in _bad_citations(p.read_text(encoding="utf-8"), sections)]
    assert hits == []


def test_the_citation_check_finds_a_missing_section_or_the_spec():
    sections = _model_sections()
    assert _bad_citations("(docs/model.md §5.2–5.6; paper §III-A, eq. 18)", sections) == []
    assert _bad_citations("(docs/model.md §5.7)", sections) == ["§5.7"]
    assert _bad_citations("(docs/model.md §4–99)", sections) == ["§4–99"]
    spec = "MODEL" + ".md"  # spelled apart so that a grep of the tree finds no citation
    assert _bad_citations(f"non-idealities ({spec} §5)", sections) == [spec]
