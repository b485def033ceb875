"""Statistics over seeds: smoothed curves with Student-t bands, final rates, IQM, P(improvement).

Curves (paper section 5.1: "five random seeds ... 95% confidence interval and moving averaged
with a window of 3"):
  1. per seed, the evaluations sorted by env_steps are smoothed with a *trailing* moving
     average of window 3: point k is the mean of evaluations k-2, k-1, k (the first two points
     average the one or two evaluations there are);
  2. at each env_steps, the mean over the seeds that have an evaluation there, with the
     Student-t 95% interval mean +- t_{0.975, n-1} * s / sqrt(n) (s the sample standard
     deviation, ddof = 1). With one seed there is no spread to estimate: the band collapses
     to the mean (ci_low = ci_high = mean), and `seeds` = 1 says so.
  Rates are clipped to [0, 1] after the interval is computed (`bounds`), since a rate cannot
  leave it; pass bounds=None for the raw interval.

Final win rate of a configuration: each seed's score is the mean of its last 3 evaluations,
i.e. the last point of its smoothed curve (so Table 1 and the figures' right ends agree),
then mean over seeds with the same t interval.

Equivalence of two sets of seeds (`equivalence`: a rerun on another CPU against the published
runs, whose floats cannot agree bit for bit): Welch's t over the seeds' final rates, the
difference d = mean(a) - mean(b) with standard error se = sqrt(s_a^2/n_a + s_b^2/n_b) and the
Welch-Satterthwaite degrees of freedom; two one-sided tests (TOST, Schuirmann 1987) of
|d| >= margin give p_equivalent = max(P(T >= (d + margin)/se), P(T <= (d - margin)/se)),
"agrees" below alpha (the 1 - 2 alpha interval of d lies inside +-margin); else Welch's
two-sided test of d = 0 below alpha "differs"; else, or with fewer than 2 seeds on a side (no
spread to estimate), "too few seeds". `power` is the TOST's chance of "agrees" at a true d = 0
with the spread and seed counts in hand, 2 T(margin/se - t_{1-alpha}) - 1 (0 at worst).

Aggregates across tasks (task = scale x obstacles), after Agarwal et al. 2021 ("Deep RL at the
edge of the statistical precipice", the rliable library):
  - IQM: the interquartile mean of all (task, seed) final scores pooled, i.e.
    scipy.stats.trim_mean(scores, 0.25) (`trim_mean`): the lowest and highest floor(N / 4) are dropped;
  - probability of improvement P(X > Y): per task, the Mann-Whitney statistic over seeds,
    mean over all pairs (i, j) of [x_i > y_j] + 0.5 [x_i == y_j], averaged over the tasks
    where both X and Y have scores;
  - 95% intervals from a stratified bootstrap: each replicate resamples the seeds within each
    task with replacement (X's and Y's independently for P(X > Y)); the interval is the
    2.5 and 97.5 percentiles of `BOOTSTRAP_REPS` replicates drawn from
    numpy.random.default_rng(BOOTSTRAP_SEED), so the numbers are the same on every run.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np
import pandas as pd
from scipy.special import ndtri, stdtr, stdtrit

WINDOW = 3
CONFIDENCE = 0.95
LAST_K = 3
BOOTSTRAP_REPS = 2000
BOOTSTRAP_SEED = 0
RATE_BOUNDS = (0.0, 1.0)

Bounds = tuple[float, float] | None


def moving_average(values: Sequence[float], window: int = WINDOW) -> np.ndarray:
    """Trailing mean over the last `window` values (fewer at the start)."""
    x = np.asarray(values, np.float64)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    c = np.concatenate([[0.0], np.cumsum(x)])
    k = np.arange(1, len(x) + 1)
    lo = np.maximum(k - window, 0)
    return (c[k] - c[lo]) / (k - lo)


# The three quantities below are scipy.stats' own (t.ppf and norm.ppf are these special
# functions; trim_mean is this partition), computed here because importing scipy.stats costs
# about a second in every process that reports, the command line's included.


def t_quantile(p: float, df: int) -> float:
    """The p-quantile of Student's t with df degrees of freedom (scipy.stats.t.ppf)."""
    return float(stdtrit(df, p))


def normal_quantile(p: float) -> float:
    """The p-quantile of the standard normal (scipy.stats.norm.ppf)."""
    return float(ndtri(p))


def trim_mean(a: np.ndarray, proportion: float, axis: int = 0) -> np.ndarray:
    """The mean along `axis` without the lowest and highest int(proportion * N) values
    (scipy.stats.trim_mean for a non-empty numpy array)."""
    a = np.asarray(a)
    nobs = a.shape[axis]
    low = int(proportion * nobs)
    high = nobs - low
    if low > high:
        raise ValueError("Proportion too big.")
    part = np.partition(a, (low, high - 1), axis)
    keep = [slice(None)] * part.ndim
    keep[axis] = slice(low, high)
    return np.mean(part[tuple(keep)].astype(np.float64, copy=False), axis=axis)


