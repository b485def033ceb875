"""The DDPG family on discrete actions, shared by i-DDPG and MADDPG (paper sections 3.4, 4.3-4.5).

One actor and one critic are shared by every red UAV (parameter sharing with an agent
one-hot). The actor outputs logits over the primitive actions; acting samples them
(Gumbel-max, i.e. the softmax policy) or takes the argmax (greedy evaluation), and the
actor loss differentiates the critic through a straight-through Gumbel-softmax sample.

The learners differ in one hook, `critic_input`: what the critic sees besides the agent
one-hot, as a list of parts (the critic's first layer acts on their concatenation). It
receives the joint action as [B, n, n, A], row i being what agent i's critic sees (slot j is
agent j's one-hot action; in the actor loss slot i is agent i's Gumbel sample and the other
slots are the replayed actions), or as [B, 1, n, A] when it is the same for every agent.
`uses_state` and `uses_obs` say which of obs and state the hook reads (only those are kept
in the buffer and death-masked).
A second, smaller hook, `discount(batch)`, is each transition's bootstrap factor (gamma, zero
where the episode ended); the h-MADDPG high level overrides it for SMDP discounting. The
action set is the class's `action_count` (primitive actions here, macros in h-MADDPG).

Masks (paper section 4.4), each a switch:
- action masking: unavailable actions get logit -inf (forward and backward), in acting, in
  the target and in the actor loss; off, the logits are used as they are.
- death masking: where an agent is dead, its critic observation/state input is a zero
  vector and its slot of every joint action is zeros, and its samples carry no actor loss.
  Its samples do carry critic loss [ours]: the dead UAV still receives the team's win
  bonus, and training Q(dead) keeps the bootstrapped target of the step in which a UAV
  dies meaningful (off: `critic_on_dead=False` weights the critic loss by the alive flags).

Device (docs/gpu.md): networks, optimisers and updates live on `cfg.device`; the simulator,
the exploration noise of acting and the replay buffer stay on the host. `act` takes the
stacked observations [E, n, obs_dim] to the device in one transfer and the logits back in
one, and masks them on the host; `update` takes each array of the sampled batch over in one
transfer (`Batch.to`). `state_dict` holds CPU tensors, so a checkpoint loads on any device.
On CPU in float32 every step is the one it was before devices existed, bit for bit.
"""

from __future__ import annotations

import copy

import numpy as np
import torch
import torch.nn.functional as F

from pipeline.agents.buffer import Batch
from pipeline.agents.configs import DDPGConfig  # the config of this file's learner, torch-free there
from pipeline.agents.gumbel import gumbel_sample, gumbel_softmax_st, masked_logits, policy_logits, sample_actions
from pipeline.agents.memory import Memory
from pipeline.agents.networks import Actor, Critic
from pipeline.core.device import configure
from pipeline.env import NUM_ACTIONS


@torch.no_grad()
def polyak(net: torch.nn.Module, target: torch.nn.Module, tau: float) -> None:
    """Soft target update, target <- target + tau * (net - target), in place (every learner
    here and the skills' DQN)."""
    torch._foreach_lerp_(list(target.parameters()), list(net.parameters()), tau)


