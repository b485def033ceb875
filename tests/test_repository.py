"""The repository as a reader meets it: a README that is a front door, links that resolve,
commands that exist, a results report whose tables are up to date with the committed tables,
and an index that names the command behind every file under results/.

And what git must never track: the cache and the run folders under results/, whatever they
are. A symlinked results/cache once got committed (a trailing-slash rule ignores directories
only), and checking that commit out deleted the real cache it replaced."""

from __future__ import annotations

import fnmatch
import importlib
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from pipeline.report.markdown import WRITERS, check_report, indexed_files, writer_of

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "results"
README = REPO / "README.md"
README_MAX_BYTES = 12_000
DOCUMENTS = [
    README,
    RESULTS / "REPORT.md",
    RESULTS / "TABLES.md",
    RESULTS / "studies" / "README.md",
    *sorted((REPO / "docs").glob("*.md")),
]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
STUDIES = sorted(p.stem for p in (RESULTS / "studies").glob("*.py") if not p.name.startswith("_"))


def untracked(repo: Path) -> set[str]:
    out = subprocess.run(
        ["git", "status", "--porcelain", "--untracked-files=all"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout
    return {line[3:] for line in out.splitlines()}


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_caches_and_run_folders_are_ignored_even_as_symlinks(tmp_path):
    repo = tmp_path / "clone"
    (repo / "results" / "quick").mkdir(parents=True)
    shutil.copy(REPO / ".gitignore", repo / ".gitignore")
    subprocess.run(["git", "init", "-q"], cwd=repo, check=True)
    elsewhere = tmp_path / "real_cache"
    (elsewhere / "0123456789abcdef").mkdir(parents=True)
    (elsewhere / "0123456789abcdef" / "DONE").write_text("{}")
    for link in (
        ".venv",
        "results/cache",
        "results/runs",
        "results/quarantine",
        "results/quick/cache",
        "results/quick/runs",
        "results/quick/quarantine",
        "results/studies/runs",
    ):
        (repo / link).parent.mkdir(parents=True, exist_ok=True)
        (repo / link).symlink_to(elsewhere, target_is_directory=True)
    (repo / "results" / "runs.parquet").write_bytes(b"published")
    assert untracked(repo) == {".gitignore", "results/runs.parquet"}


def test_readme_is_a_front_door():
    size = len(README.read_bytes())
    assert size <= README_MAX_BYTES, f"README.md is {size} bytes; the discussion belongs in results/REPORT.md or docs/"
    text = README.read_text()
    for section in ("## Set up", "## Quickstart", "## How the code flows", "## Results"):
        assert section in text
    assert "make install" in text and "make test" in text
    assert "<!-- table: table1 -->" in text and "results/figures/fig3.png" in text


@pytest.mark.parametrize("doc", DOCUMENTS, ids=lambda p: str(p.relative_to(REPO)))
def test_links_resolve(doc):
    missing = []
    for target in LINK.findall(doc.read_text()):
        if re.match(r"[a-z]+:", target) or target.startswith("#"):
            continue
        if not (doc.parent / target.split("#", 1)[0]).exists():
            missing.append(target)
    assert not missing, f"{doc.relative_to(REPO)} links to files that do not exist: {missing}"


def test_documented_commands_exist():
    """Every `python -m pipeline <command>` the README and docs name is a command, and every
    `make <target>` of the README a target of the Makefile."""
    from pipeline.cli import COMMANDS

    texts = {doc: doc.read_text() for doc in DOCUMENTS}
    named = {
        (doc, m)
        for doc, text in texts.items()
        for m in re.findall(r"python -m pipeline ((?:--\w+ )?[a-z][\w.]*)", text)
    }
    unknown = sorted((str(doc.relative_to(REPO)), cmd) for doc, cmd in named if cmd.split()[-1] not in COMMANDS)
    assert not unknown, f"commands that python -m pipeline does not have: {unknown}"
    modules = sorted(
        {str(doc.relative_to(REPO)) for doc, text in texts.items() if re.search(r"python -m pipeline\.", text)}
    )
    assert not modules, f"document the `python -m pipeline <command>` form, not a module's own __main__: {modules}"
    targets = set(re.findall(r"^([a-z][\w-]*):", (REPO / "Makefile").read_text(), re.MULTILINE))
    made = set(re.findall(r"\bmake ([a-z][\w-]*)", texts[README]))
    assert made and made <= targets, f"make targets the Makefile lacks: {sorted(made - targets)}"


def test_report_tables_are_up_to_date():
    """Every generated table of REPORT.md, TABLES.md and the README is what `python -m pipeline
    figures` would write from the committed tables; the prose cites only tables it holds and
    types no result; every file under results/ has a writer."""
    assert check_report(RESULTS) == []
    assert check_report(RESULTS / "quick") == []


def test_every_results_table_is_indexed():
    index = (RESULTS / "TABLES.md").read_text()
    files = indexed_files(RESULTS)
    for folder in ("tables", "studies", "quick/tables", "figures", "quick/figures"):
        assert any(f.startswith(folder + "/") for f in files), f"nothing indexed under results/{folder}"
    for rel in files:
        assert writer_of(rel) is not None, f"results/{rel}: no command writes it (WRITERS)"
        pattern = next(p for p, _ in WRITERS if fnmatch.fnmatchcase(rel, p))
        assert f"`{rel}`" in index or f"`{pattern}`" in index, f"results/{rel} is not listed in results/TABLES.md"


def test_moved_study_tables_are_referenced_where_they_are():
    stale = [
        str(doc.relative_to(REPO))
        for doc in DOCUMENTS
        for name in STUDIES
        if f"results/tables/{name}.csv" in doc.read_text()
    ]
    assert not stale
    assert {f"{name}.csv" for name in STUDIES} <= {p.name for p in (RESULTS / "studies").glob("*.csv")}
    readme = (RESULTS / "studies" / "README.md").read_text()
    assert all(f"results/studies/{name}.py" in readme for name in STUDIES)


@pytest.mark.parametrize("name", STUDIES)
def test_study_scripts_parse_their_budgets(name, monkeypatch, capsys):
    """Each study's script has its command line, and a tiny budget never writes over the
    committed table (the budgets themselves are run by hand: the tiny one takes minutes)."""
    monkeypatch.syspath_prepend(str(RESULTS / "studies"))
    script = importlib.import_module(name)
    monkeypatch.setattr(sys, "argv", [name, "--help"])
    with pytest.raises(SystemExit) as done:
        script.main()
    assert done.value.code == 0 and "--budget" in capsys.readouterr().out
    common = importlib.import_module("_common")
    monkeypatch.setattr(sys, "argv", [name, "--budget", "tiny"])
    tiny = common.arguments(name, script.__doc__)
    assert tiny.out == RESULTS / "studies" / "runs" / "tiny" / f"{name}.csv" and tiny.b.steps
    monkeypatch.setattr(sys, "argv", [name])
    assert common.arguments(name, script.__doc__).out == RESULTS / "studies" / f"{name}.csv"
