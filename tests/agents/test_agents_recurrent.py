"""The PPO family's recurrent option (issue 36): hidden states held per arena by the caller and
reset at an episode's start, history-dependent actions, a BPTT update that reproduces what
acting computed, a resumed run bit for bit (hidden states included, in a league too), a
published recurrent policy, and the feed-forward learner as it was before the option."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch
from run_helpers import Stop

from pipeline import zoo
from pipeline.agents import HMAPPO, IPPO, MAPPO, PPOConfig
from pipeline.agents.memory import Memory
from pipeline.agents.networks import GRUNet
from pipeline.agents.rollout import RolloutBuffer, sequences
from pipeline.core import checkpoint as ckpt
from pipeline.env import RedView, SwarmBatch, SwarmConfig, rollout
from pipeline.env.observe import view_rows
from pipeline.training.config import LeagueConfig, TrainConfig
from pipeline.training.league import Router
from pipeline.training.train import train
from pipeline.zoo.policy import export_policy

N, OBS, STATE, A, H = 3, 7, 9, 6, 8


def _learner(cls=MAPPO, **changes):
    return cls(PPOConfig(**{"recurrent": True, "hidden": (16, H), **changes}), N, OBS, STATE, A, seed=5)


def _view(rng, arena, episode, t) -> RedView:
    e = len(arena)
    mask = (rng.random((e, N, A)) < 0.6).astype(np.int8)
    mask[..., 0] = 1
    return RedView(
        obs=rng.normal(size=(e, N, OBS)).astype(np.float32),
        state=rng.normal(size=(e, N, STATE)).astype(np.float32),
        action_mask=mask,
        alive=np.ones((e, N), bool),
        arena=np.asarray(arena, np.int64),
        episode=np.asarray(episode, np.int64),
        t=np.asarray(t, np.int32),
    )


class Arenas:
    """E arenas numbered from `first`, whose episodes end where `step(done)` says."""

    def __init__(self, e: int, first: int = 0):
        self.arena = first + np.arange(e)
        self.episode = np.zeros(e, np.int64)
        self.t = np.zeros(e, np.int32)

    def view(self, rng) -> RedView:
        return _view(rng, self.arena, self.episode, self.t)

    def step(self, done: np.ndarray) -> None:
        self.t = np.where(done, 0, self.t + 1).astype(np.int32)
        self.episode = self.episode + done


def test_the_memory_resets_at_an_episode_start_and_keeps_the_arenas_a_call_leaves_out():
    m = Memory(N, H)
    states = np.arange(2 * 2 * N * H, dtype=np.float32).reshape(2, 2, N, H)
    m.store(np.array([7, 3]), np.array([1, 0]), states)
    got = m.recall(np.array([3, 9, 7, 7]), np.array([0, 0, 1, 2]), np.array([4, 4, 4, 4]))
    assert np.array_equal(got[0], states[1]) and np.array_equal(got[2], states[0])
    assert not got[1].any() and not got[3].any()  # a new arena; another episode of arena 7
    assert not m.recall(np.array([3]), np.array([0]), np.array([0])).any()  # t = 0: an episode's start

    # a team called on two interleaved subsets of its arenas flies as it does on all at once
    rng = np.random.default_rng(0)
    learner = _learner()
    whole, parts = learner.memory(), learner.memory()
    arenas = Arenas(6, first=40)
    ends = rng.random((9, 6)) < 0.2
    for t in range(9):
        view = arenas.view(rng)
        full = learner.act(view, explore=False, memory=whole)
        split = np.zeros_like(full)
        for rows in (np.array([1, 4, 5]), np.array([0, 2, 3])):
            split[rows] = learner.act(view_rows(view, rows), explore=False, memory=parts)
        assert np.array_equal(full, split), t
        np.testing.assert_allclose(parts.hidden, whole.hidden, rtol=1e-5, atol=1e-6)
        arenas.step(ends[t])
    assert ends.any()
    # an arena whose episode just began acts from zeros, whatever it flew before
    fresh = learner.memory()
    view = _view(rng, [40, 41], [5, 5], [0, 0])
    learner.act(view, explore=False, memory=whole)
    learner.act(view, explore=False, memory=fresh)
    np.testing.assert_allclose(
        whole.recall(view.arena, view.episode, view.t + 1), fresh.recall(view.arena, view.episode, view.t + 1)
    )


def _logits(learner, view: RedView, memory: Memory | None) -> np.ndarray:
    """The actor's logits for `view`, from the states `memory` holds for it where recurrent."""
    with torch.no_grad():
        obs = torch.from_numpy(view.obs)
        if memory is None:
            return learner.actor(obs).numpy()
        h = memory.recall(view.arena, view.episode, view.t)
        return learner.actor([obs], torch.from_numpy(h[:, 0]))[0].numpy()


