"""PPO with parameter sharing, shared by IPPO, MAPPO and the h-MAPPO high level (issue 36).

The on-policy counterpart of `base.py`, written CleanRL-style in one file: clipped PPO
(Schulman et al. 2017) with GAE, as MAPPO runs it (Yu et al. 2022, "The Surprising
Effectiveness of PPO in Cooperative Multi-Agent Games"). One actor and one value network are
shared by every red UAV, each with the agent's one-hot appended (the DDPG family's
`networks.MLP`). The learners differ in what the value sees, `uses_state`: the local
observation o_i (IPPO) or the agent-specific global state s_i (MAPPO, h-MAPPO); and in their
action set and collector (primitive actions, or the five macros over a `MacroBatch`).

Acting samples the masked softmax (Gumbel-max, `gumbel.sample_actions`, an unavailable
action's logit is -inf, so its probability is exactly 0) and keeps what was sampled and its
log-probability in float32 (`sampled()`), which the collector hands to the `RolloutBuffer`
beside the transition. Greedy evaluation takes the masked argmax, as every learner here.

An update (once per rollout of `rollout` batched steps of every arena, `train.Run`):
1. values of every rollout row and of the view after it in one pass, de-normalised
   (`ValueNorm`, MAPPO's running mean and variance of the returns);
2. GAE over the rollout (`gae`), with a per-step discount: gamma per primitive step (IPPO,
   MAPPO), gamma per macro decision (h-MAPPO, eq. 7 as the paper writes it) or gamma^k for
   the k primitive steps a decision took (`smdp_discount`);
3. `epochs` passes over the rollout in `minibatches` shuffled parts: the clipped surrogate on
   advantages normalised over the live rows, an entropy bonus, and the clipped Huber value
   loss on normalised returns; each network's gradient clipped on its own.

Death (as the DDPG family's `critic_on_dead`): GAE runs through a dead agent's steps, so the
team's win bonus, which every UAV of the winning team receives, still reaches the decisions
that led to it; a dead agent's value is taken as 0 [ours: its input carries nothing to
estimate from, and a zero keeps the bonus undiscounted by an untrained estimate], and its rows
carry neither policy nor value loss (`death_mask`). Off, every row counts.

Recurrent (`cfg.recurrent`, MAPPO's default; off here): the actor and the value are GRU
networks (`networks.GRUNet`), parameters shared as above. Their hidden state belongs to the
caller, not the learner, since one learner flies training, greedy evaluation and league or
cross-play opponents on different arena batches at once: each caller holds a `Memory`
(`learner.memory()`, one per batch of episodes), `act(view, explore, memory)` reads the view's
arenas' states from it (zeros at an episode's start) and writes the next ones back. An
exploring `act` steps the value's state too and hands the rollout the states it acted from
([E, 2, n, H] float32, `sampled()["hidden"]`). The update then
1. takes each row's value from the state stored with it, and the row after the rollout's from
   the state its last row led to (the weights have not changed since they acted);
2. cuts the rollout into sequences of `recurrent_chunk` rows of one arena
   (`rollout.sequences`: the last padded with rows that carry no loss), each started from the
   states stored with its first row and reset to zeros where an episode begins within it (the
   row after a done);
3. runs both networks through the sequences (backpropagation through time within a chunk),
   with the losses above, minibatches drawn over sequences instead of rows.
In the first pass the sequences reproduce what acting computed: the log-probability of every
taken action is the stored one, the ratio 1. The h-MAPPO high level acts, and so steps its
state, only at decisions. Feed-forward (the default) builds no GRU, draws nothing more and
computes what it computed before the option existed.

Kickstarting (`cfg.teacher`, Schmitt et al. 2018; off here): the collector stores beside each
row the action a registered scripted team would fly in that state (`Rollout.teacher`), and the
loss adds w * the mean of -log pi(teacher's action) over the live rows where that action is
available (a masked one has log-probability -inf and is left out), with w falling linearly from
`teacher_coef` at the first update to 0 at `teacher_updates` (the count of updates is kept in
the checkpoint). The aim is a run that starts from the teacher's kind of play and is free of it
afterwards; `results/studies/exploiter_kickstart.py` measures what it buys (REPORT.md Table
R35: a faster start, the same plateau).

Device: the networks and updates live on `cfg.device`, the rollout on the host; as in
`base.py` a learner on the CPU in float32 is deterministic, bit for bit across a resume.
"""

