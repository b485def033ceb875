"""A tiny run learns something checkable, and a run writes its outputs."""

import pandas as pd
import pytest
import torch

from pipeline.agents.base import DDPGConfig
from pipeline.core import checkpoint as ckpt
from pipeline.env import SwarmConfig
from pipeline.training.config import TrainConfig
from pipeline.training.train import train

# One red UAV against a blue UAV that flies straight and never fires, starting 1.2 km apart
# with headings jittered by up to 45 degrees: red wins by turning toward it and firing when
# it is in the sector. An untrained greedy policy rarely does both.
DUEL = SwarmConfig(n_per_team=1, enemy="idle", max_steps=50, x_min=-600.0, x_max=600.0, jitter_heading_deg=45.0)


@pytest.mark.parametrize("algo", ["iddpg", "maddpg"])
def test_tiny_duel_win_rate_rises_well_above_its_start(tmp_path, algo):
    cfg = TrainConfig(
        algo=algo,
        seed=0,
        steps=8000,
        num_envs=32,
        eval_every=4000,
        eval_episodes=50,
        ckpt_every=10**9,
        record=False,
        env=DUEL,
        learner=DDPGConfig(learning_starts=500, update_every=10, batch_size=64, buffer_size=20_000),
    )
    table = train(cfg, tmp_path, progress=False)
    start, end = table.win_rate.iloc[0], table.win_rate.iloc[-1]
    assert end >= 0.8 and end - start >= 0.5, table[["env_steps", "win_rate", "kills"]]


def test_run_writes_table_weights_and_recordings(tmp_path, tiny_run):
    cfg = tiny_run(steps=1600, eval_every=800, record=True)
    table = train(cfg, tmp_path, progress=False)
    on_disk = pd.read_parquet(tmp_path / "eval.parquet")
    assert on_disk.env_steps.tolist() == [0, 800, 1600] == table.env_steps.tolist()
    for col in (
        "win_rate",
        "draw_rate",
        "loss_rate",
        "mean_return",
        "kills",
        "losses",
        "update_time_s",
        "updates",
        "loss/critic",
        "algo",
        "n_per_team",
        "seed",
    ):
        assert col in on_disk.columns
    rates = on_disk[["win_rate", "draw_rate", "loss_rate"]].sum(axis=1)
    assert ((rates - 1).abs() < 1e-9).all()
    final = torch.load(tmp_path / "final.pt", weights_only=True)  # the verified frame
    assert final["format"] == ckpt.FORMAT
    assert set(ckpt.load(tmp_path / "final.pt")["learner"]) >= {"actor", "critic", "actor_opt"}
    assert (tmp_path / "eval_episode.rrd").stat().st_size > 0 and (tmp_path / "curves.rrd").stat().st_size > 0
    assert (tmp_path / "config.json").exists()
    assert not (tmp_path / "ckpt").exists()  # replay dropped at the end
    again = train(cfg, tmp_path, progress=False)  # finished: nothing retrained
    assert again.equals(table)
