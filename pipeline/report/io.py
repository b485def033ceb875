"""Atomic writers for the report's outputs: a reader sees the old file or the new one.

Every output is written to a temporary file beside its destination and renamed onto it with
`os.replace`, so an interrupted `python -m pipeline figures` never leaves a torn PNG, CSV or
parquet file. CSVs use one float format and no index, and PNGs carry no metadata, so the
same table gives byte-identical files.
"""

from __future__ import annotations

import io
import os
from pathlib import Path

import pandas as pd

from pipeline.core.io import atomic_write

PNG_DPI = 150  # fixed, so regenerated figures are byte-identical
PNG_METADATA = {"Software": None}  # matplotlib writes its version here otherwise
CSV_FLOAT = "%.6g"


def write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` atomically (temporary file in the same folder, then rename)."""
    return atomic_write(path, lambda f: f.write(data))


def write_text(path: str | os.PathLike, text: str) -> Path:
    return write_bytes(path, text.encode())


def write_csv(path: str | os.PathLike, df: pd.DataFrame) -> Path:
    """The table as CSV: no index, floats as %.6g, missing values as empty fields."""
    return write_text(path, df.to_csv(index=False, float_format=CSV_FLOAT, na_rep="", lineterminator="\n"))


def with_published(path: str | os.PathLike, fresh: pd.DataFrame, keys: list[str]) -> pd.DataFrame:
    """`fresh` and the rows of the published CSV at `path` whose `keys` no fresh row holds.

    A stage whose tables are written from every done run in the cache publishes in parts (a
    new session's cache holds only the runs it ran): a part replaces the rows of its own runs
    and keeps the others', where rebuilding from the cache alone would drop them."""
    path = Path(path)
    if not path.is_file():
        return fresh
    old = pd.read_csv(path)
    if old.empty or not set(keys) <= set(old.columns):
        return fresh
    held = set(fresh[keys].itertuples(index=False, name=None))
    kept = old[[row not in held for row in old[keys].itertuples(index=False, name=None)]]
    if kept.empty:
        return fresh
    if fresh.empty:
        return kept.reset_index(drop=True)
    dtypes = {c: t for c, t in fresh.dtypes.items() if c in kept.columns}
    return pd.concat([kept.astype(dtypes), fresh], ignore_index=True)


def write_parquet(path: str | os.PathLike, df: pd.DataFrame) -> Path:
    buf = io.BytesIO()
    df.to_parquet(buf, index=False)
    return write_bytes(path, buf.getvalue())


def save_png(path: str | os.PathLike, fig) -> Path:
    """A matplotlib Figure (with an Agg canvas attached) as a metadata-free PNG at PNG_DPI."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=PNG_DPI, metadata=PNG_METADATA)
    return write_bytes(path, buf.getvalue())
