"""The h-MADDPG run: `train.Run` over a `MacroBatch` (Algorithm 1).

One iteration is one macro interval of every arena: the high level samples a macro for every
red UAV from the view (masked to the available macros), the frozen low level (the pretrained
skills of `HierarchyConfig.skills`, or the scripted one when that is None) flies the interval,
and one transition per arena goes to the replay buffer: the decision's view, the macros, R_t
(`hmaddpg.interval_reward`), the episode end and the primitive steps taken; the next decision's
view is the buffer's next row. Finished arenas stand still for the rest of their interval and
restart after it.

Environment steps are primitive arena-steps actually taken (an arena standing still after its
episode ended takes none), so `steps`, `eval_every`, `ckpt_every`, `learning_starts` and
`update_every` mean what they mean for the primitive learners: with the paper's one update per
100 environment steps and interval 5, the high level takes one update per 20 transitions.

Evaluation plays the same fixed episodes as `evaluate.evaluate` (arenas 0..99, episode 0 of the
evaluation stream) through a MacroBatch with the greedy high level; the final recording labels
each red UAV with the macro it is flying (`pipeline.macro.MacroController`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from pipeline.env.observe import red_view
from pipeline.macro import MacroBatch, MacroController, scripted_low_level, with_obstacle_guard

from .evaluate import evaluate_macro
from .hmaddpg import high_view, interval_reward
from .skills import load_skills
from .train import Run, TrainConfig, _restore, make_learner, train_sim_seed


def low_level_of(skills: str | None, obstacle_guard: bool = False):
    """The frozen low level: the skills file's networks, or the scripted controller for None;
    with `obstacle_guard`, under the scripted obstacle swerve (`HierarchyConfig.obstacle_guard`)."""
    low = scripted_low_level if skills is None else load_skills(skills)
    return with_obstacle_guard(low) if obstacle_guard else low


class HRun(Run):
    keeps_steps = True

    def __init__(self, cfg: TrainConfig, out: Path):
        self.hcfg = cfg.hierarchy
        self.low_level = low_level_of(self.hcfg.skills, self.hcfg.obstacle_guard)
        super().__init__(cfg, out)

    def setup_sim(self) -> None:
        h = self.cfg.hierarchy
        self.sim = MacroBatch(self.cfg.env, num_envs=self.cfg.num_envs, seed=train_sim_seed(self.cfg.seed),
                              interval=h.interval, gamma=self.cfg.learner.gamma, fire_interrupt=h.fire_interrupt)
        self.view = self.sim.reset()

    def make_learner(self):
        return make_learner(self.cfg.algo, self.cfg.learner, self.cfg.env, self.cfg.seed,
                            smdp_discount=self.hcfg.smdp_discount)

    def restore_sim(self, sim: dict, view: dict) -> None:
        self.sim.sim.state = _restore(self.sim.state, sim)
        self.view = self.sim.view = _restore(self.view, view)

    def collect_and_learn(self) -> int:
        """One macro interval of every arena (Algorithm 1 lines 6-14) and the updates it pays for."""
        hv = high_view(self.view)
        macros = self.learner.act(hv, explore=True)
        out = self.sim.step(macros, self.low_level)
        self.buffer.add(hv, out.macro, interval_reward(out, self.hcfg), out.done, steps=out.steps)
        self.view = out.view
        self.count_episodes(out.done, out.outcome)
        return self.learn(int(out.steps.sum()))

    def greedy_policy(self):
        return lambda view: self.learner.act(high_view(view), explore=False)

    def greedy_evaluation(self) -> dict:
        cfg, h = self.cfg, self.hcfg
        return evaluate_macro(cfg.env, self.greedy_policy(), self.low_level, cfg.eval_episodes,
                              interval=h.interval, fire_interrupt=h.fire_interrupt)

    def episode_policy(self):
        """The greedy hierarchy as a primitive policy, labelled with each UAV's running macro."""
        env, h = self.cfg.env, self.hcfg

        def macro_policy(cfg, state, mask) -> np.ndarray:
            red = red_view(cfg, state)
            return self.learner.act(high_view(_MacroInputs(red.obs, red.state, mask, red.alive)), explore=False)

        macro_policy.__name__ = self.cfg.algo
        controller = MacroController(env, macro_policy, self.low_level, interval=h.interval,
                                     fire_interrupt=h.fire_interrupt)
        return controller, controller.labels


class _MacroInputs:
    """The fields of a MacroView that `high_view` reads."""

    def __init__(self, obs, state, macro_mask, alive):
        self.obs, self.state, self.macro_mask, self.alive = obs, state, macro_mask, alive
