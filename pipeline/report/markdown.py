"""The report's numbers as markdown: the generated blocks of results/REPORT.md, results/TABLES.md
and README.md, written from the committed tables under results/ (`python -m pipeline figures`).

A document marks each generated table

    <!-- table: NAME -->
    (written here from BLOCKS[NAME]; an edit inside the markers is overwritten)
    <!-- /table -->

Everything outside the markers is prose. The prose cites tables by label ("Table R4") and
types no result of its own, so a rerun that changes a committed table changes the report with
it, and prose and numbers cannot drift apart: `write_report` rewrites the blocks, and
`check_report` (run by tests/test_repository.py) lists what is stale, what the prose cites that
no block holds, result numbers typed into REPORT.md's prose, and files under results/ that
WRITERS, the index of which command writes which file, does not name.

Each block is a pure function of `Tables` (the committed CSV, parquet and log files of one
results folder, each read once): the result tables in `pipeline.report.blocks`, and here the
index of results/. The caption under a block names its source files and the command that
writes each, from WRITERS. Rendering is deterministic, so a second run changes no byte.
"""

from __future__ import annotations

import fnmatch
import os
import re
from pathlib import Path

from pipeline.report.blocks import RESULT_BLOCKS, Block, Tables, markdown_table
from pipeline.report.io import write_text
from pipeline.report.champion import CHAMPION_BLOCKS
from pipeline.report.kickstart import KICKSTART_BLOCKS
from pipeline.report.memory import MEMORY_BLOCKS
from pipeline.report.modern import MODERN_BLOCKS
from pipeline.report.ratings import RATING_BLOCKS
from pipeline.report.table import ReportError

BEGIN = "<!-- table: {name} -->"
END = "<!-- /table -->"
BLOCK_RE = re.compile(r"<!-- table: (?P<name>[a-z0-9_]+) -->\n(?P<body>.*?)<!-- /table -->", re.DOTALL)
MARKER_RE = re.compile(r"<!-- (?:table: [a-z0-9_]+|/table) -->")
CITATION_RE = re.compile(r"\bTable (R?\d+)\b")
# A result typed into REPORT.md's prose: a percentage, a decimal, a difference in points or a
# count of runs ("8 of the 30"). Protocol numbers (1M env steps, seed 20000, n = 5) are not.
PROSE_NUMBER_RE = re.compile(r"\d%|\d\.\d|\d+ points?\b|\b\d+ of (?:the |its |their )?\d+\b")

# Documents whose blocks are kept up to date, relative to the results folder.
DOCUMENTS = ("REPORT.md", "TABLES.md", "../README.md")
PROSE_CHECKED = ("REPORT.md",)

