"""The report's generated tables (`pipeline.report.markdown`, `pipeline.report.blocks`) on a
tiny made-up results folder: blocks filled between their markers from the committed table,
byte-stable reruns, stale blocks, typed results and uncited tables found, files without a writer
reported."""

from __future__ import annotations

import os

import pandas as pd
import pytest

from pipeline.report import blocks
from pipeline.report import markdown as md
from pipeline.report.table import ReportError

TABLE1 = pd.DataFrame(
    {
        "scale": [3, 3, 5],
        "obstacles": [False, False, True],
        "algorithm": ["hmaddpg", "expert", "hmaddpg"],
        "win_rate_mean": [0.854, 0.5, 0.6],
        "ci95_low": [0.801, 0.45, 0.5],
        "ci95_high": [0.9, 0.55, 0.7],
        "seeds": [5, 5, 5],
        "paper_win_rate": [0.87, float("nan"), float("nan")],
    }
)
EMPTY_BLOCK = "<!-- table: table1 -->\n<!-- /table -->\n"


@pytest.fixture
def folder(tmp_path):
    """tmp/README.md beside tmp/results/ with REPORT.md and tables/table1.csv."""
    results = tmp_path / "results"
    (results / "tables").mkdir(parents=True)
    TABLE1.to_csv(results / "tables" / "table1.csv", index=False)
    (results / "REPORT.md").write_text("# Report\n\nTable 1 shows the final rates.\n\n" + EMPTY_BLOCK + "\nThe end.\n")
    (tmp_path / "README.md").write_text("# Front door\n\n" + EMPTY_BLOCK)
    return results


def test_blocks_are_filled_from_the_committed_table(folder):
    written = md.write_report(folder)
    assert sorted(p.name for p in written) == ["README.md", "REPORT.md"]
    report = (folder / "REPORT.md").read_text()
    # 85% [80, 90] with the paper's 87%; the expert has no paper number; 5v5 without obstacles has no runs
    assert "| 3v3 | no | 85% [80, 90] (87%) | no runs | no runs | 50% [45, 55] | no runs |" in report
    assert "| 5v5 | yes | 60% [50, 70] | no runs |" in report
    assert report.startswith("# Report\n\nTable 1 shows the final rates.\n\n<!-- table: table1 -->\n**Table 1.**")
    assert report.endswith("<!-- /table -->\n\nThe end.\n")
    # the caption links the source relative to each document
    assert "[`tables/table1.csv`](tables/table1.csv), written by `python -m pipeline figures`" in report
    readme = (folder.parent / "README.md").read_text()
    assert "[`results/tables/table1.csv`](results/tables/table1.csv)" in readme
    assert md.check_report(folder) == []


def test_a_second_run_changes_no_byte_and_writes_nothing(folder):
    md.write_report(folder)
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in md.documents(folder)}
    os.utime(folder / "REPORT.md", ns=(1, 1))
    before[folder / "REPORT.md"] = (before[folder / "REPORT.md"][0], 1)
    md.write_report(folder)
    assert {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in md.documents(folder)} == before


def test_a_changed_table_makes_every_block_that_reads_it_stale(folder):
    md.write_report(folder)
    TABLE1.assign(win_rate_mean=[0.9, 0.5, 0.6]).to_csv(folder / "tables" / "table1.csv", index=False)
    stale = md.check_report(folder)
    assert stale == [
        "REPORT.md: Table 1 (table1) is stale: run `python -m pipeline figures`",
        "README.md: Table 1 (table1) is stale: run `python -m pipeline figures`",
    ]
    md.write_report(folder)
    assert "| 3v3 | no | 90% [80, 90] (87%)" in (folder / "REPORT.md").read_text()
    assert md.check_report(folder) == []