def test_a_recurrent_learners_policy_depends_on_its_history_and_a_feed_forward_ones_does_not():
    rng = np.random.default_rng(1)
    arena, episode = np.arange(64), np.zeros(64, np.int64)
    final = _view(rng, arena, episode, [3] * 64)  # the same view after either history
    for learner in (_learner(), MAPPO(PPOConfig(), N, OBS, STATE, A, seed=5)):
        logits = []
        for history in (1, 2):
            h_rng, memory = np.random.default_rng(history), learner.memory()
            for t in range(3):
                learner.act(_view(h_rng, arena, episode, [t] * 64), explore=False, memory=memory)
            logits.append(_logits(learner, final, memory))
            greedy = learner.act(final, explore=False, memory=memory)
            assert np.array_equal(greedy, np.where(final.action_mask > 0, logits[-1], -np.inf).argmax(-1))
        if learner.cfg.recurrent:
            assert np.abs(logits[0] - logits[1]).max(-1).min() > 1e-4  # every agent's policy differs
        else:
            assert np.array_equal(logits[0], logits[1])


def _recurrent_rollout(learner, T: int, E: int, rng) -> tuple:
    """A rollout of T rows of E arenas acted on by `learner` (episodes ending at random rows),
    and the memory it acted with."""
    buf = RolloutBuffer(T, E, N, OBS, STATE, A, keep_state=learner.uses_state, hidden=H)
    memory, arenas = learner.memory(), Arenas(E)
    ends = rng.random((T, E)) < 0.25
    for t in range(T):
        view = arenas.view(rng)
        action = learner.act(view, explore=True, memory=memory)
        buf.add(view, action, rng.normal(size=(E, N)).astype(np.float32), ends[t], **learner.sampled())
        arenas.step(ends[t])
    assert ends[:-1].any()  # episodes begin inside the rollout
    return buf.rollout(arenas.view(rng)), memory, arenas


@pytest.mark.parametrize("cls", [IPPO, MAPPO])
def test_the_bptt_update_reproduces_the_states_and_log_probabilities_of_acting(cls):
    rng = np.random.default_rng(2)
    T, E, L = 11, 5, 4  # three chunks, the last padded
    learner = _learner(cls, recurrent_chunk=L, epochs=1, minibatches=1)
    r, memory, arenas = _recurrent_rollout(learner, T, E, rng)
    value_in = r.state if learner.uses_state else r.obs
    rows = {"obs": r.obs[:-1], "value_in": value_in[:-1], "mask": r.action_mask, "action": r.action}
    seqs = sequences(r, L, {**rows, "live": torch.ones(T, E, N)})
    assert seqs["obs"].shape == (3 * E, L, N, OBS) and seqs["live"][-E:, T - 2 * L :].sum() == 0  # padding
    with torch.no_grad():
        logits, states = learner.actor.unroll([seqs["obs"].transpose(0, 1)], seqs["h0"][:, 0], seqs["reset"].T)
        _, value_states = learner.value.unroll([seqs["value_in"].transpose(0, 1)], seqs["h0"][:, 1], seqs["reset"].T)

    def per_row(x):  # [L, C * E, ...] -> [T, E, ...]
        x = x.reshape(L, 3, E, *x.shape[2:]).transpose(0, 1).reshape(3 * L, E, *x.shape[2:])
        return x[:T]

    logp = torch.log_softmax(logits.masked_fill(~seqs["mask"].transpose(0, 1), -torch.inf), -1)
    logp = per_row(logp.gather(-1, seqs["action"].transpose(0, 1)[..., None])[..., 0])
    torch.testing.assert_close(logp, r.logp, rtol=1e-5, atol=1e-5)  # the ratio is 1
    # the state each row leads to is the one the next row acted from (zeros after a done)
    for after, k in ((per_row(states), 0), (per_row(value_states), 1)):
        keep = (1.0 - r.done[:-1])[..., None, None]
        torch.testing.assert_close(after[:-1] * keep, r.hidden[1:, :, k], rtol=1e-5, atol=1e-6)
        final = memory.recall(arenas.arena, arenas.episode, arenas.t)[:, k]
        torch.testing.assert_close(after[-1] * (1.0 - r.done[-1])[:, None, None], torch.from_numpy(final))
    stats = learner.update(r)  # one step from the acting weights: no ratio is clipped
    assert stats["clip_frac"] == 0.0 and abs(stats["approx_kl"]) < 1e-7


