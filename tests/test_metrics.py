"""Regeneration metrics: similarity, bootstrap CIs, locomotion recovery (with the simulator)."""

from __future__ import annotations

import numpy as np
import pytest

from softregen import metrics
from softregen.morphology import MorphologyError


def test_similarity_counts_matching_cells_including_empty():
    a = np.zeros((2, 2, 2), np.uint8)
    b = a.copy()
    assert metrics.similarity(a, b) == 1.0
    b[0, 0, 0] = 3
    assert metrics.similarity(a, b) == pytest.approx(7 / 8)
    a[0, 0, 0] = 4   # both filled, different type: still a mismatch
    assert metrics.similarity(a, b) == pytest.approx(7 / 8)
    with pytest.raises(MorphologyError, match="shapes"):
        metrics.similarity(a, np.zeros((2, 2, 3), np.uint8))


def test_bootstrap_ci_brackets_the_mean_and_narrows_with_more_data():
    rng = np.random.default_rng(1)
    small = rng.normal(0.0, 1.0, 10)
    big = rng.normal(0.0, 1.0, 1000)
    est, lo, hi = metrics.bootstrap_ci(small, seed=0)
    assert lo <= est <= hi and est == pytest.approx(small.mean())
    _, blo, bhi = metrics.bootstrap_ci(big, seed=0)
    assert bhi - blo < hi - lo
    assert metrics.bootstrap_ci(small, seed=3) == metrics.bootstrap_ci(small, seed=3)


def test_bootstrap_ci_degenerate_and_bad_input():
    est, lo, hi = metrics.bootstrap_ci([0.99, 0.99, 0.99])
    assert lo == est == hi == pytest.approx(0.99)
    assert metrics.bootstrap_ci([0.5]) == (0.5, 0.5, 0.5)
    with pytest.raises(ValueError):
        metrics.bootstrap_ci([])
    with pytest.raises(ValueError):
        metrics.bootstrap_ci([1, 2], confidence=1.5)


needs_sim = pytest.mark.skipif(not metrics.sim_available(), reason="softregen.sim is not available yet")


@needs_sim
def test_locomotion_recovery_ratios_with_the_simulator():
    from softregen.sim import SimConfig

    body = np.zeros((3, 3, 4), np.uint8)
    body[0] = 3
    body[0, :, 2:] = 4
    cfg = SimConfig.paper_3d(sim_time=0.06, settle_time=0.01)
    r = metrics.locomotion_recovery(body, body, np.zeros_like(body), cfg)
    assert r["original"] == r["damaged"] and r["damaged_ratio"] == pytest.approx(1.0)
    assert r["regrown"] == 0.0 and r["regrown_ratio"] == 0.0


def test_locomotion_without_simulator_says_so(monkeypatch):
    monkeypatch.setattr(metrics, "sim_available", lambda: False)
    with pytest.raises(ImportError, match="simulator"):
        metrics.distances([np.ones((1, 1, 1), np.uint8)])
