"""A run refuses bad settings and bad folders before it writes anything, stops when its
numbers go non-finite, and never deletes what it did not create (issue: trustworthy runs)."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from pipeline.agents.base import DDPGConfig, DDPGLearner
from pipeline.agents.hmaddpg import HierarchyConfig
from pipeline.cli import main
from pipeline.core.errors import ConfigError, UserError
from pipeline.core.finite import TrainingDiverged
from pipeline.core.io import FolderBusy, folder_lock
from pipeline.training.config import TrainConfig
from pipeline.training.pretrain import PretrainConfig, pretrain
from pipeline.training.train import train

ROOT = Path(__file__).resolve().parents[2]


# ---- every field is checked, with its name ------------------------------------------------


@pytest.mark.parametrize(
    "cls, changes, pattern",
    [
        (DDPGConfig, {"gumbel_temperature": 0}, r"DDPGConfig.gumbel_temperature must be in \(0, 1000\], got 0"),
        (DDPGConfig, {"lr_actor": 1e30}, r"DDPGConfig.lr_actor must be in \(0, 1\]"),
        (DDPGConfig, {"lr_actor": float("nan")}, r"DDPGConfig.lr_actor must be a finite number"),
        (DDPGConfig, {"lr_actor": -1.0}, r"DDPGConfig.lr_actor must be in \(0, 1\]"),
        (DDPGConfig, {"grad_clip": -1.0}, r"DDPGConfig.grad_clip must be in \[0, "),
        (DDPGConfig, {"gamma": 1.5}, r"DDPGConfig.gamma must be in \[0, 1\]"),
        (DDPGConfig, {"batch_size": 0}, r"DDPGConfig.batch_size must be in \[1, "),
        (DDPGConfig, {"hidden": (128, 0)}, r"DDPGConfig.hidden must be in \[1, "),
        (DDPGConfig, {"action_mask": 1}, r"DDPGConfig.action_mask must be a bool"),
        (DDPGConfig, {"lr_critic": "1e-3"}, r"DDPGConfig.lr_critic must be a number, got '1e-3'"),
        (DDPGConfig, {"bogus": 1}, r"unknown DDPGConfig field\(s\): bogus"),
        (HierarchyConfig, {"interval": 0}, r"HierarchyConfig.interval must be in \[1, "),
        (HierarchyConfig, {"reward": "mean"}, r"HierarchyConfig.reward must be one of 'agent', 'team'"),
        (HierarchyConfig, {"skills": 5}, r"HierarchyConfig.skills must be a string"),
        (PretrainConfig, {"lr": 0.0}, r"PretrainConfig.lr must be in \(0, 1\]"),
        (PretrainConfig, {"eps_end": 2.0}, r"PretrainConfig.eps_end must be in \[0, 1\]"),
        (PretrainConfig, {"reward_form": "sparse"}, r"PretrainConfig.reward_form must be one of"),
        (PretrainConfig, {"grad_clip": 0.0}, r"PretrainConfig.grad_clip must be in \(0, "),
        (TrainConfig, {"steps": 0}, r"TrainConfig.steps must be >= 1"),
        (TrainConfig, {"algo": "ppo"}, r"TrainConfig.algo must be one of"),
        (TrainConfig, {"seed": -1}, r"TrainConfig.seed must be >= 0"),
        (TrainConfig, {"learner": {"lr_actor": 1.0}}, r"TrainConfig.learner must be a DDPGConfig"),
    ],
)
def test_bad_values_are_refused_by_name(cls, changes, pattern):
    with pytest.raises(ConfigError, match=pattern) as err:
        cls(**changes)
    assert isinstance(err.value, TypeError) and isinstance(err.value, ValueError)


def test_from_dict_names_nested_fields():
    d = TrainConfig(algo="hmaddpg").to_dict()
    d["learner"]["gumbel_temperature"] = 0.0
    with pytest.raises(ConfigError, match="gumbel_temperature"):
        TrainConfig.from_dict(d)
    d = TrainConfig().to_dict()
    d["env"]["dt"] = 1e308
    with pytest.raises(ConfigError, match=r"SwarmConfig.dt must be in \(0, 10\]"):
        TrainConfig.from_dict(d)


def test_bounds_leave_the_config_dicts_alone():
    """The bounds live in field metadata: the dicts (and so the run keys) are as before."""
    d = TrainConfig(algo="hmaddpg").to_dict()
    assert d["learner"]["hidden"] == [128, 128] and d["hierarchy"]["interval"] == 5
    assert TrainConfig.from_dict(d).to_dict() == d


# ---- nothing written for a refused run ------------------------------------------------------


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "pipeline", *args], cwd=cwd, capture_output=True, text=True, timeout=120
    )


@pytest.mark.parametrize(
    "setting", ["gumbel_temperature=0", "lr_actor=1e30", "lr_actor=nan", "lr_actor=-1", "grad_clip=-1", "learner.tau=0"]
)
def test_train_refuses_a_bad_setting_before_writing(tmp_path, setting, capsys):
    out = tmp_path / "run"
    assert (
        main(["train", "--algo", "maddpg", "--scale", "3", "--steps", "200", "--out", str(out), "--set", setting]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    field = setting.split("=")[0].removeprefix("learner.")
    assert len(err) == 1 and err[0].startswith(f"error: --set {setting}: DDPGConfig.{field} must be")
    assert not out.exists()


def test_reproduce_refuses_a_bad_learner_value_before_writing(tmp_path, capsys):
    results = tmp_path / "results"
    assert (
        main(["reproduce", "--profile", "smoke", "--results", str(results), "--set", "learner.gumbel_temperature=0"])
        == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "DDPGConfig.gumbel_temperature must be in (0, 1000], got 0" in err[0]
    assert not results.exists()


def test_a_bad_skills_file_is_refused_before_writing(tmp_path, tiny_run):
    bad = tmp_path / "skills.pt"
    bad.write_bytes(b"not a skills file")
    cfg = tiny_run(algo="hmaddpg", hierarchy=HierarchyConfig(skills=str(bad)))
    with pytest.raises(UserError, match="skills.pt"):
        train(cfg, tmp_path / "run", progress=False)
    assert not (tmp_path / "run").exists()
    with pytest.raises(UserError, match="missing.pt"):
        train(
            dataclasses.replace(cfg, hierarchy=HierarchyConfig(skills=str(tmp_path / "missing.pt"))),
            tmp_path / "run",
            progress=False,
        )
    assert not (tmp_path / "run").exists()


# ---- non-finite numbers stop the run ---------------------------------------------------------


def test_a_run_whose_loss_goes_nan_stops_and_is_not_finished(tmp_path, tiny_run, monkeypatch):
    real = DDPGLearner.update
    calls = {"n": 0}

    def poisoned(self, batch):
        calls["n"] += 1
        if calls["n"] == 5:  # a weight goes NaN, as a 1e30 learning rate does
            with torch.no_grad():
                next(self.actor.parameters()).fill_(float("nan"))
        return real(self, batch)

    monkeypatch.setattr(DDPGLearner, "update", poisoned)
    out = tmp_path / "run"
    with pytest.raises(TrainingDiverged, match=r"training diverged at env step \d+ \(update \d+\): loss/actor is nan"):
        train(tiny_run(), out, progress=False)
    assert not (out / "final.pt").exists()


def test_non_finite_weights_are_named(tmp_path):
    from pipeline.core.finite import check_finite_weights

    state = {"actor": {"net.0.weight": torch.zeros(3), "net.0.bias": torch.tensor([0.0, math.inf])}}
    with pytest.raises(TrainingDiverged, match=r"env step 7: tensor actor.net.0.bias holds 1 non-finite"):
        check_finite_weights(state, 7)
    check_finite_weights({"actor": {"w": torch.ones(2)}, "gen": torch.zeros(3, dtype=torch.uint8)}, 7)


# ---- --out: only folders that are the run's --------------------------------------------------


def test_out_on_a_users_folder_is_refused_and_left_intact(tmp_path, tiny_run):
    out = tmp_path / "mine"
    (out / "ckpt").mkdir(parents=True)
    (out / "ckpt" / "notes.txt").write_text("my notes")
    (out / "config.json").write_text('{"mine": true}')
    before = sorted((p.relative_to(out).as_posix(), p.read_bytes()) for p in out.rglob("*") if p.is_file())
    with pytest.raises(UserError, match="different configuration"):
        train(tiny_run(), out, progress=False)
    (out / "config.json").unlink()
    with pytest.raises(UserError, match=r"is not empty and is not a run folder \(it holds ckpt\)"):
        train(tiny_run(), out, progress=False)
    (out / "config.json").write_text('{"mine": true}')
    after = sorted((p.relative_to(out).as_posix(), p.read_bytes()) for p in out.rglob("*") if p.is_file())
    assert after == before


def test_a_refused_restart_leaves_the_old_run_as_it_was(tmp_path, tiny_run):
    out = tmp_path / "run"
    train(tiny_run(steps=400, eval_every=200, keep_checkpoint=True), out, progress=False)
    config = (out / "config.json").read_text()
    files = {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(UserError, match="different configuration"):
        train(tiny_run(seed=4, steps=400, eval_every=200), out, progress=False)
    assert (out / "config.json").read_text() == config
    assert {p.relative_to(out).as_posix(): p.read_bytes() for p in out.rglob("*") if p.is_file()} == files


def test_a_run_removes_only_its_own_checkpoint_files(tmp_path, tiny_run):
    out = tmp_path / "run"
    cfg = tiny_run(steps=1000, eval_every=500, ckpt_every=400)
    out.mkdir()
    (out / "config.json").write_text(json.dumps(cfg.to_dict()))  # the same run: accepted
    (out / "ckpt").mkdir()
    (out / "ckpt" / "notes.txt").write_text("keep me")
    train(cfg, out, progress=False)
    assert (out / "final.pt").exists()
    assert sorted(p.name for p in (out / "ckpt").iterdir()) == ["notes.txt"]


@pytest.mark.parametrize("target", ["file", "proc"])
def test_out_that_cannot_be_a_folder_is_one_error_line(tmp_path, target):
    out = tmp_path / "a_file" if target == "file" else Path("/proc/x")
    if target == "file":
        out.write_text("x")
    r = _cli("train", "--algo", "maddpg", "--scale", "3", "--steps", "200", "--out", str(out), cwd=ROOT)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and str(out) in lines[0]


def test_a_folder_another_process_runs_is_refused(tmp_path, tiny_run):
    out = tmp_path / "run"
    out.mkdir()
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from pipeline.core.io import folder_lock\n"
            "with folder_lock(sys.argv[1]):\n print('held', flush=True); time.sleep(60)",
            str(out),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderBusy, match="in use by another running process"):
            train(tiny_run(), out, progress=False)
    finally:
        holder.kill()
        holder.wait()
    assert [p.name for p in out.iterdir()] == [".lock"]
    with folder_lock(out):  # released by the kernel when the holder died
        pass


def test_pretrain_refuses_a_users_folder(tmp_path):
    out = tmp_path / "mine"
    out.mkdir()
    (out / "notes.txt").write_text("x")
    with pytest.raises(UserError, match="is not empty and is not a run folder"):
        pretrain(PretrainConfig(steps=100), out, progress=False)
    assert [p.name for p in out.iterdir()] == ["notes.txt"]


def test_a_pretraining_rebuilt_writes_the_same_skills_file(tmp_path):
    """No timing in skills.pt: the h-MADDPG runs that fly it match it by SHA-256 (resume)."""
    from pipeline.core.io import sha256_file

    cfg = PretrainConfig(steps=1500, num_envs=8, learning_starts=500, hidden=(16,), quality_episodes=1)
    a, _ = pretrain(cfg, tmp_path / "a", progress=False, quality=False)
    b, _ = pretrain(cfg, tmp_path / "b", progress=False, quality=False)
    assert sha256_file(a) == sha256_file(b)
