"""The PPO family (IPPO, MAPPO, h-MAPPO): masked sampling, death masking, GAE and the clipped
loss against hand computations, the value normaliser, the teacher term (kickstarting) and the
feed-forward resume, bit for bit (the recurrent option: test_agents_recurrent.py)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from run_helpers import Stop

from pipeline.agents import IPPO, MAPPO, PPOConfig
from pipeline.agents.ppo import ValueNorm, gae
from pipeline.agents.rollout import Rollout, RolloutBuffer
from pipeline.core import checkpoint as ckpt
from pipeline.core.errors import ConfigError
from pipeline.env import RedView, SwarmConfig
from pipeline.env.policies import pursuit
from pipeline.training.collectors import PrimitiveCollector
from pipeline.training.config import TrainConfig
from pipeline.training.train import memory, train

N, OBS, STATE, A = 3, 7, 9, 6


def _view(e: int, rng: np.random.Generator, alive: np.ndarray | None = None) -> RedView:
    mask = (rng.random((e, N, A)) < 0.5).astype(np.int8)
    mask[..., 0] = 1  # no-op is always available
    return RedView(
        obs=rng.normal(size=(e, N, OBS)).astype(np.float32),
        state=rng.normal(size=(e, N, STATE)).astype(np.float32),
        action_mask=mask,
        alive=np.ones((e, N), bool) if alive is None else alive,
    )


def _learner(cls=MAPPO, **changes) -> MAPPO:
    return cls(PPOConfig(**changes), N, OBS, STATE, A, seed=5)


def test_masked_actions_are_never_sampled_and_their_log_probability_is_the_softmax():
    learner, rng = _learner(), np.random.default_rng(0)
    view = _view(512, rng)
    for _ in range(5):
        action = learner.act(view, explore=True)
        assert np.take_along_axis(view.action_mask, action[..., None], -1).all()
        got = learner.sampled()
        assert np.array_equal(got["policy_action"], action) and got["logp"].dtype == np.float32
        with torch.no_grad():
            logits = learner.actor(torch.from_numpy(view.obs))
            logits = logits.masked_fill(~torch.from_numpy(view.action_mask.astype(bool)), -torch.inf)
            want = torch.log_softmax(logits, -1).gather(-1, torch.from_numpy(action)[..., None])[..., 0]
        np.testing.assert_allclose(got["logp"], want.numpy(), rtol=1e-5, atol=1e-5)
    greedy = learner.act(view, explore=False)
    assert np.take_along_axis(view.action_mask, greedy[..., None], -1).all()


def test_gae_matches_a_hand_computation_with_per_step_discounts():
    reward = torch.tensor([[[1.0]], [[0.5]], [[2.0]]])  # [T=3, E=1, n=1]
    value = torch.tensor([[[0.2]], [[0.4]], [[0.1]], [[0.8]]])  # [T + 1, ...]
    done = torch.tensor([[0.0], [1.0], [0.0]])  # the episode ends with row 1
    discount = torch.tensor([[0.9], [0.8], [0.7]])
    lam = 0.5
    d2 = 2.0 + 0.7 * 0.8 - 0.1
    d1 = 0.5 - 0.4  # no bootstrap past the episode's end
    d0 = 1.0 + 0.9 * 0.4 - 0.2
    want = [d0 + 0.9 * lam * d1, d1, d2]  # the recursion restarts after the end
    got = gae(reward, value, done, discount, lam)
    np.testing.assert_allclose(got[:, 0, 0].numpy(), want, rtol=1e-6)


def test_gae_agrees_with_torchrl_on_a_random_rollout():
    torchrl_value = pytest.importorskip("torchrl.objectives.value.functional")
    g = torch.Generator().manual_seed(1)
    T, E = 17, 4
    reward, value = torch.randn(T, E, 1, generator=g), torch.randn(T + 1, E, 1, generator=g)
    done = (torch.rand(T, E, generator=g) < 0.15).float()
    ours = gae(reward, value, done, torch.full((T, E), 0.97), 0.9)
    # torchrl wants time last-but-one and [..., T, 1]: arenas first
    adv, _ = torchrl_value.vec_generalized_advantage_estimate(
        0.97,
        0.9,
        value[:-1].permute(1, 0, 2),
        value[1:].permute(1, 0, 2),
        reward.permute(1, 0, 2),
        done.bool().T[..., None],
        done.bool().T[..., None],
        time_dim=-2,
    )
    torch.testing.assert_close(ours, adv.permute(1, 0, 2), rtol=1e-5, atol=1e-5)


def _rollout(
    learner, T: int, E: int, rng: np.random.Generator, dead_from: int | None = None, teacher: bool = False
) -> Rollout:
    """T steps of random views; with `teacher`, a teacher that flies a random action, available or not."""
    buf = RolloutBuffer(T, E, N, OBS, STATE, A, keep_state=learner.uses_state, teacher=teacher)
    alive = np.ones((E, N), bool)
    for t in range(T):
        if dead_from is not None and t >= dead_from:
            alive[:, 1] = False
        view = _view(E, rng, alive.copy())
        action = learner.act(view, explore=True)
        reward = np.zeros((E, N), np.float32)
        done = np.zeros(E, bool)
        if t == T - 1:
            reward[:] = 3.0  # the team's win bonus reaches every UAV, dead or alive
            done[:] = True
        extra = {"teacher": rng.integers(0, A, (E, N))} if teacher else {}
        buf.add(view, action, reward, done, **learner.sampled(), **extra)
    return buf.rollout(_view(E, rng, alive.copy()))


def test_a_dead_agent_carries_no_loss_and_its_return_still_holds_the_win_bonus():
    rng = np.random.default_rng(3)
    learner = _learner(value_norm=False, epochs=1, minibatches=1)
    r = _rollout(learner, T=6, E=4, rng=rng, dead_from=2)
    # its advantage at its last live step holds the bonus discounted over the dead steps (V = 0 there)
    with torch.no_grad():
        v = learner.value([r.state.reshape(-1, N, STATE)]).reshape(7, 4, N)
    values = v * torch.cat([r.alive.float(), r.last_alive.float()[None]])
    adv = gae(r.reward, values, r.done, torch.full((6, 4), 0.99), 0.95)
    want = -v[1, :, 1] + (0.99 * 0.95) ** 4 * 3.0  # row 1: last alive; bonus at row 5
    torch.testing.assert_close(adv[1, :, 1], want, rtol=1e-5, atol=1e-5)
    assert (adv[2:, :, 1] != 0).all()  # GAE runs on through the dead steps

    # whatever the dead rows hold, the update (both losses, both networks) is the same
    scrambled = Rollout(
        **{
            **r.__dict__,
            "logp": torch.where(r.alive, r.logp, torch.full_like(r.logp, -7.0)),
            "obs": torch.cat([torch.where(r.alive[..., None], r.obs[:-1], 5.0), r.obs[-1:]]),
        }
    )
    a, b = copy.deepcopy(learner), copy.deepcopy(learner)
    a.update(r)
    b.update(scrambled)
    for net in ("actor", "value"):
        for (name, x), y in zip(getattr(a, net).state_dict().items(), getattr(b, net).state_dict().values()):
            torch.testing.assert_close(x, y, msg=f"{net}.{name}")
    c = copy.deepcopy(learner)
    c.update(Rollout(**{**r.__dict__, "alive": torch.ones_like(r.alive)}))  # death masking matters
    assert not torch.equal(c.actor.net.rest[-1].bias, a.actor.net.rest[-1].bias)


def test_the_clipped_loss_matches_a_hand_computation():
    rng = np.random.default_rng(4)
    learner = _learner(IPPO, value_norm=False, value_clip=False, entropy_coef=0.0, grad_clip=0.0)
    r = _rollout(learner, T=3, E=2, rng=rng)
    mb = {
        "obs": r.obs[:-1].reshape(6, N, OBS),
        "value_in": r.obs[:-1].reshape(6, N, OBS),
        "mask": r.action_mask.reshape(6, N, A),
        "action": r.action.reshape(6, N),
        "logp": r.logp.reshape(6, N) + torch.linspace(-0.5, 0.5, 18).reshape(6, N),  # ratios away from 1
        "adv": torch.linspace(-1, 1, 18).reshape(6, N),
        "target": torch.linspace(0, 2, 18).reshape(6, N),
        "old_value": torch.zeros(6, N),
        "live": torch.ones(6, N),
    }
    with torch.no_grad():
        logits = learner.actor(mb["obs"]).masked_fill(~mb["mask"], -torch.inf)
        logp = torch.log_softmax(logits, -1).gather(-1, mb["action"][..., None])[..., 0]
        ratio = (logp - mb["logp"]).exp()
        surrogate = torch.min(ratio * mb["adv"], ratio.clamp(0.8, 1.2) * mb["adv"])
        value = learner.value([mb["value_in"]])
        want_value = F.huber_loss(value, mb["target"], delta=10.0)
    stats = learner._step(mb)
    torch.testing.assert_close(stats[0], -surrogate.mean())
    torch.testing.assert_close(stats[1], want_value)
    assert 0 < stats[4] < 1  # some ratios are clipped


def test_the_teacher_term_is_the_cross_entropy_of_its_available_actions_and_fades():
    rng = np.random.default_rng(6)
    learner = _learner(teacher="pursuit", teacher_coef=2.0, teacher_updates=4, entropy_coef=0.0)
    r = _rollout(learner, T=4, E=8, rng=rng, dead_from=2, teacher=True)
    live = r.alive.reshape(32, N).float()
    mb = {
        "obs": r.obs[:-1].reshape(32, N, OBS),
        "value_in": r.state[:-1].reshape(32, N, STATE),
        "mask": r.action_mask.reshape(32, N, A),
        "action": r.action.reshape(32, N),
        "logp": r.logp.reshape(32, N),
        "adv": torch.zeros(32, N),
        "target": torch.zeros(32, N),
        "old_value": torch.zeros(32, N),
        "live": live,
        "teacher": r.teacher.reshape(32, N),
    }
    with torch.no_grad():
        logits = learner.actor(mb["obs"]).masked_fill(~mb["mask"], -torch.inf)
        want = torch.log_softmax(logits, -1).gather(-1, mb["teacher"][..., None])[..., 0]
    counted = want.isfinite() & (live > 0)
    assert 0 < counted.sum() < live.sum()  # some of its actions are unavailable, some rows dead
    stats = copy.deepcopy(learner)._step(mb, teacher_weight=1.0)
    torch.testing.assert_close(stats[5], -want[counted].mean())
    assert torch.isfinite(stats).all()
    # an unavailable or dead row's teacher action changes nothing
    shifted = (mb["teacher"] + 1) % A
    still_uncounted = ~torch.log_softmax(logits, -1).gather(-1, shifted[..., None])[..., 0].isfinite() | (live == 0)
    changed = ~counted & still_uncounted
    assert changed.any()
    other = {**mb, "teacher": torch.where(changed, shifted, mb["teacher"])}
    a, b = copy.deepcopy(learner), copy.deepcopy(learner)
    a._step(mb, teacher_weight=1.0)
    b._step(other, teacher_weight=1.0)
    for (name, x), y in zip(a.actor.state_dict().items(), b.actor.state_dict().values()):
        torch.testing.assert_close(x, y, msg=name)

    # the weight falls linearly to 0 over teacher_updates, and updates pull toward its actions
    def teacher_logp(x) -> torch.Tensor:
        with torch.no_grad():
            out = torch.log_softmax(x.actor(mb["obs"]).masked_fill(~mb["mask"], -torch.inf), -1)
        return out.gather(-1, mb["teacher"][..., None])[..., 0][counted].mean()

    pulled, free = copy.deepcopy(learner), _learner(entropy_coef=0.0)
    weights = []
    for _ in range(6):
        weights.append(pulled.teacher_weight())
        assert "loss/teacher" in pulled.update(r) and "loss/teacher" not in free.update(r)
    assert weights == [2.0, 1.5, 1.0, 0.5, 0.0, 0.0] and free.teacher_weight() == 0.0
    assert teacher_logp(pulled) > max(teacher_logp(learner), teacher_logp(free)) + 0.05
    again = _learner(teacher="pursuit", teacher_coef=2.0, teacher_updates=4)
    again.load_state_dict(pulled.state_dict())
    assert again.updates == 6 and "updates" not in free.state_dict()  # no teacher, the files of old


def test_a_teacher_is_a_registered_team_for_the_primitive_learners_and_off_by_default():
    assert "teacher" not in PPOConfig().to_dict() and "teacher_coef" not in PPOConfig().to_dict()
    assert PPOConfig(teacher="pursuit").to_dict()["teacher"] == "pursuit"
    with pytest.raises(ConfigError, match=r"ppo.teacher='pursuitt' is not a registered scripted team"):
        TrainConfig(algo="mappo", ppo=PPOConfig(teacher="pursuitt"))
    with pytest.raises(ConfigError, match="for the primitive learners, not 'hmappo'"):
        TrainConfig(algo="hmappo", ppo=PPOConfig(teacher="pursuit"))


def test_the_collector_stores_the_teachers_red_actions_in_the_state_acted_from():
    cfg = _tiny("ippo", ppo={"teacher": "pursuit"})
    collector = PrimitiveCollector(cfg, sim_seed=4)
    learner = IPPO(cfg.ppo, 2, collector.view.obs.shape[-1], collector.view.state.shape[-1], A, seed=1)
    buf = memory(cfg, learner, keeps_steps=False)
    wants = []
    for _ in range(cfg.ppo.rollout):
        wants.append(pursuit(cfg.env, collector.sim.state, 0))
        collector.collect(learner, buf)
    assert buf.full and np.array_equal(buf.arrays["teacher"], np.stack(wants)) and len(np.unique(wants)) > 1


def test_value_norm_tracks_the_returns_and_round_trips():
    norm = ValueNorm()
    x = torch.randn(1000, dtype=torch.float64) * 4 + 10
    norm.update(x)
    mean, std = norm.mean_std()
    assert abs(mean - float(x.mean())) < 1e-9 and abs(std - float(x.std(unbiased=False))) < 1e-6
    torch.testing.assert_close(norm.denormalise(norm.normalise(x)), x)
    learner = _learner()
    learner.value_norm.update(x)
    again = _learner()
    again.load_state_dict(learner.state_dict())
    assert torch.equal(again.value_norm.stats, learner.value_norm.stats)


def _tiny(algo: str, **changes) -> TrainConfig:
    ppo = changes.pop("ppo", {})
    return TrainConfig(
        algo=algo,
        seed=3,
        steps=2400,
        num_envs=8,
        eval_every=1200,
        eval_episodes=8,
        ckpt_every=500,
        record=False,
        env=SwarmConfig(n_per_team=2, max_steps=40, x_min=-700.0, x_max=700.0),
        ppo=PPOConfig(**{"rollout": 16, "epochs": 2, **ppo}),
        **changes,
    )


@pytest.mark.parametrize("algo", ["ippo", "mappo", "hmappo", "mappo+teacher"])
def test_a_smoke_run_of_each_learner_trains_and_resumes_bit_for_bit(tmp_path, algo):
    ppo = {"rollout": 4} if algo == "hmappo" else {"teacher": "pursuit", "teacher_updates": 2} if "+" in algo else {}
    cfg = _tiny(algo.partition("+")[0], ppo=ppo)
    full = train(cfg, tmp_path / "full", progress=False)
    assert full["updates"].iloc[-1] > 0 and np.isfinite(full["loss/policy"].iloc[-1])

    def crash(env_steps):  # a checkpoint in the middle of a rollout
        if env_steps >= 1000:
            raise Stop

    with pytest.raises(Stop):
        train(cfg, tmp_path / "cut", progress=False, on_checkpoint=crash)
    saved = ckpt.load(tmp_path / "cut" / "ckpt" / "checkpoint.pt")
    assert 0 < saved["rollout"]["t"] and saved["learner"]["value_norm"][2] > 0  # mid-rollout, stats kept
    resumed = train(cfg, tmp_path / "cut", progress=False)
    a, b = (ckpt.load(tmp_path / d / "final.pt")["learner"] for d in ("full", "cut"))
    for net in ("actor", "value"):
        for name, t in a[net].items():
            assert torch.equal(t, b[net][name]), f"{net}.{name}"
        moments = a[f"{net}_opt"]["state"][0]["exp_avg_sq"]
        assert torch.equal(moments, b[f"{net}_opt"]["state"][0]["exp_avg_sq"])
    assert torch.equal(a["value_norm"], b["value_norm"]) and a["rng"] == b["rng"]
    assert a.get("updates") == b.get("updates") == (full["updates"].iloc[-1] if ppo.get("teacher") else None)
    cols = ["env_steps", "win_rate", "loss/policy", "loss/value", "updates", *(["loss/teacher"] if "+" in algo else [])]
    assert resumed[cols].equals(full[cols])