from __future__ import annotations

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.agents.base import on_cpu
from pipeline.agents.configs import PPOConfig  # the config of this file's learner, torch-free there
from pipeline.agents.gumbel import mask_on_host, masked_logits, policy_logits, sample_actions
from pipeline.agents.memory import Memory
from pipeline.agents.networks import Actor, Critic, GRUNet
from pipeline.agents.rollout import Rollout, sequences
from pipeline.core.device import configure, to_device, to_host
from pipeline.env import NUM_ACTIONS


class ValueNorm:
    """MAPPO's value normaliser: debiased running mean and mean square of the returns
    (decay `beta` per update), so targets of any scale reach the value as O(1) numbers."""

    def __init__(self, beta: float = 0.99999, eps: float = 1e-5):
        self.beta, self.eps = beta, eps
        self.stats = torch.zeros(3, dtype=torch.float64)  # mean, mean square, debiasing weight

    def update(self, x: torch.Tensor) -> None:
        """Fold the batch `x` (any shape, float) into the running statistics."""
        x = x.detach().double().cpu()
        batch = torch.stack([x.mean(), (x**2).mean(), torch.ones((), dtype=torch.float64)])
        self.stats.mul_(self.beta).add_((1.0 - self.beta) * batch)

    def mean_std(self) -> tuple[float, float]:
        debias = max(float(self.stats[2]), self.eps)
        mean, sq = float(self.stats[0]) / debias, float(self.stats[1]) / debias
        return mean, max(sq - mean * mean, 1e-2) ** 0.5

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.mean_std()
        return (x - mean) / std

    def denormalise(self, x: torch.Tensor) -> torch.Tensor:
        mean, std = self.mean_std()
        return x * std + mean


def gae(
    reward: torch.Tensor, value: torch.Tensor, done: torch.Tensor, discount: torch.Tensor, lam: float
) -> torch.Tensor:
    """Generalised advantage estimates [T, E, n] of a rollout.

    reward [T, E, n]; value [T + 1, E, n] (row T: the view after the rollout); done [T, E]
    (1 where the episode ended with row t: no bootstrap, and the recursion restarts);
    discount [T, E] the bootstrap factor of each row (gamma, or gamma^steps).
    A_t = delta_t + discount_t * lam * (1 - done_t) * A_{t+1},
    delta_t = r_t + discount_t * (1 - done_t) * V_{t+1} - V_t.
    """
    carry = (discount * (1.0 - done))[..., None]  # [T, E, 1]
    delta = reward + carry * value[1:] - value[:-1]
    adv = torch.zeros_like(reward)
    last = torch.zeros_like(reward[0])
    for t in range(reward.shape[0] - 1, -1, -1):
        last = delta[t] + carry[t] * lam * last
        adv[t] = last
    return adv


