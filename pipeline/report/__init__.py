"""Statistics and figures of the paper's experiments, read from results/ alone.

Compute steps never plot and plot steps never compute: the stages write the tidy tables
(`table.collect` -> results/runs.parquet, results/references.parquet), and the report reads
them back (`python -m pipeline figures`, `pipeline/cli/figures.py`).

- `table`: the tables' schema, `validate`, `collect`, `load_runs`, `load_references`;
- `stats`: window-3 moving average, Student-t bands over seeds, final rates, IQM and
  probability of improvement with stratified bootstrap intervals;
- `figures`: Fig. 3-9 (PNG + CSV of the plotted numbers);
- `recording`: the Fig. 4 episode read back from its .rrd file;
- `table1`: Table 1 beside the paper's numbers, and the aggregate across tasks;
- `markdown`, `blocks`: the generated tables of results/REPORT.md, results/TABLES.md and the
  README (`markdown` rewrites the marked blocks, `blocks` builds each table).
"""

from pipeline.report.table import (
    ALGORITHMS,
    REFERENCE_POLICIES,
    ReportError,
    RunLabels,
    SchemaError,
    collect,
    collect_tables,
    labels_from_spec,
    load_references,
    load_runs,
    validate,
    validate_references,
)

__all__ = [
    "ALGORITHMS",
    "REFERENCE_POLICIES",
    "ReportError",
    "RunLabels",
    "SchemaError",
    "collect",
    "collect_tables",
    "labels_from_spec",
    "load_references",
    "load_runs",
    "validate",
    "validate_references",
]
