"""Published policies (pipeline.zoo): export, load with weights_only, evaluate as the run did,
fly blue, name as an enemy, and the `play`/`record` commands. Fixtures: conftest.py."""

from __future__ import annotations

import dataclasses
import shutil

import numpy as np
import pytest
import torch

from pipeline import zoo
from pipeline.cli import main
from pipeline.core import checkpoint as ckpt
from pipeline.core.errors import ConfigError
from pipeline.env import SwarmBatch, SwarmConfig
from pipeline.env.mirror import mirror_state

STATS = ("win_rate", "draw_rate", "loss_rate", "mean_return", "kills", "losses", "mean_length")


def test_policy_file_is_plain_weights_only(store):
    root, _ = store
    d = torch.load(root / "store" / "train" / "hmaddpg" / zoo.POLICY_FILE, weights_only=True)
    assert d["format"] == zoo.POLICY_FORMAT and d["algo"] == "hmaddpg"
    assert all(isinstance(v, torch.Tensor) for v in d["actor"].values())
    assert d["config"]["hierarchy"]["skills"] is None and len(d["skills_sha256"]) == 64
    assert d["source"]["run"] == "hmaddpg_2v2_s3" and d["source"]["env_steps"] >= 1200
    skills = root / "store" / "skills" / f"{d['skills_sha256']}.pt"
    assert zoo.policy.file_sha256(skills) == d["skills_sha256"]


@pytest.mark.parametrize("algo", ["maddpg", "hmaddpg"])
def test_evaluate_is_the_runs_final_evaluation(published, algo):
    policies, runs = published
    p = policies[algo]
    assert p.config.algo == algo and p.config.env.n_per_team == 2
    got = p.evaluate_as_run()
    final = runs[algo].iloc[-1]
    assert {k: got[k] for k in STATS} == {k: float(final[k]) for k in STATS}


def test_export_writes_the_same_bytes(store, tmp_path):
    root, _ = store
    zoo.export_policy(
        root / "runs" / "maddpg", tmp_path, {"profile": "smoke", "stage": "train", "run": "maddpg_2v2_s3"}
    )
    assert (tmp_path / zoo.POLICY_FILE).read_bytes() == (
        root / "store" / "train" / "maddpg" / zoo.POLICY_FILE
    ).read_bytes()


@pytest.mark.parametrize("algo", ["maddpg", "hmaddpg"])
def test_learned_enemy_by_content(published, algo):
    policies, _ = published
    p = policies[algo]
    env = p.config.env
    cfg = zoo.with_enemy(env, p)
    assert cfg.enemy == f"policy:{p.sha256}"
    stats = policies["maddpg"].evaluate(cfg, 6, seed=4)
    assert stats["win_rate"] + stats["draw_rate"] + stats["loss_rate"] == pytest.approx(1.0)
    # flying blue is flying red on the mirrored state, slots reversed
    sim = SwarmBatch(env, 4, seed=9)
    sim.reset()
    blue = p.team_policy()(env, sim.state, 1)
    red_side = p.red_team()(env, mirror_state(env, sim.state))
    np.testing.assert_array_equal(blue, red_side[:, ::-1])


def test_bad_references(published, tmp_path):
    policies, _ = published
    with pytest.raises(ConfigError, match="policy:<ref>"):
        SwarmConfig(enemy="policy:abc")
    with pytest.raises(zoo.PolicyError, match="no published policy"):
        SwarmBatch(SwarmConfig(enemy="policy:" + "0" * 64), 1)
    with pytest.raises(ValueError, match="trained at scale 2 .2v2. and cannot fly scale 3"):
        policies["maddpg"].evaluate(SwarmConfig(n_per_team=3), 2, 0)
    bad = tmp_path / "policy.pt"
    bad.write_bytes(policies["maddpg"].path.read_bytes()[:500])
    with pytest.raises(zoo.PolicyError, match="not a readable policy file"):
        zoo.load_policy(bad)


def test_find_policy_follows_files_that_move_and_stores_that_change(store, tmp_path, monkeypatch):
    # find_policy remembers where it found a hash; that memory must never outlive the file or its store
    root, _ = store
    src = root / "store" / "train" / "maddpg" / "policy.pt"
    sha = zoo.policy.file_sha256(src)
    monkeypatch.setattr(zoo.policy, "_GIVEN", {})  # other tests gave this file by path
    first, second = tmp_path / "a", tmp_path / "b"
    (first / "x").mkdir(parents=True)
    (first / "x" / "policy.pt").write_bytes(src.read_bytes())
    monkeypatch.setenv(zoo.policy.STORE_ENV, str(first))
    assert zoo.find_policy(sha) == first / "x" / "policy.pt"
    (first / "x").rename(first / "y")  # moved within its store: found again where it lies now
    assert zoo.find_policy(sha) == first / "y" / "policy.pt"
    (second / "z").mkdir(parents=True)
    (second / "z" / "policy.pt").write_bytes(src.read_bytes())
    monkeypatch.setenv(zoo.policy.STORE_ENV, str(second))  # the first store is no longer searched
    assert zoo.find_policy(sha) == second / "z" / "policy.pt"
    (second / "z" / "policy.pt").unlink()
    with pytest.raises(zoo.PolicyError, match="no published policy has this SHA-256"):
        zoo.find_policy(sha)


