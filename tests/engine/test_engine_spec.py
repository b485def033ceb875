"""RunSpec keys: what changes a key, what does not, and what a spec refuses."""

from __future__ import annotations

import pickle

import pytest

from pipeline.engine import RunSpec, Stage, build_plan, get_profile
from pipeline.engine.toy import COUNT, toy_stages

BASE = {"steps": 3, "scale": 1, "env_steps": 10, "tag": "t"}


def spec(**kw) -> RunSpec:
    args = {"stage": "s", "name": "r", "fn": COUNT, "config": BASE, "seed": 0, "code_version": "1"} | kw
    return RunSpec(**args)


def test_key_is_stable_and_short():
    a, b = spec(), spec(config=dict(reversed(list(BASE.items()))))
    assert a.key() == b.key()  # key order does not matter
    assert len(a.key()) == 16 and int(a.key(), 16) >= 0
    assert spec(config={**BASE, "tag": ("x", 1)}).config["tag"] == ["x", 1]  # JSON-resolved


@pytest.mark.parametrize(
    "change",
    [
        {"config": {**BASE, "scale": 2}},
        {"seed": 1},
        {"code_version": "2"},
        {"fn": "pipeline.engine.toy:sum_run"},
    ],
)
def test_key_changes_with_what_determines_outputs(change):
    assert spec(**change).key() != spec().key()


def test_key_ignores_labels_and_follows_inputs():
    assert spec(stage="other", name="x").key() == spec().key()
    up1, up2 = spec(), spec(seed=7)
    a = spec(fn="pipeline.engine.toy:sum_run", config={"weight": 1}, inputs={"root": up1})
    b = spec(fn="pipeline.engine.toy:sum_run", config={"weight": 1}, inputs={"root": up2})
    c = spec(fn="pipeline.engine.toy:sum_run", config={"weight": 1}, inputs={"other": up1})
    assert len({a.key(), b.key(), c.key()}) == 3
    assert pickle.loads(pickle.dumps(a)).key() == a.key()


@pytest.mark.parametrize(
    "bad, message",
    [
        ({"config": {"x": float("nan")}}, "plain JSON"),
        ({"config": {"x": object()}}, "plain JSON"),
        ({"fn": "no_colon_here"}, "importable path"),
        ({"name": "a/b"}, "name"),
        ({"seed": 1.5}, "seed"),
        ({"inputs": {"x": "not a spec"}}, "RunSpec"),
    ],
)
def test_bad_specs_are_refused(bad, message):
    with pytest.raises(ValueError, match=message):
        spec(**bad)


def test_plan_dedups_and_orders_inputs_first():
    plan = build_plan(toy_stages(), get_profile("smoke"))
    assert len(plan.runs) == 11  # 4 roots + 2 more sweep + 4 consumers + 1 report
    order = list(plan.runs)
    for key, s in plan.runs.items():
        for inp in s.inputs.values():
            assert order.index(inp.key()) < order.index(key)
    shared = [k for k in plan.declared["roots"] if k in plan.declared["sweep"]]
    assert [plan.runs[k].name for k in shared] == ["count_x1_s0", "count_x1_s1"]


def test_plan_refuses_one_label_for_two_runs():
    def runs(profile):
        return [stage.run("same", COUNT, BASE, 0), stage.run("same", COUNT, BASE, 1)]

    stage = Stage("dup", "1", runs)
    with pytest.raises(ValueError, match="dup/same is declared twice"):
        build_plan([stage], get_profile("smoke"))


def test_select_pulls_in_upstream_runs_only():
    plan = build_plan(toy_stages(), get_profile("smoke"), select=["consumers"])
    assert {plan.runs[k].stage for k in plan.runs} == {"roots", "consumers"}
    assert len(plan.runs) == 8 and list(plan.declared) == ["roots", "consumers"]
    with pytest.raises(ValueError, match="unknown stage.*'nope'"):
        build_plan(toy_stages(), get_profile("smoke"), select=["nope"])


def test_runs_patterns_keep_matching_runs_and_their_inputs_with_the_full_graphs_keys():
    full = build_plan(toy_stages(), get_profile("smoke"))
    plan = build_plan(toy_stages(), get_profile("smoke"), only=["consumers/sum_x2_*", "sweep/count_x3_s1"])
    names = sorted(plan.runs[k].label for k in plan.runs)
    # the two scale-2 sums pull in their count runs; the sweep pattern matches one run
    assert names == [
        "consumers/sum_x2_s0",
        "consumers/sum_x2_s1",
        "roots/count_x2_s0",
        "roots/count_x2_s1",
        "roots/count_x3_s1",
    ]  # the toy labels every count run roots/
    assert set(plan.runs) <= set(full.runs)  # the same keys a full reproduce runs
    assert list(plan.declared) == ["roots", "sweep", "consumers"]
    # a run shared by two stages matches under either stage's name
    shared = build_plan(toy_stages(), get_profile("smoke"), only=["sweep/count_x1_s0"])
    assert [shared.runs[k].label for k in shared.runs] == ["roots/count_x1_s0"]
    with pytest.raises(ValueError, match=r"--runs 'consumers/nope\*': no run"):
        build_plan(toy_stages(), get_profile("smoke"), only=["consumers/sum_x1_s0", "consumers/nope*"])
    # combined with --stages: patterns only see the selected stages' runs
    with pytest.raises(ValueError, match="no run of the selected stages"):
        build_plan(toy_stages(), get_profile("smoke"), select=["roots"], only=["consumers/*"])