def t_interval(
    values: Sequence[float] | np.ndarray, confidence: float = CONFIDENCE, bounds: Bounds = RATE_BOUNDS
) -> tuple[float, float, float, int]:
    """(mean, low, high, n) of the Student-t interval of the mean; n = 1 -> low = high = mean;
    n = 0 -> NaNs."""
    x = np.asarray(values, np.float64)
    n = len(x)
    if n == 0:
        return (float("nan"),) * 3 + (0,)
    mean = float(x.mean())
    if n == 1:
        low = high = mean
    else:
        half = float(t_quantile(0.5 + confidence / 2, n - 1) * x.std(ddof=1) / np.sqrt(n))
        low, high = mean - half, mean + half
    if bounds is not None:
        low, high = float(np.clip(low, *bounds)), float(np.clip(high, *bounds))
    return mean, low, high, n


def smooth(df: pd.DataFrame, keys: Sequence[str], value: str = "win_rate", window: int = WINDOW) -> pd.DataFrame:
    """keys + seed + env_steps + `value`, each (keys, seed) series sorted by env_steps and
    replaced by its trailing moving average."""
    cols = list(keys) + ["seed"]
    out = df[cols + ["env_steps", value]].sort_values(cols + ["env_steps"], kind="stable").reset_index(drop=True)
    out[value] = out.groupby(cols, sort=False)[value].transform(lambda s: moving_average(s.to_numpy(), window))
    return out


def curves(
    df: pd.DataFrame,
    keys: Sequence[str],
    value: str = "win_rate",
    window: int = WINDOW,
    confidence: float = CONFIDENCE,
    bounds: Bounds = RATE_BOUNDS,
) -> pd.DataFrame:
    """keys + env_steps, mean, ci_low, ci_high, seeds: the smoothed curve's mean over seeds
    and its t band at every evaluation point (see the module docstring)."""
    keys = list(keys)
    columns = keys + ["env_steps", "mean", "ci_low", "ci_high", "seeds"]
    if df.empty:
        return pd.DataFrame(columns=columns)
    sm = smooth(df, keys, value, window)
    rows = []
    for group, part in sm.groupby(keys + ["env_steps"], sort=True):
        mean, low, high, n = t_interval(part[value].to_numpy(), confidence, bounds)
        rows.append((*group, mean, low, high, n))
    out = pd.DataFrame(rows, columns=columns)
    out["seeds"] = out["seeds"].astype(np.int64)
    out["env_steps"] = out["env_steps"].astype(np.int64)
    return out


def final_scores(df: pd.DataFrame, keys: Sequence[str], value: str = "win_rate", last_k: int = LAST_K) -> pd.DataFrame:
    """keys + seed + score: each seed's mean of its last `last_k` evaluations."""
    cols = list(keys) + ["seed"]
    if df.empty:
        return pd.DataFrame(columns=cols + ["score"])
    ordered = df.sort_values(cols + ["env_steps"], kind="stable")
    tail = ordered.groupby(cols, sort=True).tail(last_k)
    return tail.groupby(cols, sort=True)[value].mean().rename("score").reset_index()


def final_rates(
    df: pd.DataFrame,
    keys: Sequence[str],
    value: str = "win_rate",
    last_k: int = LAST_K,
    confidence: float = CONFIDENCE,
    bounds: Bounds = RATE_BOUNDS,
) -> pd.DataFrame:
    """keys + mean, ci_low, ci_high, seeds: the final rate over seeds with its t interval."""
    keys = list(keys)
    columns = keys + ["mean", "ci_low", "ci_high", "seeds"]
    scores = final_scores(df, keys, value, last_k)
    if scores.empty:
        return pd.DataFrame(columns=columns)
    rows = [
        (*(g if isinstance(g, tuple) else (g,)), *t_interval(p["score"].to_numpy(), confidence, bounds))
        for g, p in scores.groupby(keys, sort=True)
    ]
    out = pd.DataFrame(rows, columns=columns)
    out["seeds"] = out["seeds"].astype(np.int64)
    return out


# ---- equivalence of two sets of seeds ------------------------------------------------------

EQUIVALENCE_MARGIN = 0.10  # a win rate within 10 points of the published one agrees
EQUIVALENCE_ALPHA = 0.05


@dataclass(frozen=True)
class Equivalence:
    """`equivalence(a, b)`: the verdict and what it rests on (module docstring)."""

    verdict: str  # "agrees", "differs" or "too few seeds"
    n_a: int
    n_b: int
    difference: float  # mean(a) - mean(b)
    low: float  # the 1 - 2 alpha interval of the difference (NaN with fewer than 2 seeds a side)
    high: float
    p_equivalent: float  # the TOST's p
    p_different: float  # Welch's two-sided p
    power: float  # of the TOST at a true difference 0