# Which command writes each committed file under results/ (patterns relative to it; the first
# match wins). TABLES.md lists it; a file no pattern matches is reported by `check_report`.
WRITERS: tuple[tuple[str, str], ...] = (
    ("REPORT.md", "prose by hand; its tables: `python -m pipeline figures`"),
    ("profile.json", "`python -m pipeline reproduce` (the profile that owns the folder, before its first run)"),
    ("quick/profile.json", "`make reproduce PROFILE=quick RESULTS=results/quick` (the profile that owns the folder)"),
    ("TABLES.md", "prose by hand; its index: `python -m pipeline figures`"),
    ("runs.parquet", "`python -m pipeline reproduce` (figures stage), or `python -m pipeline finals --tables --merge`"),
    (
        "references.parquet",
        "`python -m pipeline reproduce` (figures stage), or `python -m pipeline finals --tables --merge`",
    ),
    ("figures/fig*", "`python -m pipeline figures`"),
    ("figures/crossplay_grouped_*", "`python -m pipeline figures` (from tables/crossplay_seeds.csv)"),
    ("figures/crossplay_*", "`python -m pipeline figures` (from tables/crossplay.csv)"),
    ("figures/robust_transfer_*", "`python -m pipeline figures` (from tables/crossplay.csv)"),
    ("figures/scale_up_*", "`python -m pipeline figures` (from tables/crossplay.csv)"),
    ("tables/ratings*", "`python -m pipeline figures` (from tables/crossplay_seeds.csv)"),
    ("figures/ratings.png", "`python -m pipeline figures` (from tables/ratings.csv)"),
    ("tables/crossplay*", "`python -m pipeline reproduce --stages crossplay` (crossplay stage)"),
    (
        "tables/exploit.csv",
        "`python -m pipeline reproduce --stages-module stages.champion` (exploit and champion stages, their finished runs)",
    ),
    (
        "tables/champion*",
        "`python -m pipeline reproduce --stages-module stages.champion --stages champion` (the champion's cross-play runs)",
    ),
    ("figures/exploit.png", "`python -m pipeline figures` (from tables/exploit.csv)"),
    (
        "policies/selfplay/*",
        "`python -m pipeline reproduce --stages-module stages.champion --stages selfplay_policies`",
    ),
    (
        "policies/exploit/*",
        "`python -m pipeline reproduce --stages-module stages.champion --stages exploit_policies`",
    ),
    (
        "tables/modern*",
        "`python -m pipeline reproduce --stages-module stages.modern` (modern stage, its finished runs)",
    ),
    ("figures/modern.png", "`python -m pipeline figures` (from tables/modern_curves.csv and runs.parquet)"),
    (
        "tables/policies.csv",
        "`python -m pipeline reproduce --stages policies` (policies stage, the index of policies/)",
    ),
    (
        "policies/*",
        "`python -m pipeline reproduce --stages policies` (policies stage: the learner runs, exported)",
    ),
    ("tables/table1.*", "`python -m pipeline figures`"),
    ("tables/aggregate.*", "`python -m pipeline figures`"),
    ("tables/skill_quality.csv", "`python -m pipeline reproduce` (figures stage, from the skills runs)"),
    ("tables/calibration.csv", "`python -m pipeline calibrate --out results/tables/calibration.csv`"),
    (
        "tables/finals_hmaddpg_logit_reg_1e-3.*",
        "`python -m pipeline finals --set learner.logit_reg=0.001`, its finals.csv/.md renamed (the cache it read is gone)",
    ),
    ("tables/finals.*", "`python -m pipeline finals --tables --merge`"),
    ("tables/crashes.*", "`python -m pipeline crashes --merge`"),
    ("tables/masking.*", "`python -m pipeline masking --merge`"),
    ("studies/README.md", "by hand: what each study is, its command and its CPU time"),
    ("studies/_common.py", "the studies' shared helpers (run a pipeline command, budgets)"),
    ("studies/*.py", "a study's script, by hand: `.venv/bin/python results/studies/<name>.py` writes its table"),
    ("studies/*.csv", "`.venv/bin/python results/studies/<name>.py`"),
    ("logs/*", "`python -m pipeline reproduce` (one log per invocation that had work to do)"),
    (
        "recordings/examples/viewer.png",
        "`.venv/bin/python tests/record/web_viewer.py results/recordings/examples/viewer.png`",
    ),
    (
        "recordings/examples/pursuit_*.rrd",
        "`python -m pipeline record --scale 3 --obstacles --policy pursuit --out results/recordings/examples/<name>.rrd`",
    ),
    ("recordings/examples/hmaddpg_*.rrd", "`python -m pipeline reproduce` (a run's evaluation episode, copied)"),
    ("quick/runs.parquet", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/references.parquet", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/tables/skill_quality.csv", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/figures/fig*", "`make figures RESULTS=results/quick`"),
    ("quick/tables/*", "`make figures RESULTS=results/quick`"),
    ("quick/logs/*", "`make reproduce PROFILE=quick RESULTS=results/quick`"),
    ("quick/recordings/figures/*", "`make reproduce PROFILE=quick RESULTS=results/quick` (figures stage)"),
)
# What the index covers: these folders, recursively, and the files directly in INDEXED_TOP.
INDEXED_DIRS = (
    "tables",
    "policies",
    "studies",
    "figures",
    "logs",
    "recordings/examples",
    "quick/tables",
    "quick/figures",
    "quick/logs",
    "quick/recordings/figures",
)
INDEXED_TOP = ("", "quick")
INDEX_LISTED = 16  # a pattern with more files is shown as the pattern and a count
NOT_INDEXED = ("studies/runs/*", "*/__pycache__/*", "*.pyc")  # a study's run folders and Python's cache


def _writer(rel: str) -> tuple[str, str] | None:
    """The first entry of WRITERS whose pattern `rel` (relative to the results folder) matches."""
    return next((entry for entry in WRITERS if fnmatch.fnmatchcase(rel, entry[0])), None)


def writer_of(rel: str) -> str | None:
    """The command that writes `rel` (a path relative to the results folder), or None."""
    entry = _writer(rel)
    return None if entry is None else entry[1].replace("<name>", Path(rel).stem)


def indexed_files(results: Path) -> list[str]:
    """Every file the index covers that exists under `results`, as posix paths relative to it."""
    found = set()
    for top in INDEXED_TOP:
        if (results / top).is_dir():
            found |= {p.relative_to(results).as_posix() for p in (results / top).iterdir() if p.is_file()}
    for folder in INDEXED_DIRS:
        if (results / folder).is_dir():
            found |= {p.relative_to(results).as_posix() for p in (results / folder).rglob("*") if p.is_file()}
    return sorted(f for f in found if not any(fnmatch.fnmatchcase(f, p) for p in NOT_INDEXED))


def _index(t: Tables) -> str:
    groups: dict[tuple[str, str | None], list[str]] = {}  # (pattern, command) -> files
    for rel in indexed_files(t.results):
        entry = _writer(rel)
        if entry is not None:
            groups.setdefault((entry[0], writer_of(rel)), []).append(rel)
    rows = [
        [", ".join(f"`{f}`" for f in files) if len(files) <= INDEX_LISTED else f"`{pattern}` ({len(files)} files)", cmd]
        for (pattern, cmd), files in sorted(groups.items(), key=lambda kv: kv[1][0])
    ]
    return markdown_table("files (under results/) | written by", rows)


BLOCKS: dict[str, Block] = {
    **RESULT_BLOCKS,
    **MODERN_BLOCKS,
    **RATING_BLOCKS,
    **CHAMPION_BLOCKS,
    **MEMORY_BLOCKS,
    **KICKSTART_BLOCKS,
    "index": Block("Index", "Every committed file under results/ and the command that writes it", (), _index),
}


# ---- documents ----------------------------------------------------------------------------------


def _tables(results: Path) -> Tables:
    return Tables(results, writer_of)


def _caption(block: Block, tables: Tables, doc_dir: Path) -> str:
    """The italic line under a block: its sources, linked relative to the document (a glob
    pattern is shown, not linked), and the command that writes each."""
    cites = []
    for source in block.sources:
        link = Path(os.path.relpath(tables.results / source, doc_dir)).as_posix()
        shown = f"`{link}`" if any(c in source for c in "*?[") else f"[`{link}`]({link})"
        cites.append(f"{shown}, written by {writer_of(source) or 'no known command'}")
    return "*From " + "; ".join(cites) + ".*\n"


def render_block(name: str, tables: Tables, doc_dir: Path) -> str:
    """The text between a block's markers: label and title, the table, the caption naming the
    sources and the commands that write them."""
    block = BLOCKS.get(name)
    if block is None:
        raise ReportError(f"unknown report block {name!r}; known: {', '.join(sorted(BLOCKS))}")
    text = f"**{block.label}.** {block.title}.\n\n{block.render(tables)}\n"
    return text + "\n" + _caption(block, tables, doc_dir) if block.sources else text


def render(text: str, tables: Tables, doc_dir: Path) -> str:
    """`text` with every marked block regenerated."""
    _check_markers(text)
    return BLOCK_RE.sub(
        lambda m: BEGIN.format(name=m["name"]) + "\n" + render_block(m["name"], tables, doc_dir) + END, text
    )


def _check_markers(text: str) -> None:
    if len(MARKER_RE.findall(text)) != 2 * len(BLOCK_RE.findall(text)):
        raise ReportError(
            "unbalanced report markers: every `<!-- table: NAME -->` line needs its own "
            f"`{END}` after it, with nothing nested"
        )


def documents(results: str | os.PathLike) -> list[Path]:
    """The documents of `results` that exist: its REPORT.md and TABLES.md, the README beside it."""
    results = Path(results)
    return [Path(os.path.normpath(results / d)) for d in DOCUMENTS if (results / d).is_file()]


def write_report(results: str | os.PathLike) -> list[Path]:
    """Regenerate the marked blocks of every document of `results` in place (each written
    atomically, and only when a block changed); returns the documents kept up to date."""
    tables = _tables(Path(results))
    out = []
    for doc in documents(results):
        text = doc.read_text()
        new = render(text, tables, doc.parent)
        if new != text:
            write_text(doc, new)
        out.append(doc)
    return out


def prose_numbers(text: str) -> list[str]:
    """Result numbers typed into the prose: outside the generated blocks, code and links."""
    prose = BLOCK_RE.sub("", text)
    prose = re.sub(r"```.*?```", "", prose, flags=re.DOTALL)
    prose = re.sub(r"`[^`\n]*`|\]\([^)]*\)|<!--.*?-->", "", prose, flags=re.DOTALL)
    prose = prose.replace("95% interval", "")  # the confidence level, a protocol constant
    return [line.strip() for line in prose.splitlines() if PROSE_NUMBER_RE.search(line)]


def _check_document(text: str, shown: str, tables: Tables, doc_dir: Path) -> list[str]:
    """A document's stale blocks and the tables its prose cites that no block of it holds."""
    held, problems = set(), []
    try:
        _check_markers(text)
        for m in BLOCK_RE.finditer(text):
            held.add(BLOCKS[m["name"]].label if m["name"] in BLOCKS else m["name"])
            if render_block(m["name"], tables, doc_dir) != m["body"]:
                problems.append(
                    f"{shown}: {BLOCKS[m['name']].label} ({m['name']}) is stale: run `python -m pipeline figures`"
                )
    except ReportError as err:
        problems.append(f"{shown}: {err}")
    cited = {f"Table {c}" for c in CITATION_RE.findall(BLOCK_RE.sub("", text))}
    return problems + [f"{shown}: the prose cites {c}, which no block of it holds" for c in sorted(cited - held)]


def check_report(results: str | os.PathLike) -> list[str]:
    """What is out of date, one line each (empty: nothing): blocks whose table changed, tables the
    prose cites that its document does not hold, result numbers in REPORT.md's prose, files the
    index does not name (when results/TABLES.md exists)."""
    results = Path(results)
    tables = _tables(results)
    problems = []
    for doc in documents(results):
        text = doc.read_text()
        shown = doc.name if doc.parent == results else os.path.relpath(doc, results.parent)
        problems += _check_document(text, shown, tables, doc.parent)
        if doc.name in PROSE_CHECKED and doc.parent == results:
            problems += [
                f"{shown}: a result typed into the prose (cite a table instead): {line}" for line in prose_numbers(text)
            ]
    if (results / "TABLES.md").is_file():
        problems += [
            f"results/{rel}: no entry in WRITERS (pipeline/report/markdown.py) says what writes it"
            for rel in indexed_files(results)
            if writer_of(rel) is None
        ]
    return problems
