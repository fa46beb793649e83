"""Comparing treatments over runs (softregen.comparison) and the paper's split of 3D robots."""

from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

from softregen import comparison, morphology, paper


def test_bootstrap_band_holds_the_mean_and_narrows_with_more_runs():
    rng = np.random.default_rng(0)
    few = rng.normal(10, 2, (4, 30))
    many = rng.normal(10, 2, (40, 30))
    m, lo, hi = comparison.bootstrap_band(few, n_resamples=2000)
    np.testing.assert_allclose(m, few.mean(axis=0))
    assert np.all(lo <= m) and np.all(m <= hi)
    _, lo2, hi2 = comparison.bootstrap_band(many, n_resamples=2000)
    assert np.median(hi2 - lo2) < np.median(hi - lo) / 2
    again = comparison.bootstrap_band(few, n_resamples=2000)
    np.testing.assert_array_equal(again[1], lo)  # seeded
    flat = comparison.bootstrap_band(np.ones((5, 3)))
    np.testing.assert_array_equal(flat[1], flat[2])  # no spread: the band is the mean
    with pytest.raises(ValueError, match="runs, generations"):
        comparison.bootstrap_band(np.ones(3))


def test_difference_finds_a_clear_shift_and_no_shift_between_equal_samples():
    a = np.arange(8.0) + 20
    b = np.arange(8.0)
    d = comparison.difference(a, b)
    assert d["difference"] == pytest.approx(20.0)
    assert 0 < d["low"] <= 20 <= d["high"]
    assert d["p_mwu"] == pytest.approx(2 / 12870)  # exact two-sided: the one extreme split of C(16, 8)
    same = comparison.difference(b, b)
    assert same["difference"] == 0 and same["low"] <= 0 <= same["high"] and same["p_mwu"] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="both sides"):
        comparison.difference([], b)


def test_reading_follows_the_ci_and_needs_five_runs_a_side():
    assert comparison.reading(1.0, 3.0, +1, 6, 6) == "agrees"
    assert comparison.reading(1.0, 3.0, -1, 6, 6) == "reversed"
    assert comparison.reading(-3.0, -1.0, -1, 6, 6) == "agrees"
    assert comparison.reading(-1.0, 3.0, +1, 24, 24) == "not resolved"
    assert comparison.reading(1.0, 3.0, +1, 4, 24) == "not resolved"
    with pytest.raises(ValueError, match="paper_sign"):
        comparison.reading(1.0, 3.0, 0, 6, 6)


def _run(network, final, generations=3, done=None):
    done = generations if done is None else done
    best = np.linspace(0, final, done)
    return SimpleNamespace(config=SimpleNamespace(network=network, generations=generations),
                           generations=pd.DataFrame({"generation": np.arange(done), "best_so_far": best}))


def test_compare_networks_reads_the_paper_only_with_enough_finished_runs():
    labels = {"ff": "feed forward", "lstm": "LSTM"}
    runs = [_run("ff", 10 + k) for k in range(6)] + [_run("lstm", k) for k in range(6)]
    c = paper.compare_networks(runs, labels, paper_better="ff", paper_runs=24)
    assert c["runs"] == "6 + 6" and c["difference"] == pytest.approx(10.0) and c["reading"] == "agrees"
    assert paper.compare_networks(runs, labels, paper_better="lstm")["reading"] == "reversed"
    unfinished = [_run("lstm", 50, done=2)]  # not at its last generation: not counted
    c = paper.compare_networks(runs[:2] + unfinished, labels, paper_better="ff")
    assert c["runs"] == "2 + 0" and c["difference"] is None and c["reading"] == "not resolved"


def test_body_group_splits_planar_from_three_dimensional_bodies():
    sheet = np.zeros((1, 7, 7), np.uint8)
    sheet[0, 2:5, 1:6] = 1
    assert morphology.body_group(sheet) == morphology.PLANAR
    wall = np.zeros((7, 7, 7), np.uint8)
    wall[0:4, 3, 1:6] = 3  # one voxel thick along y
    assert morphology.body_group(wall) == morphology.PLANAR
    block = wall.copy()
    block[0, 4, 2] = 1  # one more voxel behind it: two thick along y
    assert morphology.body_group(block) == morphology.THREE_D
    assert morphology.body_group(np.zeros((7, 7, 7), np.uint8)) == "empty"


def test_compare_columns_gives_each_networks_mean_and_the_difference_per_measure():
    labels = {"ff": "feed forward", "lstm": "LSTM"}
    table = pd.DataFrame({"network": ["feed forward"] * 5 + ["LSTM"] * 5,
                          "at dt": [10.0, 11, 12, 13, 14] + [1.0, 2, 3, 4, 5],
                          "at dt/4": [1.0, 2, 3, 4, 5] + [1.0, 2, 3, 4, np.nan]})
    out = paper.compare_columns(table, labels, ["at dt", "at dt/4"]).set_index("measure")
    assert out.loc["at dt", "feed forward mean"] == pytest.approx(12.0)
    assert out.loc["at dt", "difference"] == pytest.approx(9.0)
    assert 0 < out.loc["at dt", "CI low"] <= 9 <= out.loc["at dt", "CI high"]
    assert out.loc["at dt", "p (Mann-Whitney U)"] == pytest.approx(2 / 252)  # the one extreme split of C(10, 5)
    assert out.loc["at dt/4", "LSTM runs"] == 4  # a missing distance is left out, not read as zero
    assert out.loc["at dt/4", "difference"] == pytest.approx(0.5)
    with pytest.raises(ValueError, match="no column 'at dt/8'"):
        paper.compare_columns(table, labels, ["at dt/8"])