def equivalence(
    a: Sequence[float] | np.ndarray,
    b: Sequence[float] | np.ndarray,
    margin: float = EQUIVALENCE_MARGIN,
    alpha: float = EQUIVALENCE_ALPHA,
) -> Equivalence:
    """Do the seeds `a` and `b` agree within `margin` (module docstring)?"""
    x, y = np.asarray(a, np.float64), np.asarray(b, np.float64)
    nan = float("nan")
    d = float(x.mean() - y.mean()) if len(x) and len(y) else nan
    if len(x) < 2 or len(y) < 2:
        return Equivalence("too few seeds", len(x), len(y), d, nan, nan, nan, nan, 0.0)
    va, vb = x.var(ddof=1) / len(x), y.var(ddof=1) / len(y)
    se = float(np.sqrt(va + vb))
    if se == 0.0:  # no spread on either side: the difference is what it is
        verdict = "agrees" if abs(d) < margin else "differs"
        return Equivalence(verdict, len(x), len(y), d, d, d, float(abs(d) >= margin), float(d == 0), 1.0)
    df = float((va + vb) ** 2 / (va**2 / (len(x) - 1) + vb**2 / (len(y) - 1)))
    p_equivalent = float(max(1 - stdtr(df, (d + margin) / se), stdtr(df, (d - margin) / se)))
    p_different = float(2 * stdtr(df, -abs(d) / se))
    half = float(stdtrit(df, 1 - alpha)) * se
    power = max(0.0, float(2 * stdtr(df, margin / se - stdtrit(df, 1 - alpha)) - 1))
    verdict = "agrees" if p_equivalent < alpha else "differs" if p_different < alpha else "too few seeds"
    return Equivalence(verdict, len(x), len(y), d, d - half, d + half, p_equivalent, p_different, power)


# ---- aggregates across tasks -------------------------------------------------------------

TaskScores = Mapping[object, Sequence[float]]  # task -> per-seed scores


def iqm(scores: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: drop the lowest and highest floor(N/4), average the rest."""
    x = np.asarray(scores, np.float64).ravel()
    return float(trim_mean(x, 0.25)) if len(x) else float("nan")


def _tasks(scores: TaskScores) -> list:
    return sorted((t for t in scores if len(scores[t])), key=repr)


def _percentiles(reps: np.ndarray, confidence: float) -> tuple[float, float]:
    a = (1 - confidence) / 2 * 100
    lo, hi = np.percentile(reps, [a, 100 - a])
    return float(lo), float(hi)


def iqm_bootstrap(
    scores: TaskScores, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """(IQM, low, high) of the pooled scores with a stratified bootstrap interval."""
    tasks = _tasks(scores)
    if not tasks:
        return (float("nan"),) * 3
    arrays = [np.asarray(scores[t], np.float64) for t in tasks]
    point = iqm(np.concatenate(arrays))
    rng = np.random.default_rng(seed)
    pooled = np.concatenate([a[rng.integers(0, len(a), size=(reps, len(a)))] for a in arrays], axis=1)
    boot = trim_mean(pooled, 0.25, axis=1)
    return (point, *_percentiles(boot, confidence))


def _poi(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) over the last two axes' pairs: x [..., n], y [..., m] -> [...]."""
    d = x[..., :, None] - y[..., None, :]
    return ((d > 0) + 0.5 * (d == 0)).mean(axis=(-2, -1))


def probability_of_improvement(x: TaskScores, y: TaskScores) -> float:
    """P(X > Y) averaged over the tasks both have scores for (NaN when there is none)."""
    tasks = [t for t in _tasks(x) if len(y.get(t, ()))]
    if not tasks:
        return float("nan")
    return float(np.mean([_poi(np.asarray(x[t], float), np.asarray(y[t], float)) for t in tasks]))


def poi_bootstrap(
    x: TaskScores, y: TaskScores, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED, confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """(P(X > Y), low, high) with a stratified bootstrap interval (X's and Y's seeds resampled
    independently within each task)."""
    tasks = [t for t in _tasks(x) if len(y.get(t, ()))]
    if not tasks:
        return (float("nan"),) * 3
    point = probability_of_improvement(x, y)
    rng = np.random.default_rng(seed)
    per_task = []
    for t in tasks:
        a, b = np.asarray(x[t], float), np.asarray(y[t], float)
        xa = a[rng.integers(0, len(a), size=(reps, len(a)))]
        yb = b[rng.integers(0, len(b), size=(reps, len(b)))]
        per_task.append(_poi(xa, yb))
    boot = np.mean(per_task, axis=0)
    return (point, *_percentiles(boot, confidence))


def task_scores(scores: pd.DataFrame, algorithm: str, tasks: Sequence[tuple] | None = None) -> dict:
    """{(scale, obstacles): seed scores} of one algorithm from a `final_scores` table keyed by
    algorithm, scale, obstacles (restricted to `tasks` when given)."""
    part = scores[scores["algorithm"] == algorithm]
    out = {}
    for (scale, obst), p in part.groupby(["scale", "obstacles"], sort=True):
        task = (int(scale), bool(obst))
        if tasks is None or task in tasks:
            out[task] = p.sort_values("seed")["score"].to_numpy(np.float64)
    return out
