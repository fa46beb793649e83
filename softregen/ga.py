"""The genetic algorithm that evolves growth NCAs (paper section 3; Such et al. 2017).

A simple GA over flat weight vectors: truncation selection keeps the top ``truncation``
individuals as parents; each child is a parent drawn uniformly at random, plus
``sigma * N(0, I)`` Gaussian noise over all its weights; the top ``elitism`` individuals pass
to the next generation unchanged. The initial population is ``N(0, 1) * init_scale``.

The interface follows evosax: explicit parameters and state, ``init`` / ``ask`` / ``tell``,
no hidden globals. Randomness is seeded per generation from ``(seed, generation)``, so the
population of generation g depends only on the seed and the fitness seen so far, and a run
restored from a checkpointed state continues exactly as an uninterrupted one would.

Elites keep their fitness: ``tell`` carries the elites' known fitness into the next state
(``state.fitness``; NaN for the new children), so a caller with a deterministic fitness
function can skip re-evaluating them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class GAParams:
    """Settings of the truncation-selection GA."""

    population: int  # individuals per generation
    truncation: int  # the top T individuals are the parents of the next generation
    elitism: int  # the top M pass on unchanged (M <= T)
    sigma: float  # mutation: child = parent + sigma * N(0, I)
    init_scale: float = 0.1  # initial weights N(0, 1) * init_scale

    def __post_init__(self):
        if self.population < 1:
            raise ValueError(f"population must be >= 1, got {self.population}")
        if not 1 <= self.truncation <= self.population:
            raise ValueError(f"truncation must be in 1..population ({self.population}), got {self.truncation}")
        if not 0 <= self.elitism <= self.truncation:
            raise ValueError(f"elitism must be in 0..truncation ({self.truncation}), got {self.elitism}")
        if self.elitism == self.population:
            raise ValueError("elitism equal to the population leaves no room for children")
        if not self.sigma >= 0 or not self.init_scale >= 0:
            raise ValueError(f"sigma and init_scale must be >= 0, got {self.sigma}, {self.init_scale}")


@dataclass(frozen=True)
class GAState:
    """Everything the GA needs to continue: the current generation's population."""

    generation: int  # index of the generation ``population`` belongs to
    population: np.ndarray  # (population, num_params) float32 genomes to evaluate
    fitness: np.ndarray  # (population,) float64: known fitness (elites), NaN where unknown
    parents: np.ndarray  # (population,) int64: index in the previous generation (-1 at start)
    elite: np.ndarray  # (population,) bool: passed on unchanged from the previous generation
    seed: int


_INIT, _BREED = 0, 1  # streams: the initial population, and the children of each generation


def _rng(seed: int, stream: int, generation: int = 0) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(seed), stream, int(generation)]))


def init(params: GAParams, num_params: int, seed: int) -> GAState:
    """Generation 0: ``population`` genomes drawn from N(0, 1) * init_scale."""
    if num_params < 1:
        raise ValueError(f"num_params must be >= 1, got {num_params}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    pop = (_rng(seed, _INIT).standard_normal((params.population, num_params)) * params.init_scale)
    n = params.population
    return GAState(generation=0, population=pop.astype(np.float32), fitness=np.full(n, np.nan),
                   parents=np.full(n, -1, dtype=np.int64), elite=np.zeros(n, dtype=bool),
                   seed=int(seed))


def ask(state: GAState) -> np.ndarray:
    """The genomes of the current generation, to be evaluated."""
    return state.population


def ranking(fitness: np.ndarray) -> np.ndarray:
    """Indices from best to worst; NaN ranks last, ties keep population order."""
    f = np.asarray(fitness, dtype=np.float64)
    key = np.where(np.isnan(f), -np.inf, f)
    return np.argsort(-key, kind="stable")


def tell(state: GAState, params: GAParams, fitness) -> GAState:
    """Select, mutate and return the next generation's state.

    ``fitness`` holds one value per individual of ``state.population`` (higher is better).
    The next population is the ``elitism`` best, unchanged and in rank order, followed by
    ``population - elitism`` mutated children of parents drawn uniformly from the top
    ``truncation``.
    """
    f = np.asarray(fitness, dtype=np.float64)
    if f.shape != (len(state.population),):
        raise ValueError(f"fitness must have shape ({len(state.population)},), got {f.shape}")
    if len(state.population) != params.population:
        raise ValueError(f"state holds {len(state.population)} individuals, params say {params.population}")
    order = ranking(f)
    rng = _rng(state.seed, _BREED, state.generation)
    n_children = params.population - params.elitism
    parent_idx = order[rng.integers(0, params.truncation, size=n_children)]
    noise = rng.standard_normal((n_children, state.population.shape[1]), dtype=np.float32)
    elites = order[:params.elitism]
    # In place, into the next population: the same float32 sums as parent + sigma * noise,
    # without the temporary copies of a 100 MB population (a replayed run tells every generation).
    population = np.empty((params.population, state.population.shape[1]), dtype=np.float32)
    np.take(state.population, elites, axis=0, out=population[:params.elitism])
    children = population[params.elitism:]
    np.take(state.population, parent_idx, axis=0, out=children)
    noise *= np.float32(params.sigma)
    children += noise
    known = np.concatenate([f[elites], np.full(n_children, np.nan)])
    return replace(state, generation=state.generation + 1, population=population, fitness=known,
                   parents=np.concatenate([elites, parent_idx]).astype(np.int64),
                   elite=np.arange(params.population) < params.elitism)


def replay(params: GAParams, num_params: int, seed: int, fitness_history) -> GAState:
    """The state after ``init`` and one ``tell`` per row of ``fitness_history`` (G, population).

    A generation's population depends only on the seed and the fitness seen so far, so
    replaying the fitness a run recorded rebuilds its state exactly, without evaluating anyone:
    a checkpoint need not hold the population (a 1000-genome LSTM population is 109 MB; its
    fitness history over 1000 generations 8 MB, less compressed).
    """
    hist = np.asarray(fitness_history, dtype=np.float64)
    if hist.ndim != 2 or hist.shape[1] != params.population:
        raise ValueError(f"fitness history must have shape (generations, {params.population}), got {hist.shape}")
    state = init(params, num_params, seed)
    for fitness in hist:
        state = tell(state, params, fitness)
    return state

