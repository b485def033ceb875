"""The content-addressed memo (pipeline.engine.memo): a value comes back only as it was put, under
exactly its parts; anything else reads as absent, so the caller recomputes it."""

from __future__ import annotations

import json

import pytest

from pipeline.engine.memo import Memo

PARTS = {"red": {"policy": "ab" * 32}, "env": {"n_per_team": 3, "enemy": "hold"}, "episodes": 200}
VALUE = {"win_rate": 0.25, "draw_rate": 0.5, "loss_rate": 0.25, "kills": 1.0 / 3.0}


def entry(memo: Memo):
    (path,) = list(memo.root.rglob("*.json"))
    return path


def test_a_value_comes_back_exactly_under_its_parts_only(tmp_path):
    memo = Memo(tmp_path, "crossplay")
    assert memo.get(PARTS) is None
    memo.put(PARTS, VALUE)
    assert memo.get(PARTS) == VALUE and memo.get(PARTS)["kills"] == 1.0 / 3.0  # bit for bit
    assert memo.get({**PARTS, "episodes": 100}) is None
    assert Memo(tmp_path, "other").get(PARTS) is None  # a kind of its own
    assert (memo.hits, memo.misses) == (2, 2)


def test_no_root_keeps_nothing(tmp_path):
    memo = Memo(None, "crossplay")
    memo.put(PARTS, VALUE)
    assert memo.get(PARTS) is None and not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "damage",
    [
        lambda e: "not json",
        lambda e: json.dumps({**e, "value": {**e["value"], "win_rate": 0.75}}),  # the checksum no longer matches
        lambda e: json.dumps({**e, "parts": {**e["parts"], "episodes": 1}}),  # another pair's entry
        lambda e: json.dumps({**e, "format": "uav-swarm-memo/0"}),
        lambda e: json.dumps({k: v for k, v in e.items() if k != "sha256"}),
    ],
    ids=["truncated", "value", "parts", "format", "no_checksum"],
)
def test_an_entry_that_is_not_whole_reads_as_absent_and_is_rewritten(tmp_path, damage):
    memo = Memo(tmp_path, "crossplay")
    memo.put(PARTS, VALUE)
    path = entry(memo)
    path.write_text(damage(json.loads(path.read_text())))
    assert memo.get(PARTS) is None
    memo.put(PARTS, VALUE)
    assert memo.get(PARTS) == VALUE


def test_a_non_finite_value_is_refused(tmp_path):
    with pytest.raises(ValueError):
        Memo(tmp_path, "crossplay").put(PARTS, {"win_rate": float("nan")})
