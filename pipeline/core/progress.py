"""The progress bar of the loops that can run for more than a few seconds (`play`'s steps,
`calibrate`'s rows, the runs `crashes` and `masking` replay): tqdm on stderr with the settings
of `train`'s bar, shown only while someone watches a terminal, so that a log, a pipe or a
test's captured output holds only the command's own lines."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def watched() -> bool:
    """Whether stdout and stderr are both terminals (the bar draws on stderr, beside stdout)."""
    return sys.stdout.isatty() and sys.stderr.isatty()


def progress_bar(total: int, desc: str, unit: str = "step") -> tqdm:
    """A bar of `total` units, silent unless `watched()`."""
    return tqdm(total=total, desc=desc, unit=unit, unit_scale=True, dynamic_ncols=True, disable=not watched())


def progress(items: Iterable[T], desc: str, unit: str = "run") -> Iterator[T]:
    """`items`, one at a time, under a bar that counts them."""
    items = list(items)
    with progress_bar(len(items), desc, unit) as bar:
        for item in items:
            yield item
            bar.update(1)