def test_an_edit_inside_the_markers_is_overwritten(folder):
    md.write_report(folder)
    doc = folder / "REPORT.md"
    good = doc.read_text()
    doc.write_text(good.replace("85% [80, 90]", "95% [90, 99]"))
    assert md.check_report(folder) == ["REPORT.md: Table 1 (table1) is stale: run `python -m pipeline figures`"]
    md.write_report(folder)
    assert doc.read_text() == good


def test_results_typed_into_the_prose_are_found():
    text = (
        "We win 85% of episodes.\nA drop of 8 points, 3 of the 15 runs, a rate of 0.85.\n"
        "Student-t 95% interval over 5 seeds at 1M env steps, seed 20000, n = 5, `0.85 in code`.\n"
        + EMPTY_BLOCK.replace("\n<", "\n| 85% |\n<")
    )
    assert md.prose_numbers(text) == [
        "We win 85% of episodes.",
        "A drop of 8 points, 3 of the 15 runs, a rate of 0.85.",
    ]


def test_the_report_prose_is_checked_and_citations_must_exist(folder):
    md.write_report(folder)
    doc = folder / "REPORT.md"
    doc.write_text(doc.read_text().replace("The end.", "h-MADDPG wins 85% (Table R9)."))
    assert md.check_report(folder) == [
        "REPORT.md: the prose cites Table R9, which no block of it holds",
        "REPORT.md: a result typed into the prose (cite a table instead): h-MADDPG wins 85% (Table R9).",
    ]


def test_bad_markers_and_missing_tables_are_report_errors(folder):
    doc = folder / "REPORT.md"
    doc.write_text("<!-- table: nope -->\n<!-- /table -->\n")
    with pytest.raises(ReportError, match="unknown report block 'nope'"):
        md.write_report(folder)
    doc.write_text("<!-- table: table1 -->\nno end marker\n")
    with pytest.raises(ReportError, match="unbalanced report markers"):
        md.write_report(folder)
    doc.write_text(EMPTY_BLOCK)
    (folder / "tables" / "table1.csv").unlink()
    with pytest.raises(ReportError, match=r"table1\.csv does not exist \(written by `python -m pipeline figures`\)"):
        md.write_report(folder)
    assert doc.read_text() == EMPTY_BLOCK  # nothing half-written


def test_the_index_names_every_file_and_flags_the_unknown(folder):
    (folder / "TABLES.md").write_text("# Index\n\n<!-- table: index -->\n<!-- /table -->\n")
    (folder / "studies").mkdir()
    (folder / "studies" / "tuning_logit_reg.csv").write_text("a\n1\n")
    (folder / "studies" / "runs" / "tiny").mkdir(parents=True)  # a study's run folders: not indexed
    (folder / "studies" / "runs" / "tiny" / "x.csv").write_text("a\n")
    md.write_report(folder)
    index = (folder / "TABLES.md").read_text()
    assert "| `studies/tuning_logit_reg.csv` | `.venv/bin/python results/studies/tuning_logit_reg.py` |" in index
    assert "| `tables/table1.csv` | `python -m pipeline figures` |" in index
    assert "runs/tiny" not in index
    assert md.check_report(folder) == []
    (folder / "tables" / "mystery.csv").write_text("a\n")
    assert md.check_report(folder) == [
        "results/tables/mystery.csv: no entry in WRITERS (pipeline/report/markdown.py) says what writes it"
    ]
    (folder / "tables" / "mystery.csv").unlink()
    (folder / "tables" / "finals.csv").write_text("a\n")  # a known kind of file: the index lists it
    assert md.check_report(folder) == ["TABLES.md: Index (index) is stale: run `python -m pipeline figures`"]


def test_every_block_is_labelled_once_and_names_known_writers():
    labels = [b.label for b in md.BLOCKS.values()]
    assert len(labels) == len(set(labels))
    for name, block in md.BLOCKS.items():
        for source in block.sources:
            assert md.writer_of(source) is not None, (name, source)
    assert (
        blocks._steps(25_000) == "25k" and blocks._steps(1_000_000) == "1M" and blocks._steps(1_000_113) == "1,000,113"
    )