def test_a_recurrent_learner_refuses_a_view_without_its_arenas_or_no_memory():
    learner, rng = _learner(), np.random.default_rng(3)
    view = _view(rng, [0, 1], [0, 0], [0, 0])
    with pytest.raises(ValueError, match="memory"):
        learner.act(view, explore=False)
    with pytest.raises(ValueError, match="RedView.arena"):
        learner.act(dataclasses.replace(view, arena=None), explore=False, memory=learner.memory())


def test_the_leagues_router_flies_each_member_from_its_own_memory_on_any_of_its_rows():
    rng = np.random.default_rng(4)
    router = Router(recurrent=True)
    router.learners = {0: _learner(), 1: MAPPO(PPOConfig(recurrent=True, hidden=(16, H)), N, OBS, STATE, A, seed=9)}
    router.who, router.arena = np.array([0, 1, 0, 1, 1]), np.array([10, 11, 12, 13, 14])
    whole, parts = router.memory(), router.memory()
    for t in range(4):
        view = _view(rng, router.arena, np.zeros(5), [t] * 5)
        full = router.act(view, memory=whole)
        for rows in (np.array([1, 2]), np.array([0, 3, 4])):  # the rows of one call, split
            assert np.array_equal(router.act(view_rows(view, rows), memory=parts), full[rows])
    for sid in (0, 1):
        np.testing.assert_allclose(parts.members[sid].hidden, whole.members[sid].hidden, rtol=1e-5, atol=1e-6)
    saved = whole.state_dict()
    again = router.memory()
    again.load_state_dict(saved)
    assert torch.equal(again.state_dict()["memories"][1]["hidden"], saved["memories"][1]["hidden"])
    router.learners.pop(0)  # a snapshot that left the league: its memory goes with it
    router.who, router.arena = np.array([1]), np.array([11])
    router.act(_view(rng, [11], [0], [4]), memory=whole)
    assert list(whole.members) == [1]


def test_a_view_checkpointed_before_views_named_their_arenas_restores_without_them():
    view = SwarmBatch(SwarmConfig(n_per_team=2), num_envs=3).reset()
    assert np.array_equal(view.arena, [0, 1, 2]) and np.array_equal(view.t, [0, 0, 0])
    old = {k: v for k, v in ckpt.dump_dataclass(view).items() if k not in ("arena", "episode", "t")}
    back = ckpt.restore_dataclass(view, old)
    assert back.arena is None and np.array_equal(back.obs, view.obs)
    assert ckpt.restore_dataclass(view, ckpt.dump_dataclass(back)).arena is None


