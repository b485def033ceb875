"""The pretrained low level: inside its macro's subset, a verified file, and it learns."""

import numpy as np
import pytest
import torch

from pipeline.core import checkpoint as ckpt
from pipeline.env import SwarmConfig
from pipeline.hierarchy import SUBSETS, MacroBatch, random_policy
from pipeline.hierarchy.skill_quality import skill_quality
from pipeline.hierarchy.skills import (
    SkillNet,
    Skills,
    SkillsError,
    load_skills,
    random_low_level,
    save_skills,
    skills_header,
)
from pipeline.training.pretrain import PretrainConfig, pretrain

TINY = SwarmConfig(n_per_team=2, obstacles=True, max_steps=40, x_min=-700.0, x_max=700.0)


def test_low_level_never_leaves_its_macros_subset_or_the_action_mask():
    net = SkillNet(hidden=(16,), seed=1)
    with torch.no_grad():
        for b in net.biases:  # a strong preference for fire and turning left everywhere
            b[..., 5] += 5.0
            b[..., 1] += 3.0
    skills = Skills(net)
    sim = MacroBatch(TINY, num_envs=16, seed=4, interval=3, fire_interrupt=True)
    view = sim.reset()
    seen = {"rows": 0, "fired": 0}

    def check(p):
        live = p.before.alive[:, :2]
        assert np.all(p.low_mask[np.arange(16)[:, None], np.arange(2)[None, :], p.actions] == 1)
        assert np.all(SUBSETS[p.macro, p.actions] == 1)
        seen["rows"] += int(live.sum())
        seen["fired"] += int((p.actions[live] == 5).sum())

    draw = random_policy(salt=3)
    for _ in range(30):
        view = sim.step(draw(TINY, view.swarm, view.macro_mask), skills, on_step=check).view
    assert seen["rows"] > 500 and 0 < seen["fired"] < seen["rows"]  # fire only where it may


def test_skills_file_round_trips_and_loads_with_weights_only(tmp_path):
    net = SkillNet(hidden=(8, 8), seed=2)
    path = save_skills(net, {"note": "test"}, tmp_path / "skills.pt")
    back = load_skills(path)
    x = np.random.default_rng(0).normal(size=(50, 27)).astype(np.float32)
    macro = np.arange(50) % 5
    assert np.allclose(back.q(x, macro), Skills(net).q(x, macro), atol=1e-6)
    assert back.header["note"] == "test" and back.header["hidden"] == [8, 8]
    frame = torch.load(path, weights_only=True)
    assert frame["format"] == ckpt.FORMAT


@pytest.mark.parametrize("damage", ["flip", "truncate", "features", "missing"])
def test_a_bad_skills_file_gives_a_clear_error(tmp_path, damage):
    path = tmp_path / "skills.pt"
    net = SkillNet(hidden=(8,), seed=0)
    if damage == "features":  # a file made for another intrinsic observation
        ckpt.save(
            {"header": {**skills_header(), "features": ["alive"], "hidden": [8]}, "state": net.state_dict()}, path
        )
        match = "another features"
    else:
        save_skills(net, {}, path)
        data = bytearray(path.read_bytes())
        if damage == "flip":
            data[len(data) // 2] ^= 0xFF
        elif damage == "truncate":
            data = data[:-200]
        path.write_bytes(bytes(data))
        match = "corrupt"
        if damage == "missing":
            path.unlink()
            match = "does not exist"
    with pytest.raises(SkillsError, match=match) as err:
        load_skills(path)
    assert str(path) in str(err.value)


def test_tiny_pretraining_makes_chase_better_than_random(tmp_path):
    """Against an enemy that flies straight, a few seconds of pretraining chase well above the
    random low level, from the same probe states."""
    env = SwarmConfig(n_per_team=1, enemy="idle", max_steps=60, x_min=-900.0, x_max=900.0, jitter_heading_deg=60.0)
    cfg = PretrainConfig(
        seed=0,
        steps=12_000,
        env=env,
        num_envs=16,
        hidden=(32, 32),
        learning_starts=1000,
        update_every=8,
        batch_per_macro=64,
        eps_decay=0.6,
        quality_episodes=40,
    )
    path, table = pretrain(cfg, tmp_path, progress=False, quality=False)
    assert table is None and (tmp_path / "pretrain.parquet").exists()
    q = skill_quality(env, {"pretrained": load_skills(path), "random": random_low_level()}, episodes=40)
    chase = q[q.macro == "chase"].set_index("low_level")
    assert chase.loc["pretrained", "decisions"] > 50
    assert chase.loc["pretrained", "dist_change_m"] < chase.loc["random", "dist_change_m"] - 100, chase
    assert chase.loc["pretrained", "r_int"] > chase.loc["random", "r_int"] + 0.05, chase


def test_pretrain_command_writes_the_skills_and_reuses_a_finished_folder(tmp_path, capsys):
    from pipeline.cli import main

    argv = [
        "pretrain",
        "--out",
        str(tmp_path),
        "--steps",
        "3000",
        "--seed",
        "1",
        "--num-envs",
        "8",
        "--quality-episodes",
        "0",
        "--no-progress",
        "--set",
        "hidden=16",
        "--set",
        "learning_starts=500",
    ]
    assert main(argv) == 0
    skills = load_skills(tmp_path / "skills.pt")
    assert skills.header["config"]["steps"] == 3000 and skills.header["config"]["hidden"] == [16]
    assert skills.header["env_steps"] >= 3000 and skills.header["updates"] > 0
    stamp = (tmp_path / "skills.pt").stat().st_mtime_ns
    assert main(argv) == 0  # finished: nothing retrained
    assert (tmp_path / "skills.pt").stat().st_mtime_ns == stamp
    assert main(argv[:-2] + ["--set", "no_such_field=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: --set no_such_field=1")
