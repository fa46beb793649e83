"""Comparing two treatments over runs (Figs. 3b, 4b, 5e and the side-view figure; DESIGN.md).

A curve over runs is the mean per generation with a 95 % percentile-bootstrap band (the runs
resampled 10,000 times, seeded), every run drawn thin beneath it. Two treatments are compared at
the last generation by the difference of their means, with its bootstrap CI (each treatment's
runs resampled on their own) and a two-sided Mann-Whitney U p-value (scipy.stats). The paper's
reading then "agrees" or is "reversed" when the CI excludes zero on its side or the other, and is
"not resolved" when the CI holds zero or a treatment has fewer than five runs.
"""

from __future__ import annotations

import numpy as np

N_RESAMPLES = 10_000  # bootstrap resamples of the runs (DESIGN.md: at least 10,000)
MIN_RUNS = 5  # runs a side below which a comparison is not read


def bootstrap_band(values, *, confidence: float = 0.95, n_resamples: int = N_RESAMPLES,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean over runs of ``values`` (runs, generations) and its percentile-bootstrap band per
    generation, the runs resampled with replacement (the same resamples for every generation)."""
    v = np.asarray(values, dtype=float)
    if v.ndim != 2 or v.shape[0] == 0:
        raise ValueError(f"bootstrap_band needs a (runs, generations) array with a run, got shape {v.shape}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    mean = v.mean(axis=0)
    if v.shape[0] == 1:
        return mean, mean.copy(), mean.copy()
    rng = np.random.default_rng(seed)
    means = np.empty((n_resamples, v.shape[1]))
    for start in range(0, n_resamples, 1000):  # in blocks: (1000, runs, generations) at a time
        idx = rng.integers(0, v.shape[0], (min(1000, n_resamples - start), v.shape[0]))
        means[start:start + len(idx)] = v[idx].mean(axis=1)
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(means, [alpha, 1.0 - alpha], axis=0)
    return mean, low, high


def difference(a, b, *, confidence: float = 0.95, n_resamples: int = N_RESAMPLES, seed: int = 0) -> dict:
    """mean(a) - mean(b) with its bootstrap CI and the two-sided Mann-Whitney U p-value."""
    from scipy.stats import mannwhitneyu

    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if not len(a) or not len(b):
        raise ValueError(f"difference needs runs on both sides, got {len(a)} and {len(b)}")
    rng = np.random.default_rng(seed)
    boots = (a[rng.integers(0, len(a), (n_resamples, len(a)))].mean(axis=1)
             - b[rng.integers(0, len(b), (n_resamples, len(b)))].mean(axis=1))
    alpha = (1.0 - confidence) / 2.0
    low, high = np.quantile(boots, [alpha, 1.0 - alpha])
    p = float(mannwhitneyu(a, b, alternative="two-sided").pvalue) if len(a) > 1 or len(b) > 1 else float("nan")
    return {"difference": float(a.mean() - b.mean()), "low": float(low), "high": float(high), "p_mwu": p,
            "runs_a": len(a), "runs_b": len(b)}


def reading(low: float, high: float, paper_sign: int, runs_a: int, runs_b: int) -> str:
    """The paper's reading against ours: ``paper_sign`` is +1 if the paper found a > b, -1 if b > a."""
    if paper_sign not in (1, -1):
        raise ValueError(f"paper_sign must be +1 or -1, got {paper_sign!r}")
    if min(runs_a, runs_b) < MIN_RUNS or low <= 0.0 <= high:
        return "not resolved"
    return "agrees" if np.sign(low) == paper_sign else "reversed"


def curves(tables, column: str = "best_so_far") -> np.ndarray:
    """The (runs, generations) array of one generations.csv column, cut to the shortest run."""
    tables = [t for t in tables if len(t)]
    if not tables:
        raise ValueError("no run with a finished generation")
    n = min(len(t) for t in tables)
    return np.stack([t[column].to_numpy(dtype=float)[:n] for t in tables])