def _tiny(algo: str, **changes) -> TrainConfig:
    ppo = changes.pop("ppo", {})
    run = {"seed": 3, "steps": 2400, "num_envs": 8, "eval_every": 1200, "eval_episodes": 8, "ckpt_every": 500}
    return TrainConfig(
        algo=algo,
        record=False,
        env=SwarmConfig(n_per_team=2, max_steps=40, x_min=-700.0, x_max=700.0),
        ppo=PPOConfig(
            **{"rollout": 16, "epochs": 2, "recurrent": True, "recurrent_chunk": 6, "hidden": (16, 16), **ppo}
        ),
        **{**run, **changes},
    )


def _same_learners(a: dict, b: dict) -> None:
    for net in ("actor", "value"):
        for name, t in a[net].items():
            assert torch.equal(t, b[net][name]), f"{net}.{name}"
        assert torch.equal(a[f"{net}_opt"]["state"][0]["exp_avg_sq"], b[f"{net}_opt"]["state"][0]["exp_avg_sq"])
    assert torch.equal(a["value_norm"], b["value_norm"]) and a["rng"] == b["rng"]


@pytest.mark.parametrize(
    "algo, changes",
    [
        ("mappo", {}),
        ("hmappo", {"ppo": {"rollout": 4, "recurrent_chunk": 3}}),
        ("mappo", {"league": LeagueConfig(snapshot_every=600, latest_share=0.3)}),
        ("hmappo", {"ppo": {"rollout": 4}, "league": LeagueConfig(snapshot_every=600, latest_share=0.3)}),
    ],
    ids=["mappo", "hmappo", "mappo-league", "hmappo-league"],
)
def test_a_resumed_recurrent_run_is_bit_for_bit_hidden_states_included(tmp_path, algo, changes):
    saved = _crash_and_resume(_tiny(algo, **changes), tmp_path)
    assert saved["rollout"]["hidden"].abs().sum() > 0 and saved["recurrent"]["hidden"].abs().sum() > 0
    if "league" in changes:
        team = saved["league"]["memory"]  # a GreedyTeam's, or a MacroTeam's with its policy's
        flown = team["policy_memory" if algo == "hmappo" else "memory"]["memories"]
        assert flown and flown[0]["hidden"].abs().sum() > 0  # the router's members' states


def _crash_and_resume(cfg: TrainConfig, tmp_path) -> dict:
    """The run whole and stopped at a checkpoint mid-rollout then resumed: the same learner
    and table; returns the checkpoint it resumed from."""
    full = train(cfg, tmp_path / "full", progress=False)

    def crash(env_steps):
        if env_steps >= 1000:
            raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", progress=False, on_checkpoint=crash)
    saved = ckpt.load(tmp_path / "cut" / "ckpt" / "checkpoint.pt")
    assert 0 < saved["rollout"]["t"]
    resumed = train(cfg, tmp_path / "cut", progress=False)
    a, b = (ckpt.load(tmp_path / d / "final.pt")["learner"] for d in ("full", "cut"))
    _same_learners(a, b)
    cols = ["env_steps", "win_rate", "loss/policy", "loss/value", "updates"]
    assert resumed[cols].equals(full[cols])
    return saved


def test_a_league_with_a_published_recurrent_member_resumes_bit_for_bit(tmp_path):
    train(_tiny("ippo", steps=1200), tmp_path / "member", progress=False)
    export_policy(tmp_path / "member", tmp_path / "policy")
    ref = f"policy:{zoo.load_policy(tmp_path / 'policy').sha256}"
    cfg = _tiny("mappo", league=LeagueConfig(snapshot_every=600, published_share=0.5, published=ref))
    cfg = dataclasses.replace(cfg, ppo=PPOConfig(rollout=16, epochs=2))  # a feed-forward learner
    saved = _crash_and_resume(cfg, tmp_path)
    assert saved["league"]["published"][0]["memory"]["memory"]["hidden"].abs().sum() > 0