class PPOLearner:
    """Shared-parameter PPO over discrete actions; subclasses say what the value sees."""

    name = "ppo"
    uses_state = False
    """Whether the value reads the global state s_i (else the local observation o_i)."""
    action_count = NUM_ACTIONS
    collector = "primitive"
    on_policy = True
    """Trained from rollouts of its own current policy (`train.Run` keeps a `RolloutBuffer`)."""

    def __init__(
        self,
        cfg: PPOConfig,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        seed: int,
        device: str | None = None,
        smdp_discount: bool = False,
    ):
        self.cfg, self.n, self.n_actions = cfg, n_agents, n_actions
        self.obs_dim, self.state_dim = obs_dim, state_dim
        self.smdp_discount = smdp_discount
        name = device or cfg.device
        self.device = torch.device(configure(name, f"learner.device {name}"))
        value_dim = state_dim if self.uses_state else obs_dim
        self.actor: Actor | GRUNet
        self.value: Critic | GRUNet
        with torch.random.fork_rng(devices=[]):  # the same initial weights on every device
            torch.manual_seed(seed)
            if cfg.recurrent:
                self.actor = GRUNet([obs_dim], n_agents, n_actions, cfg.hidden).to(self.device)
                self.value = GRUNet([value_dim], n_agents, 1, cfg.hidden).to(self.device)
            else:
                self.actor = Actor(obs_dim, n_agents, n_actions, cfg.hidden).to(self.device)
                self.value = Critic([value_dim], n_agents, cfg.hidden).to(self.device)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        self.value_opt = torch.optim.Adam(self.value.parameters(), lr=cfg.lr, eps=cfg.adam_eps)
        self.value_norm = ValueNorm()
        self.generator = torch.Generator().manual_seed(seed)  # minibatch shuffles
        self.rng = np.random.default_rng([seed, 1])  # sampling while acting
        self._sampled: dict[str, np.ndarray] = {}
        self.updates = 0  # counted for the teacher's schedule (kept in checkpoints where there is one)

    # ---- acting ----------------------------------------------------------------------
    def memory(self) -> Memory | None:
        """A fresh memory for one caller's arenas (recurrent), or None: a feed-forward learner
        carries nothing from one step to the next."""
        return Memory(self.n, self.cfg.hidden[-1]) if self.cfg.recurrent else None

    def act(self, view, explore: bool, memory: Memory | None = None) -> np.ndarray:
        """Actions [E, n] for a RedView: a sample of the masked softmax (kept with its
        log-probability for `sampled`), or the masked argmax when greedy. A recurrent learner
        acts from, and moves on, the view's arenas' states in `memory` (module docstring)."""
        hidden = None
        if self.cfg.recurrent:
            logits, hidden = self._recurrent_logits(view, explore, memory)
        else:
            logits = policy_logits(self.actor, view, self.device, self.cfg.action_mask)
        if not explore:
            return logits.argmax(-1)
        action = sample_actions(logits, self.rng)
        top = logits.max(-1, keepdims=True)
        log_z = top[..., 0] + np.log(np.exp(logits - top).sum(-1))
        logp = np.take_along_axis(logits, action[..., None], -1)[..., 0] - log_z
        self._sampled = {"policy_action": action, "logp": logp.astype(np.float32)}
        if hidden is not None:
            self._sampled["hidden"] = hidden
        return action

    def _recurrent_logits(self, view, explore: bool, memory: Memory | None) -> tuple[np.ndarray, np.ndarray]:
        """The GRU actor's logits [E, n, A] on the host, masked as `policy_logits` masks them,
        and the states [E, 2, n, H] they came from; `memory` moves on to the next states (the
        value's only when exploring: greedy play never reads them)."""
        if memory is None or view.arena is None or view.episode is None or view.t is None:
            raise ValueError(
                f"a recurrent {self.name} acts with a memory (learner.memory()) on views that name "
                "their arenas (RedView.arena, episode and t, which red_view fills from the state)"
            )
        h = memory.recall(view.arena, view.episode, view.t)
        assert isinstance(self.actor, GRUNet) and isinstance(self.value, GRUNet)  # cfg.recurrent
        with torch.no_grad():
            h_in = to_device(torch.from_numpy(h), self.device)
            logits, h_actor = self.actor([_tensor(view.obs, self.device)], h_in[:, 0])
            h_value = h_in[:, 1]
            if explore:
                _, h_value = self.value([_tensor(view.state if self.uses_state else view.obs, self.device)], h_value)
            memory.store(view.arena, view.episode, to_host(torch.stack([h_actor, h_value], 1)))
            return mask_on_host(to_host(logits), view, self.cfg.action_mask), h

    def sampled(self) -> dict[str, np.ndarray]:
        """What the last exploring `act` sampled and its log-probability [E, n] float32 (the
        rollout keeps them: the macro that ran may differ where a macro fell back to Cruise)."""
        return self._sampled

    # ---- learning --------------------------------------------------------------------
    def discount(self, r: Rollout) -> torch.Tensor:
        """[T, E] bootstrap factor of each row: gamma, or gamma^steps with `smdp_discount`."""
        if not self.smdp_discount:
            return torch.full(r.done.shape, self.cfg.gamma)
        if r.steps is None:
            raise ValueError("smdp_discount needs the steps of each decision in the rollout")
        return self.cfg.gamma ** r.steps.double()

    def teacher_weight(self) -> float:
        """The teacher term's weight at the next update: `teacher_coef` falling linearly to 0
        over `teacher_updates` updates (0 without a teacher)."""
        if not self.cfg.teacher:
            return 0.0
        return self.cfg.teacher_coef * max(0.0, 1.0 - self.updates / self.cfg.teacher_updates)

    def update(self, r: Rollout) -> dict[str, float]:
        """`epochs` passes of clipped PPO over one rollout (module docstring)."""
        cfg = self.cfg
        kick = self.teacher_weight()
        T, E, n = r.reward.shape
        live = r.alive.float() if cfg.death_mask else torch.ones(r.alive.shape)
        value_in = r.state if self.uses_state else r.obs  # [T + 1, E, n, d]
        assert value_in is not None  # the rollout keeps the state where the value reads it
        with torch.no_grad():
            values = self._denormalise(self._values(r, value_in))
            if cfg.death_mask:
                values = values * torch.cat([live, r.last_alive.float()[None]])
            adv = gae(r.reward, values.double(), r.done, self.discount(r), cfg.gae_lambda).float()
            returns = adv + values[:-1]
            if cfg.value_norm:
                self.value_norm.update(returns[live > 0])
            target = self._normalise(returns)
            old_value = self._normalise(values[:-1])
            w = live.sum().clamp(min=1.0)
            mean = (live * adv).sum() / w
            std = ((live * (adv - mean) ** 2).sum() / w).sqrt()
            adv = (adv - mean) / (std + 1e-8)

        per_row = {
            "obs": r.obs[:-1],
            "value_in": value_in[:-1],
            "mask": r.action_mask,
            "action": r.action,
            "logp": r.logp,
            "adv": adv,
            "target": target,
            "old_value": old_value,
            "live": live,
        }
        if kick > 0:
            if r.teacher is None:
                raise ValueError("a learner with a teacher updates from rollouts that keep its actions")
            per_row["teacher"] = r.teacher
        if cfg.recurrent:
            flat = sequences(r, cfg.recurrent_chunk, per_row)
        else:
            flat = {k: v.reshape(T * E, *v.shape[2:]) for k, v in per_row.items()}
        rows = len(flat["live"])  # T * E rows, or the sequences
        flat = {k: to_device(v, self.device) for k, v in flat.items()}
        sums = torch.zeros(6, device=self.device)
        steps = 0
        for _ in range(cfg.epochs):
            order = torch.randperm(rows, generator=self.generator)
            for idx in torch.chunk(order, cfg.minibatches):
                mb = {k: v[to_device(idx, self.device)] for k, v in flat.items()}
                sums += self._step(mb, kick)
                steps += 1
        self.updates += 1
        values_out = (sums / steps).tolist()  # one read back
        names = ("loss/policy", "loss/value", "entropy", "approx_kl", "clip_frac", "loss/teacher")
        return dict(zip(names[: 6 if cfg.teacher else 5], values_out))

    def _values(self, r: Rollout, value_in: torch.Tensor) -> torch.Tensor:
        """The value of every row and of the view after the rollout, [T + 1, E, n] on the host."""
        T, E, n = r.reward.shape
        if not self.cfg.recurrent:
            v_out = self.value([to_device(value_in.reshape(-1, n, value_in.shape[-1]), self.device)])
            return v_out.cpu().reshape(T + 1, E, n)
        assert r.hidden is not None  # a recurrent learner's rollout keeps the states it acted from
        x = to_device(value_in[:-1].reshape(T * E, n, -1), self.device)
        v, h_next = self.value([x], to_device(r.hidden[:, :, 1].reshape(T * E, n, -1), self.device))
        # where the last row ended its episode the state restarts (that value is never bootstrapped)
        keep = to_device(1.0 - r.done[-1], self.device)[:, None, None]
        v_last, _ = self.value([to_device(value_in[-1], self.device)], h_next.reshape(T, E, n, -1)[-1] * keep)
        return torch.cat([v.reshape(T, E, n), v_last.reshape(1, E, n)]).cpu()

    def _step(self, mb: dict[str, torch.Tensor], teacher_weight: float = 0.0) -> torch.Tensor:
        """One gradient step of both networks on a minibatch; its six statistics (the last the
        teacher's cross-entropy, 0 without one)."""
        cfg = self.cfg
        live = mb["live"]
        w = live.sum().clamp(min=1.0)
        logits = masked_logits(self._policy_out(mb), mb["mask"] if cfg.action_mask else None)
        log_probs = torch.log_softmax(logits, -1)
        logp = log_probs.gather(-1, mb["action"][..., None]).squeeze(-1)
        log_ratio = logp - mb["logp"]
        ratio = log_ratio.exp()
        adv = mb["adv"]
        surrogate = torch.min(ratio * adv, ratio.clamp(1.0 - cfg.clip, 1.0 + cfg.clip) * adv)
        policy_loss = -(live * surrogate).sum() / w
        # 0 * log 0 is 0: a masked action contributes nothing; its -inf is replaced before the
        # product, since a `where` after it would still send 0 * inf = nan back through it
        finite_logp = log_probs.masked_fill(~log_probs.isfinite(), 0.0)
        entropy = -(log_probs.exp() * finite_logp).sum(-1)
        entropy_mean = (live * entropy).sum() / w

        value = self._value_out(mb)
        loss_v = F.huber_loss(value, mb["target"], reduction="none", delta=cfg.huber_delta)
        if cfg.value_clip:
            clipped = mb["old_value"] + (value - mb["old_value"]).clamp(-cfg.clip, cfg.clip)
            loss_v = torch.max(loss_v, F.huber_loss(clipped, mb["target"], reduction="none", delta=cfg.huber_delta))
        value_loss = (live * loss_v).sum() / w
        loss = policy_loss - cfg.entropy_coef * entropy_mean + cfg.value_coef * value_loss
        teacher_loss = torch.zeros((), device=live.device)
        if teacher_weight > 0:
            teacher_logp = log_probs.gather(-1, mb["teacher"][..., None]).squeeze(-1)
            counted = teacher_logp.isfinite() & (live > 0)  # live rows where its action is available
            teacher_loss = -teacher_logp.masked_fill(~counted, 0.0).sum() / counted.sum().clamp(min=1)
            loss = loss + teacher_weight * teacher_loss

        self.actor_opt.zero_grad(set_to_none=True)
        self.value_opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(self.actor.parameters(), cfg.grad_clip)
            torch.nn.utils.clip_grad_norm_(self.value.parameters(), cfg.grad_clip)
        self.actor_opt.step()
        self.value_opt.step()
        with torch.no_grad():
            kl = (live * ((ratio - 1.0) - log_ratio)).sum() / w  # the k3 estimator
            clip_frac = (live * ((ratio - 1.0).abs() > cfg.clip).float()).sum() / w
        stats = [policy_loss.detach(), value_loss.detach(), entropy_mean.detach(), kl, clip_frac, teacher_loss.detach()]
        return torch.stack(stats)

    def _policy_out(self, mb: dict[str, torch.Tensor]) -> torch.Tensor:
        """The actor's logits for a minibatch: [B, n, A] of rows, or [B, L, n, A] of sequences."""
        if not self.cfg.recurrent:
            return self.actor(mb["obs"])
        assert isinstance(self.actor, GRUNet)  # cfg.recurrent
        logits, _ = self.actor.unroll([mb["obs"].transpose(0, 1)], mb["h0"][:, 0], mb["reset"].T)
        return logits.transpose(0, 1)

    def _value_out(self, mb: dict[str, torch.Tensor]) -> torch.Tensor:
        """The value for a minibatch: [B, n] of rows, or [B, L, n] of sequences."""
        if not self.cfg.recurrent:
            return self.value([mb["value_in"]])
        assert isinstance(self.value, GRUNet)  # cfg.recurrent
        value, _ = self.value.unroll([mb["value_in"].transpose(0, 1)], mb["h0"][:, 1], mb["reset"].T)
        return value.transpose(0, 1).squeeze(-1)

    def _normalise(self, x: torch.Tensor) -> torch.Tensor:
        return self.value_norm.normalise(x) if self.cfg.value_norm else x

    def _denormalise(self, x: torch.Tensor) -> torch.Tensor:
        return self.value_norm.denormalise(x) if self.cfg.value_norm else x

    # ---- persistence -----------------------------------------------------------------
    def state_dict(self) -> dict:
        """Weights, optimiser moments, the value normaliser and the generators' states."""
        return {
            **{name: on_cpu(getattr(self, name).state_dict()) for name in _STATEFUL},
            "value_norm": self.value_norm.stats.clone(),
            "generator": self.generator.get_state(),
            "rng": self.rng.bit_generator.state,
            **({"updates": self.updates} if self.cfg.teacher else {}),  # the files of runs without one unchanged
        }

    def load_state_dict(self, d: dict) -> None:
        for name in _STATEFUL:
            getattr(self, name).load_state_dict(d[name])
        self.value_norm.stats = d["value_norm"].clone()
        self.generator.set_state(d["generator"])
        self.rng.bit_generator.state = d["rng"]
        self.updates = int(d.get("updates", 0))


_STATEFUL = ("actor", "value", "actor_opt", "value_opt")


def _tensor(x: np.ndarray, device: torch.device) -> torch.Tensor:
    return to_device(torch.from_numpy(np.ascontiguousarray(x, np.float32)), device)
