"""Property tests: for random configs, seeds and action sequences, the state never leaves its
limits, and the observations, states and masks agree with a brute-force reading of the state.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pipeline.env import SwarmBatch, SwarmConfig, obs_dim, state_dim
from pipeline.env.config import FIRE, NUM_ACTIONS
from pipeline.env.observe import OWN, PAIR
from pipeline.env.policies import get_enemy

SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow])
EPS_D, EPS_A = 1e-3, 1e-5  # brute-force checks skip pairs this close to a boundary


@st.composite
def scenarios(draw):
    n = draw(st.integers(1, 5))
    half = draw(st.sampled_from([1500.0, 800.0, 450.0]))  # start lines at -half and +half
    cfg = SwarmConfig(
        n_per_team=n,
        obstacles=draw(st.booleans()),
        x_min=-half,
        x_max=half,
        obstacle_x_margin=min(400.0, half - 100.0),
        max_steps=draw(st.integers(2, 40)),
        p_kill=draw(st.sampled_from([0.0, 0.5, 1.0])),
        ammo=draw(st.sampled_from([0, 2, 10])),
        enemy=draw(st.sampled_from(["heuristic", "pursuit", "random", "idle"])),
        state_mode=draw(st.sampled_from(["agent_specific", "concat"])),
    )
    return dict(
        cfg=cfg,
        num_envs=draw(st.integers(1, 4)),
        seed=draw(st.integers(0, 2**63 - 1)),
        action_seed=draw(st.integers(0, 2**32 - 1)),
        steps=draw(st.integers(1, 60)),
        red=draw(st.sampled_from(["random", "fire-happy", "pursuit"])),
    )


def red_actions(kind, cfg, sim, rng):
    e, n = sim.num_envs, cfg.n_per_team
    if kind == "pursuit":
        a = np.asarray(get_enemy("pursuit")(cfg, sim.state, 0), np.int64)
        return np.where(rng.random((e, n)) < 0.2, rng.integers(0, NUM_ACTIONS, (e, n)), a)
    a = rng.integers(0, NUM_ACTIONS, (e, n))
    if kind == "fire-happy":
        a = np.where(rng.random((e, n)) < 0.5, FIRE, a)
    return a


# ---- brute force from the physical state ---------------------------------------------------------


def brute_geometry(cfg, s):
    """float64 distance [E, M, M], bearing [E, M, M], and `near` = pairs close to a boundary."""
    d = s.pos[:, None, :, :] - s.pos[:, :, None, :]  # j - i
    dist = np.hypot(d[..., 0], d[..., 1])
    ang = np.arctan2(d[..., 1], d[..., 0]) - s.heading[:, :, None]
    bearing = np.arctan2(np.sin(ang), np.cos(ang))
    near = (np.abs(dist - cfg.attack_range) < EPS_D) | (np.abs(np.abs(bearing) - cfg.half_beta) < EPS_A)
    near |= np.abs(dist - cfg.detect_range) < EPS_D
    return dist, bearing, near


def check_state(cfg, s, num_envs):
    e, m = num_envs, cfg.n_agents
    assert s.pos.shape == (e, m, 2) and s.alive.shape == (e, m)
    assert np.isfinite(s.pos).all() and np.isfinite(s.heading).all() and np.isfinite(s.speed).all()
    assert (np.abs(s.pos) <= cfg.arena_half).all()
    assert ((s.speed >= cfg.speed_min) & (s.speed <= cfg.speed_max)).all()
    assert ((s.heading >= -math.pi) & (s.heading < math.pi)).all()
    assert ((s.ammo >= 0) & (s.ammo <= cfg.ammo)).all()
    assert ((s.t >= 0) & (s.t <= cfg.max_steps)).all()
    assert s.obstacles.shape == (e, cfg.obstacle_slots, 3)


def check_view(cfg, v, s, decode):
    e, n, m = s.alive.shape[0], cfg.n_per_team, cfg.n_agents
    assert v.obs.shape == (e, n, obs_dim(cfg)) and v.obs.dtype == np.float32
    assert v.state.shape == (e, n, state_dim(cfg)) and v.state.dtype == np.float32
    assert v.action_mask.shape == (e, n, NUM_ACTIONS) and v.action_mask.dtype == np.int8
    assert np.isfinite(v.obs).all() and np.isfinite(v.state).all()
    assert np.array_equal(v.alive, s.alive[:, :n])

    dist, bearing, near = brute_geometry(cfg, s)
    team = np.arange(m) >= n
    enemy = team[None, :] != team[:n, None]  # [n, M]
    alive = s.alive
    sector = (dist[:, :n] < cfg.attack_range) & (np.abs(bearing[:, :n]) < cfg.half_beta)
    sector &= enemy[None] & alive[:, :n, None] & alive[:, None, :]
    undecided = (near[:, :n] & enemy[None] & alive[:, None, :]).any(2)  # [E, n]

    # action mask
    mask = v.action_mask
    dead = ~alive[:, :n]
    assert (mask[dead] == np.array([1, 0, 0, 0, 0, 0])).all()
    assert (mask[~dead][:, :FIRE] == 1).all()
    want_fire = sector.any(2) & (s.ammo[:, :n] > 0)
    ok = ~dead & ~undecided
    assert np.array_equal(mask[..., FIRE][ok], want_fire[ok].astype(np.int8))

    for a in range(e):
        for i in range(n):
            own, slots, _ = decode(cfg, v.obs[a, i])
            assert own[6] == float(alive[a, i])
            # local observation: exactly the alive others within detection range, nearest first
            others = [j for j in range(m) if j != i and alive[a, j]]
            if any(near[a, i, j] for j in others):
                continue
            seen = sorted((dist[a, i, j], j) for j in others if dist[a, i, j] < cfg.detect_range)
            k = len(seen)
            assert (slots[:k, 0] == 1).all() and (slots[k:] == 0).all()
            got = slots[:k, 4].astype(np.float64) * cfg.detect_range
            assert np.allclose(got, [d for d, _ in seen], atol=0.05)
            assert np.all(np.diff(got) >= -0.05)
            assert np.array_equal(slots[:k, 1], [float(team[j] != team[i]) for _, j in seen])
            if cfg.state_mode == "agent_specific":
                _, srow, _ = decode(cfg, v.state[a, i])
                idx = [j for j in range(m) if j != i]
                for slot, j in enumerate(idx):
                    if alive[a, j]:
                        assert srow[slot, 0] == 1
                        assert abs(srow[slot, 4] * cfg.detect_range - dist[a, i, j]) < 0.05
                    else:
                        assert (srow[slot] == 0).all()
    if cfg.state_mode == "concat":
        assert np.array_equal(v.state, np.broadcast_to(v.obs.reshape(e, 1, -1), v.state.shape))


@settings(max_examples=50, **SETTINGS)
@given(scenarios())
def test_random_runs_respect_every_invariant(obs_parts, sc):
    cfg, e = sc["cfg"], sc["num_envs"]
    n = cfg.n_per_team
    rng = np.random.default_rng(sc["action_seed"])
    sim = SwarmBatch(cfg, num_envs=e, seed=sc["seed"])
    view = sim.reset()
    check_state(cfg, sim.state, e)
    check_view(cfg, view, sim.state, obs_parts)
    assert (sim.state.t == 0).all() and sim.state.alive.all() and (sim.state.ammo == cfg.ammo).all()
    for _ in range(sc["steps"]):
        prev = sim.state
        out = sim.step(red_actions(sc["red"], cfg, sim, rng))
        tr = out.transition
        end = tr.state
        check_state(cfg, end, e)
        check_state(cfg, sim.state, e)
        check_view(cfg, out.final, end, obs_parts)
        check_view(cfg, out.view, sim.state, obs_parts)

        # time, deaths, ammunition and motion within the step
        assert np.array_equal(end.t, prev.t + 1)
        assert np.array_equal(out.length, end.t)
        assert not (end.alive & ~prev.alive).any()  # nobody comes back
        spent = prev.ammo - end.ammo
        assert np.isin(spent, (0, 1)).all() and np.array_equal(spent == 1, tr.fired)
        assert not (tr.fired & ~prev.alive).any() and not (tr.hit & ~tr.fired).any()
        lost_now = prev.alive & ~end.alive
        assert np.array_equal(lost_now, tr.shot_down | tr.crashed)
        assert not (tr.shot_down & tr.crashed).any()
        moved = np.hypot(*(end.pos - prev.pos).transpose(2, 0, 1))
        assert (moved <= prev.speed * cfg.dt + 1e-6).all()
        assert (moved[~prev.alive] == 0).all()
        assert (np.abs(end.speed - prev.speed) <= cfg.accel * cfg.dt + 1e-9).all()
        assert np.array_equal(end.speed[~prev.alive], prev.speed[~prev.alive])

        # episode end, outcome, rewards
        red_lost = n - end.alive[:, :n].sum(1)
        blue_lost = n - end.alive[:, n:].sum(1)
        assert np.array_equal(out.red_lost, red_lost) and np.array_equal(out.blue_lost, blue_lost)
        wiped = (red_lost == n) | (blue_lost == n)
        assert np.array_equal(out.done, wiped | (end.t == cfg.max_steps))
        assert np.array_equal(out.truncated, out.done & ~wiped)
        assert np.array_equal(out.outcome, np.sign(blue_lost - red_lost))
        win = (out.done & (out.outcome > 0))[:, None]
        # shooters that hit the same target together share its kill reward
        together = tr.hit[:, :, None] & tr.hit[:, None, :] & (tr.target[:, :, None] == tr.target[:, None, :])
        share = np.where(tr.hit, 1.0 / np.maximum(together.sum(2), 1), 0.0)
        assert np.array_equal(tr.shot_down.sum(1), np.array([len(set(t[h])) for t, h in zip(tr.target, tr.hit)]))
        want = share[:, :n] - 1.0 * lost_now[:, :n] + 3.0 * win
        assert np.array_equal(out.reward, want.astype(np.float32))

        # restarts
        d = out.done
        assert np.array_equal(sim.state.episode, prev.episode + d)
        assert (sim.state.t[d] == 0).all() and sim.state.alive[d].all()
        assert (sim.state.ammo[d] == cfg.ammo).all() and (sim.state.speed[d] == cfg.speed_init).all()
        assert np.array_equal(sim.state.pos[~d], end.pos[~d])
        for name in ("obs", "state", "action_mask", "alive"):
            assert np.array_equal(getattr(out.view, name)[~d], getattr(out.final, name)[~d])


@settings(max_examples=20, **SETTINGS)
@given(scenarios(), st.data())
def test_an_arena_does_not_depend_on_its_neighbours(sc, data):
    cfg, e = sc["cfg"], sc["num_envs"]
    big = e + data.draw(st.integers(1, 5), label="extra arenas")
    acts = np.random.default_rng(sc["action_seed"]).integers(0, NUM_ACTIONS, (sc["steps"], big, cfg.n_per_team))
    a = SwarmBatch(cfg, num_envs=e, seed=sc["seed"])
    b = SwarmBatch(cfg, num_envs=big, seed=sc["seed"])
    va, vb = a.reset(), b.reset()
    assert np.array_equal(va.obs, vb.obs[:e]) and np.array_equal(va.state, vb.state[:e])
    for k in range(sc["steps"]):
        oa, ob = a.step(acts[k, :e]), b.step(acts[k])
        for name in ("obs", "state", "action_mask"):
            assert np.array_equal(getattr(oa.view, name), getattr(ob.view, name)[:e])
        assert np.array_equal(oa.reward, ob.reward[:e]) and np.array_equal(oa.done, ob.done[:e])
        for name in ("pos", "heading", "speed", "alive", "ammo", "obstacles", "t", "episode"):
            assert np.array_equal(getattr(a.state, name), getattr(b.state, name)[:e])


def test_pair_slot_layout_assumed_by_these_tests():
    """The decoding in conftest.decode_obs follows observe's documented sizes."""
    cfg = SwarmConfig(n_per_team=2, obstacles=True)
    assert obs_dim(cfg) == OWN + PAIR * 3 + 5 * cfg.n_obstacles