class DDPGLearner:
    """Shared-parameter DDPG over discrete actions; subclasses define what the critic sees."""

    name = "ddpg"
    uses_state = False
    """Whether `critic_input` reads the global state (the buffer keeps it only then)."""
    uses_obs = True
    """Whether `critic_input` reads the observations (death masking skips them otherwise)."""
    action_count = NUM_ACTIONS
    """Size of the discrete action set (`make_learner` sizes the actor with it)."""
    collector = "primitive"
    """How a run gathers this learner's experience: "primitive" (one transition per arena-step)
    or "macro" (one per macro decision); `pipeline.training.collectors` maps it to a class."""
    on_policy = False
    """Whether the learner trains on rollouts of its current policy (the PPO family) rather
    than on a replay ring of past experience (`train.Run` keeps the memory its kind needs)."""

    def __init__(
        self,
        cfg: DDPGConfig,
        n_agents: int,
        obs_dim: int,
        state_dim: int,
        n_actions: int,
        seed: int,
        device: str | None = None,
    ):
        """`device` overrides `cfg.device` (a policy trained on a GPU flown on a CPU)."""
        self.cfg, self.n, self.n_actions = cfg, n_agents, n_actions
        self.obs_dim, self.state_dim = obs_dim, state_dim
        name = device or cfg.device
        self.device = torch.device(configure(name, f"learner.device {name}"))  # deterministic on CUDA
        with torch.random.fork_rng(devices=[]):  # seeded init on the CPU: the same weights on every device
            torch.manual_seed(seed)
            self.actor = Actor(obs_dim, n_agents, n_actions, cfg.hidden, cfg.precision).to(self.device)
            self.critic = Critic(self.critic_part_dims(), n_agents, cfg.hidden, cfg.precision).to(self.device)
        self.actor_target = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr_actor, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=cfg.lr_critic, fused=True)
        self.generator = torch.Generator().manual_seed(seed)  # Gumbel noise of the updates
        self.rng = np.random.default_rng([seed, 1])  # exploration while acting
        self._eye = torch.eye(n_agents, dtype=torch.bool, device=self.device)[None, :, :, None]

    # ---- the hook --------------------------------------------------------------------
    def critic_part_dims(self) -> list[int]:
        """Feature sizes of the parts `critic_input` returns."""
        raise NotImplementedError

    def critic_input(self, obs: torch.Tensor, state: torch.Tensor | None, joint: torch.Tensor) -> list[torch.Tensor]:
        """obs [B, n, obs_dim], state [B, n, state_dim], joint [B, n or 1, n, A] -> parts
        [B, n or 1, d_k] whose concatenation is what agent i's critic sees."""
        raise NotImplementedError

    # ---- acting ----------------------------------------------------------------------
    def memory(self) -> None:
        """What a caller carries between steps for this learner: nothing (the PPO family's
        recurrent option carries hidden states, `ppo.PPOLearner.memory`)."""
        return None

    def act(self, view, explore: bool, memory: Memory | None = None) -> np.ndarray:
        """Actions [E, n] for a RedView: a softmax-policy sample, or the argmax when greedy
        (`memory` is the on-policy learners'; a feed-forward learner reads none)."""
        logits = policy_logits(self.actor, view, self.device, self.cfg.action_mask)
        if explore:
            return sample_actions(logits, self.rng)
        return logits.argmax(-1)

    def sampled(self) -> dict[str, np.ndarray]:
        """What the last exploring `act` adds to a transition: nothing here (the replay keeps
        the action that ran); the on-policy learners add the sample's log-probability."""
        return {}

    def _mask(self, mask: torch.Tensor) -> torch.Tensor | None:
        return mask if self.cfg.action_mask else None

    # ---- learning, in the paper's order ----------------------------------------------
    def update(self, b: Batch) -> dict[str, float]:
        """One gradient step: target, critic loss, actor loss, soft target update."""
        b = b.to(self.device)
        with torch.no_grad():
            y = self.target(b)
        critic_loss, q = self.critic_loss(b, y)
        self._step(self.critic_opt, self.critic, critic_loss)
        actor_loss, reg = self.actor_loss(b)
        self._step(self.actor_opt, self.actor, actor_loss + self.cfg.logit_reg * reg)
        polyak(self.actor, self.actor_target, self.cfg.tau)
        polyak(self.critic, self.critic_target, self.cfg.tau)
        # one read back of the three numbers (one synchronisation on a GPU)
        values = torch.stack([critic_loss.detach(), actor_loss.detach(), q.detach().mean()]).tolist()
        return dict(zip(("loss/critic", "loss/actor", "q/mean"), values))

    def target(self, b: Batch) -> torch.Tensor:
        """y [B, n] = r_i + gamma * (1 - done) * Q'(s'_i, a'_1..a'_n), a'_j ~ target actor (eq. 5)."""
        next_logits = masked_logits(self.actor_target(b.next_obs), self._mask(b.next_action_mask))
        next_action = F.one_hot(gumbel_sample(next_logits, self.generator), self.n_actions).float()
        q_next = self.critic_target(
            self._critic_x(b.next_obs, b.next_state, next_action, self._live(b.next_alive), b.state_zeroed)
        )
        return b.reward + self.discount(b)[:, None] * q_next

    def discount(self, b: Batch) -> torch.Tensor:
        """[B] bootstrap factor of each transition: gamma, zero where the episode ended."""
        return self.cfg.gamma * (1.0 - b.done)

    def critic_loss(self, b: Batch, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean squared TD error of Q on the replayed joint action, and Q [B, n]."""
        live = self._live(b.alive)
        q = self.critic(self._critic_x(b.obs, b.state, self._one_hot(b.action), live, b.state_zeroed))
        weight = live if not self.cfg.critic_on_dead else torch.ones_like(live)
        return (weight * (q - y) ** 2).sum() / weight.sum().clamp(min=1.0), q

    def actor_loss(self, b: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """-Q of agent i's straight-through Gumbel sample, the others' replayed actions in its
        critic input (eq. 4), averaged over live agents; and the mean squared logit."""
        live = self._live(b.alive)
        logits = self.actor(b.obs)
        pi = gumbel_softmax_st(
            masked_logits(logits, self._mask(b.action_mask)), self.generator, self.cfg.gumbel_temperature
        )
        replay = self._one_hot(b.action)
        if self.cfg.death_mask:  # mask slot j before the [B, n, n, A] joint is built
            pi, replay = pi * live[..., None], replay * live[..., None]
        joint = torch.where(self._eye, pi[:, None], replay[:, None])  # [B, n, n, A]
        self.critic.requires_grad_(False)  # the actor loss needs no critic weight gradients
        try:
            q_pi = self.critic(self._critic_parts(b.obs, b.state, joint, live, b.state_zeroed))
        finally:
            self.critic.requires_grad_(True)
        n_live = live.sum().clamp(min=1.0)
        reg = (live[..., None] * logits**2).sum() / (n_live * self.n_actions)
        return -(live * q_pi).sum() / n_live, reg

    def _live(self, alive: torch.Tensor) -> torch.Tensor:
        """The death mask as weights [B, n]: alive flags, or all ones when death masking is off."""
        return alive.float() if self.cfg.death_mask else torch.ones(alive.shape, device=alive.device)

    def _one_hot(self, action: torch.Tensor) -> torch.Tensor:
        return F.one_hot(action, self.n_actions).float()

    def _critic_x(self, obs, state, action, live, state_zeroed: bool = False) -> list[torch.Tensor]:
        """Death-masked critic input parts. `action` is the joint action [B, n, A], the same
        for every agent, or a per-agent joint action [B, n, n, A]; `state_zeroed`: the state
        is already masked (the replay buffer did it, `Batch.state_zeroed`)."""
        if action.dim() == 3:
            action = action[:, None]  # [B, 1, n, A]
        if self.cfg.death_mask:
            action = action * live[:, None, :, None]
        return self._critic_parts(obs, state, action, live, state_zeroed)

    def _critic_parts(self, obs, state, joint, live, state_zeroed: bool = False) -> list[torch.Tensor]:
        """`critic_input` of the death-masked obs and state; `joint` [B, n or 1, n, A] is
        already masked. Observations the critic does not read are not masked (MADDPG)."""
        if self.cfg.death_mask:
            obs = obs * live[..., None] if self.uses_obs else obs
            state = state * live[..., None] if state is not None and not state_zeroed else state
        return self.critic_input(obs, state, joint)

    def _step(self, opt: torch.optim.Optimizer, net: torch.nn.Module, loss: torch.Tensor) -> None:
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            torch.nn.utils.clip_grad_norm_(net.parameters(), self.cfg.grad_clip)
        opt.step()

    # ---- persistence -----------------------------------------------------------------
    def state_dict(self) -> dict:
        """Weights, optimiser moments and generator states, as CPU tensors (on CPU: the
        learner's own tensors, no copies)."""
        return {
            **{name: on_cpu(getattr(self, name).state_dict()) for name in _STATEFUL},
            "generator": self.generator.get_state(),
            "rng": self.rng.bit_generator.state,
        }

    def load_state_dict(self, d: dict) -> None:
        """A `state_dict` of a learner of the same shapes, saved on any device."""
        for name in _STATEFUL:  # modules copy into their tensors, optimisers move to their parameters'
            getattr(self, name).load_state_dict(d[name])
        self.generator.set_state(d["generator"])
        self.rng.bit_generator.state = d["rng"]


_STATEFUL = ("actor", "critic", "actor_target", "critic_target", "actor_opt", "critic_opt")


def on_cpu(obj):
    """A (nested) state dict with every tensor on the CPU; CPU tensors are kept, not copied."""
    if isinstance(obj, torch.Tensor):
        return obj.cpu()
    if isinstance(obj, dict):
        return {k: on_cpu(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [on_cpu(v) for v in obj]
    return obj
