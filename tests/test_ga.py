"""The truncation-selection GA: selection, mutation, elitism, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from softregen import ga
from softregen.ga import GAParams


@pytest.fixture
def params():
    return GAParams(population=40, truncation=8, elitism=3, sigma=0.05, init_scale=0.1)


def test_init_draws_scaled_normal_weights(params):
    s = ga.init(params, 5000, seed=1)
    assert s.population.shape == (40, 5000) and s.population.dtype == np.float32
    assert abs(s.population.std() - 0.1) < 0.002 and abs(s.population.mean()) < 0.002
    assert np.isnan(s.fitness).all() and s.generation == 0
    np.testing.assert_array_equal(ga.init(params, 5000, seed=1).population, s.population)
    assert not np.array_equal(ga.init(params, 5000, seed=2).population, s.population)


@pytest.mark.parametrize("population,truncation,elitism", [(10, 2, 1), (40, 8, 3), (25, 5, 5)])
def test_tell_keeps_elites_and_breeds_from_the_top(population, truncation, elitism):
    p = GAParams(population=population, truncation=truncation, elitism=elitism, sigma=0.05)
    s = ga.init(p, 50, seed=0)
    fitness = np.random.default_rng(0).permutation(population).astype(float)
    order = np.argsort(-fitness)
    nxt = ga.tell(s, p, fitness)
    assert nxt.generation == 1 and nxt.population.shape == s.population.shape
    # Elites: the top M, unchanged, in rank order, with their fitness known.
    np.testing.assert_array_equal(nxt.population[:elitism], s.population[order[:elitism]])
    np.testing.assert_array_equal(nxt.fitness[:elitism], fitness[order[:elitism]])
    assert np.isnan(nxt.fitness[elitism:]).all()
    assert nxt.elite.sum() == elitism and nxt.elite[:elitism].all()
    # Children: each one's parent is among the top T, and differs from it by sigma * noise.
    parents = nxt.parents[elitism:]
    assert set(parents.tolist()) <= set(order[:truncation].tolist())
    noise = (nxt.population[elitism:] - s.population[parents]) / p.sigma
    assert abs(noise.std() - 1.0) < 0.05 and abs(noise.mean()) < 0.05


def test_parents_are_drawn_uniformly_from_the_top():
    p = GAParams(population=2001, truncation=4, elitism=1, sigma=0.1)
    s = ga.init(p, 2, seed=3)
    nxt = ga.tell(s, p, np.arange(2001.0))
    counts = np.bincount(nxt.parents[1:], minlength=2001)[-4:]
    assert counts.sum() == 2000 and counts.min() > 400  # each of the top 4 about 500 times


def test_zero_sigma_copies_parents():
    p = GAParams(population=12, truncation=3, elitism=0, sigma=0.0)
    s = ga.init(p, 7, seed=0)
    nxt = ga.tell(s, p, np.arange(12.0))
    np.testing.assert_array_equal(nxt.population, s.population[nxt.parents])


def test_tell_is_deterministic_given_seed_generation_and_fitness(params):
    s = ga.init(params, 30, seed=5)
    f = np.random.default_rng(1).normal(size=40)
    a, b = ga.tell(s, params, f), ga.tell(s, params, f)
    np.testing.assert_array_equal(a.population, b.population)
    c = ga.tell(ga.init(params, 30, seed=6), params, f)
    assert not np.array_equal(a.population[params.elitism:], c.population[params.elitism:])


def test_ranking_puts_nan_last_and_keeps_ties_in_order():
    np.testing.assert_array_equal(ga.ranking([1.0, np.nan, 3.0, 1.0]), [2, 0, 3, 1])


def test_ga_climbs_a_toy_objective():
    p = GAParams(population=30, truncation=6, elitism=1, sigma=0.05, init_scale=1.0)
    s = ga.init(p, 10, seed=0)
    target = np.linspace(-1, 1, 10)
    first = best = None
    for _ in range(60):
        f = -((s.population - target) ** 2).sum(1)
        best = f.max()
        first = best if first is None else first
        s = ga.tell(s, p, f)
    assert first < -2.0 and best > -0.1


def test_fitness_of_the_wrong_length_is_an_error(params):
    with pytest.raises(ValueError, match="shape"):
        ga.tell(ga.init(params, 4, seed=0), params, np.zeros(3))


@pytest.mark.parametrize("kwargs,match", [
    ({"population": 0, "truncation": 1, "elitism": 0}, "population"),
    ({"population": 10, "truncation": 11, "elitism": 0}, "truncation"),
    ({"population": 10, "truncation": 3, "elitism": 4}, "elitism"),
    ({"population": 10, "truncation": 3, "elitism": 1, "sigma": -1}, "sigma")])
def test_bad_params_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GAParams(**{"sigma": 0.1, **kwargs})


def test_seed_must_be_a_non_negative_integer(params):
    with pytest.raises(ValueError, match="seed"):
        ga.init(params, 4, seed=-1)


def test_replay_of_the_fitness_history_rebuilds_the_state_exactly(params):
    rng = np.random.default_rng(2)
    state, history = ga.init(params, 30, seed=4), []
    for g in range(5):
        f = np.where(np.isnan(state.fitness), rng.normal(size=40), state.fitness)  # elites keep theirs
        f[rng.integers(40)] = np.nan  # a failed evaluation ranks last
        history.append(f)
        state = ga.tell(state, params, f)
    again = ga.replay(params, 30, 4, history)
    assert again.generation == state.generation == 5
    for k in ("population", "fitness", "parents", "elite"):
        np.testing.assert_array_equal(getattr(again, k), getattr(state, k))
    np.testing.assert_array_equal(ga.replay(params, 30, 4, np.zeros((0, 40))).population,
                                  ga.init(params, 30, 4).population)
    with pytest.raises(ValueError, match=r"fitness history must have shape \(generations, 40\)"):
        ga.replay(params, 30, 4, np.zeros((3, 39)))