@pytest.mark.parametrize("algo", ["ippo", "hmappo"])
def test_a_published_recurrent_policy_plays_with_a_fresh_memory_per_batch_of_episodes(tmp_path, algo):
    cfg = _tiny(algo, steps=1200, ppo={"rollout": 4} if algo == "hmappo" else {})
    table = train(cfg, tmp_path / "run", progress=False)
    export_policy(tmp_path / "run", tmp_path / "policy")
    p = zoo.load_policy(tmp_path / "policy")
    assert isinstance(p.learner.actor, GRUNet) and p.learner.cfg.recurrent
    assert p.evaluate_as_run()["win_rate"] == table["win_rate"].iloc[-1]  # the run's own evaluation
    heuristic = dataclasses.replace(cfg.env, enemy="heuristic")
    once = p.evaluate(heuristic, 6, 11)
    assert p.evaluate(heuristic, 6, 11) == once  # nothing carried from the batch before
    team = p.team_policy()
    first = rollout.play_team(heuristic, team, 6, 11)
    assert rollout.play_team(heuristic, team, 6, 11) == first  # a reused team restarts at t = 0
    assert team.state_dict()["teams" if algo == "hmappo" else "memory"]  # it carries states
    # flying blue through the mirror, against itself
    sim = SwarmBatch(zoo.with_enemy(cfg.env, p), num_envs=4, seed=2)
    sim.reset()
    red = p.team_policy()
    for _ in range(12):
        sim.step(red(cfg.env, sim.state, 0))


def test_the_feed_forward_learner_is_the_one_before_the_option():
    assert "recurrent" not in PPOConfig().to_dict() and "recurrent_chunk" not in PPOConfig().to_dict()
    assert "recurrent" not in TrainConfig(algo="mappo").to_dict()["ppo"]
    assert PPOConfig(recurrent=True).to_dict()["recurrent"] is True
    # numbers of a fixed-seed rollout and update, from the code before the option existed
    want = {
        "ippo": ([-0.0160526, 0.4952935, 1.1612355, 9.31e-05, 0.0], 6.1141928, -13.9955272),
        "mappo": ([-0.0160015, 0.516118, 1.1612394, 9.3e-05, 0.0], 6.1042109, -17.0390965),
        "hmappo": ([-0.0139958, 0.487482, 0.9774143, 0.0001577, 0.0], 5.2475127, -13.7257844),
    }
    for cls, a in ((IPPO, 6), (MAPPO, 6), (HMAPPO, 5)):
        rng = np.random.default_rng(11)
        learner = cls(PPOConfig(epochs=3, minibatches=2), N, OBS, STATE, a, seed=7)
        assert learner.memory() is None
        buf = RolloutBuffer(6, 4, N, OBS, STATE, a, keep_state=learner.uses_state)
        for _ in range(6):
            mask = (rng.random((4, N, a)) < 0.5).astype(np.int8)
            mask[..., 0] = 1
            obs = rng.normal(size=(4, N, OBS)).astype(np.float32)
            view = RedView(obs, rng.normal(size=(4, N, STATE)).astype(np.float32), mask, rng.random((4, N)) < 0.8)
            action = learner.act(view, explore=True)
            assert "hidden" not in learner.sampled()
            buf.add(view, action, rng.normal(size=(4, N)).astype(np.float32), rng.random(4) < 0.2, **learner.sampled())
        mask = (rng.random((4, N, a)) < 0.5).astype(np.int8)
        mask[..., 0] = 1
        last = RedView(
            rng.normal(size=(4, N, OBS)).astype(np.float32),
            rng.normal(size=(4, N, STATE)).astype(np.float32),
            mask,
            rng.random((4, N)) < 0.8,
        )
        metrics = list(learner.update(buf.rollout(last)).values())
        sd = learner.state_dict()
        sums = [float(sum(p.double().sum() for p in sd[net].values())) for net in ("actor", "value")]
        stats, actor_sum, value_sum = want[cls.name]
        np.testing.assert_allclose(metrics, stats, rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(sums, [actor_sum, value_sum], rtol=1e-6)
        assert sorted(sd) == ["actor", "actor_opt", "generator", "rng", "value", "value_norm", "value_opt"]
        assert sorted(sd["actor"]) == [
            "net.first.agent",
            "net.first.bias",
            "net.first.weights.0",
            "net.rest.0.bias",
            "net.rest.0.weight",
            "net.rest.1.bias",
            "net.rest.1.weight",
        ]