def test_play_prints_the_rates_of_evaluate(published, capsys):
    policies, _ = published
    p = policies["hmaddpg"]
    assert (
        main(["play", "--policy", f"policy:{p.sha256}", "--enemy", "pursuit", "--episodes", "5", "--seed", "77"]) == 0
    )
    line = capsys.readouterr().out.strip()
    want = p.evaluate(dataclasses.replace(p.config.env, enemy="pursuit"), 5, 77)
    assert line.endswith(
        f"win_rate {want['win_rate']:.4f}  draw_rate {want['draw_rate']:.4f}  loss_rate {want['loss_rate']:.4f}"
    )
    assert main(["play", "--policy", str(p.path.parent / "nothing")]) == 2
    assert capsys.readouterr().err.startswith(f"error: --policy {p.path.parent / 'nothing'}: no such file or folder")


def test_record_flies_a_published_policy(published, tmp_path, capsys):
    policies, _ = published
    out = tmp_path / "ep.rrd"
    assert main(["record", "--policy", str(policies["hmaddpg"].path), "--enemy", "idle", "--out", str(out)]) == 0
    assert out.stat().st_size > 1000 and "wrote" in capsys.readouterr().out
    assert (
        main(["record", "--policy", str(policies["hmaddpg"].path), "--scale", "5", "--out", str(out), "--force"]) == 2
    )
    assert "--scale 5: policy hmaddpg_2v2_s3 was trained at scale 2" in capsys.readouterr().err


COMMITTED = zoo.policy.catalog_of(zoo.policy.REPO_STORE)
# one policy per stage folder and scale plays: evaluating each of the ~80 would cost a minute
PLAYED = list({(e.path.parent.parent.name, e.scale, e.obstacles): e for e in COMMITTED}.values())


def test_every_committed_policy_loads_as_its_catalog_says():
    for entry in COMMITTED:
        p = zoo.load_policy(entry.path)
        assert p.sha256 == entry.sha256 and p.config.env.n_per_team == entry.scale, entry.name


@pytest.mark.parametrize("entry", PLAYED, ids=[e.name for e in PLAYED])
def test_committed_policies_play_as_they_evaluate(entry, capsys):
    """A published policy of every stage folder and scale loads from the repository and `play`
    prints the rates of `evaluate` (the must-show runs 500 episodes on seed 77000; 5 here)."""
    p = zoo.load_policy(entry.path)
    want = p.evaluate(dataclasses.replace(p.config.env, enemy="pursuit"), 5, 77000)
    args = ["play", "--policy", str(entry.path), "--enemy", "pursuit", "--episodes", "5", "--seed", "77000"]
    assert main(args) == 0
    assert (
        capsys.readouterr()
        .out.strip()
        .endswith(
            f"win_rate {want['win_rate']:.4f}  draw_rate {want['draw_rate']:.4f}  loss_rate {want['loss_rate']:.4f}"
        )
    )


def test_a_run_trained_elsewhere_exports_from_the_skills_copy_beside_it(store, tmp_path):
    """final.pt names the skills by the trainer's path; a run pulled to another machine
    (stages.runs keeps skills/<sha256>.pt beside it) exports the same bytes from its copy."""
    root, _ = store
    source = {"profile": "smoke", "stage": "train", "run": "hmaddpg_2v2_s3"}
    zoo.export_policy(root / "runs" / "hmaddpg", tmp_path / "here", source)
    pulled = tmp_path / "pulled"
    shutil.copytree(root / "runs" / "hmaddpg", pulled)
    final = ckpt.load(pulled / "final.pt")
    final["config"]["hierarchy"]["skills"] = str(tmp_path / "elsewhere" / "skills.pt")  # not on this machine
    ckpt.save(final, pulled / "final.pt")
    with pytest.raises(zoo.PolicyError, match="no skills file"):
        zoo.export_policy(pulled, tmp_path / "without", source)
    sha = final["skills_sha256"]
    shutil.copytree(root / "store" / "skills", pulled / zoo.SKILLS_DIR)
    assert (pulled / zoo.SKILLS_DIR / f"{sha}.pt").is_file()
    zoo.export_policy(pulled, tmp_path / "there", source)
    assert (tmp_path / "there" / zoo.POLICY_FILE).read_bytes() == (tmp_path / "here" / zoo.POLICY_FILE).read_bytes()
