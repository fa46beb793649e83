"""Fitness of grown bodies, and where it is computed: in this process or across Ray workers.

The paper's fitness (section 3) is the distance a robot's centre of mass travels, in voxel
lengths, minus 0.0583 per voxel in 3D; a body with no voxels gets 0. ``SimulatorFitness``
computes it with ``softregen.sim``; ``StandInFitness`` is a cheap, deterministic function of
the morphology alone, for tests and toy runs that must not wait for physics.

A backend evaluates a batch of morphologies with one of these fitness functions.
``LocalBackend`` calls it in this process; ``RayBackend`` splits the batch across Ray
workers (a local Ray instance, or an existing cluster given its address) and reassembles
the results in order, so both return the same numbers for a deterministic fitness.
Ray is optional (``pip install 'softregen[ray]'``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import morphology as morph
from .materials import BONE, MUSCLE, MUSCLE_COUNTER

VOXEL_COST_3D = 0.0583  # the paper's 3D fitness penalty per non-empty voxel


@dataclass(frozen=True)
class Evaluation:
    """Per-robot results of one batch, aligned with the morphologies evaluated."""

    fitness: np.ndarray  # (n,) float64: the GA's objective
    distance: np.ndarray  # (n,) float64: centre-of-mass travel, voxel lengths
    diverged: np.ndarray  # (n,) bool: the simulation blew up (fitness 0)

    def __len__(self) -> int:
        return len(self.fitness)

    @staticmethod
    def empty(n: int) -> "Evaluation":
        return Evaluation(np.zeros(n), np.zeros(n), np.zeros(n, dtype=bool))

    def take(self, idx) -> "Evaluation":
        return Evaluation(self.fitness[idx], self.distance[idx], self.diverged[idx])

    @staticmethod
    def concat(parts) -> "Evaluation":
        parts = list(parts)
        if not parts:
            return Evaluation.empty(0)
        return Evaluation(*(np.concatenate([getattr(p, k) for p in parts])
                            for k in ("fitness", "distance", "diverged")))


def _as_bodies(morphologies) -> np.ndarray:
    bodies = np.asarray(morphologies)
    if bodies.ndim != 4:
        raise morph.MorphologyError(
            f"morphologies must be a (n, z, y, x) array of bodies, got shape {bodies.shape}")
    if len(bodies):
        morph.validate(bodies.reshape(-1, *bodies.shape[2:]), name="morphologies")
    return bodies.astype(np.uint8, copy=False)


WORLDS = ("floor", "side")  # the paper's (softregen.sim: sheets on Voxelyze's floor) and the side view (softregen.sim2d)
ENSEMBLE_DT_STEP = 0.005  # time-step fraction between successive members of a fitness ensemble
# In the side-view world each further member halves the step instead (0.5, 0.25, ...): there a
# hopping block can travel far by the integrator's error alone, smoothly in the step (a 7x7
# block of muscle evolved in 12 generations: 30.7 voxel lengths at dt_frac 0.5, 30.3-30.9 from
# 0.485 to 0.5, 8.7 at 0.25, 0.6-0.7 at 0.0625 and 0.031), while a walker's distance stays put
# (16.8 at 0.5, 17.7 at 0.25); the minimum over a halved step lets only the second win.
SIDE_ENSEMBLE_RATIO = 0.5
MAX_ENSEMBLE = 20
REDUCTIONS = {"median": np.median, "min": np.min, "mean": np.mean}


class SimulatorFitness:
    """The paper's fitness, from ``softregen.sim`` at the paper's 2D or 3D settings.

    Empty bodies are not simulated (fitness 0). ``sim_overrides`` change SimConfig fields,
    e.g. ``{"sim_time": 0.2}`` for a short toy run. ``world="side"`` stands 2D bodies up in
    the side-view world of ``softregen.sim2d`` (SideConfig.side_2d and its fields) instead of
    laying them on the paper's floor.

    ``ensemble`` > 1 simulates each body that many times, member ``k`` with the time-step
    fraction lowered by ``k * ENSEMBLE_DT_STEP`` (0.9, 0.895, 0.89, ...: the same physics,
    integrated a little differently), and scores it by ``reduce`` (median, min or mean) of the
    runs. A walking body travels the same distance in every run; a hopping, tumbling one is
    chaotic (contact timing amplifies the smallest differences), and a single run lets
    evolution select the luckiest trajectory rather than the best body: see
    bench/fitness_chaos.py. (Changing gravity by parts per million instead decorrelates the
    runs too little: the hopper there keeps 26.9 of its 38.4 as the median of five.) A body
    counts as diverged if any run diverged. In the side-view world each member halves the
    step instead (SIDE_ENSEMBLE_RATIO), against bodies that travel by the integrator's error.
    """

    name = "simulator"

    def __init__(self, dim: int, sim_overrides: dict | None = None, *, ensemble: int = 1,
                 reduce: str = "median", world: str = "floor"):
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        if world not in WORLDS:
            raise ValueError(f"world must be one of {', '.join(WORLDS)}, got {world!r}")
        if world == "side" and dim != 2:
            raise ValueError("the side-view world takes 2D bodies only (dim 2)")
        if int(ensemble) != ensemble or not 1 <= ensemble <= MAX_ENSEMBLE:
            raise ValueError(f"fitness ensemble must be an int from 1 to {MAX_ENSEMBLE}, got {ensemble!r}")
        if reduce not in REDUCTIONS:
            raise ValueError(f"fitness reduce must be one of {', '.join(REDUCTIONS)}, got {reduce!r}")
        self.dim = dim
        self.sim_overrides = dict(sim_overrides or {})
        self.ensemble, self.reduce = int(ensemble), reduce
        self.world = world
        self.sim_config()  # refuse overrides the world's config does not take, now

    def describe(self) -> dict:
        d = {"name": self.name, "dim": self.dim, "sim_overrides": self.sim_overrides}
        if self.world != "floor":  # the paper's world: config.json of its runs stays as it was
            d["world"] = self.world
        if self.ensemble > 1:
            d.update(ensemble=self.ensemble, reduce=self.reduce,
                     dt_frac=[self.sim_config(k).dt_frac for k in range(self.ensemble)])
        return d

    def sim_config(self, member: int = 0):
        """The SimConfig (SideConfig in the side-view world) of ensemble member ``member`` (0: the
        preset's settings)."""
        if self.world == "side":
            from .sim2d import SideConfig

            base = SideConfig.side_2d
        else:
            from .sim import SimConfig

            base = SimConfig.paper_3d if self.dim == 3 else SimConfig.paper_2d
        try:
            config = base(**self.sim_overrides)
        except TypeError as e:
            raise ValueError(f"the {self.world} world's simulator does not take these settings: {e}") from None
        if member == 0:
            return config
        if self.world == "side":  # halve the step per member: see SIDE_ENSEMBLE_RATIO
            return base(**{**self.sim_overrides, "dt_frac": round(config.dt_frac * SIDE_ENSEMBLE_RATIO ** member, 6)})
        return base(**{**self.sim_overrides, "dt_frac": round(config.dt_frac - member * ENSEMBLE_DT_STEP, 6)})

    def __call__(self, morphologies) -> Evaluation:
        bodies = _as_bodies(morphologies)
        out = Evaluation.empty(len(bodies))
        alive = np.flatnonzero(bodies.reshape(len(bodies), -1).any(axis=1))
        if len(alive) == 0:
            return out
        if self.world == "side":
            from .sim2d import simulate
        else:
            from .sim import simulate

        runs = [simulate([bodies[i] for i in alive], self.sim_config(k)) for k in range(self.ensemble)]
        reduce = REDUCTIONS[self.reduce]
        out.fitness[alive] = reduce(np.array([r.fitness for r in runs], dtype=np.float64), axis=0)
        out.distance[alive] = reduce(np.array([r.distance for r in runs], dtype=np.float64), axis=0)
        out.diverged[alive] = np.any(np.array([r.diverged for r in runs], dtype=bool), axis=0)
        return out


class StandInFitness:
    """A cheap deterministic stand-in for the simulator: a function of the morphology only.

    "Distance" rewards face-adjacent pairs of opposite-phase muscles along x (the kind of
    antagonistic pair that drives a real walker) and bone on the floor layer, and saturates
    with size; 3D subtracts the paper's voxel cost. It has no physics: it exists so that the
    GA, checkpoints and backends can be tested in milliseconds.
    """

    name = "stand-in"

    def __init__(self, dim: int):
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        self.dim = dim

    def describe(self) -> dict:
        return {"name": self.name, "dim": self.dim}

    def __call__(self, morphologies) -> Evaluation:
        b = _as_bodies(morphologies).astype(np.int64)
        n = len(b)
        if n == 0:
            return Evaluation.empty(0)
        a, c = b[..., :-1], b[..., 1:]
        pairs = (((a == MUSCLE) & (c == MUSCLE_COUNTER)) | ((a == MUSCLE_COUNTER) & (c == MUSCLE)))
        pairs = pairs.reshape(n, -1).sum(1)
        floor_bone = (b[:, 0] == BONE).reshape(n, -1).sum(1)
        voxels = (b > 0).reshape(n, -1).sum(1)
        distance = (0.3 * pairs + 0.1 * floor_bone) / (1.0 + 0.02 * voxels)
        cost = VOXEL_COST_3D * voxels if self.dim == 3 else 0.0
        fitness = np.where(voxels > 0, distance - cost, 0.0)
        return Evaluation(fitness.astype(np.float64), distance.astype(np.float64), np.zeros(n, dtype=bool))


FITNESS = {"simulator": SimulatorFitness, "stand-in": StandInFitness}


def make_fitness(name: str, dim: int, **kwargs):
    if name not in FITNESS:
        raise ValueError(f"unknown fitness {name!r}; known: {', '.join(FITNESS)}")
    return FITNESS[name](dim, **kwargs)


# --- backends ------------------------------------------------------------------------------

class LocalBackend:
    """Evaluate every body in this process."""

    name = "local"

    def __init__(self, fitness):
        self.fitness = fitness

    def evaluate(self, morphologies, fitness=None) -> Evaluation:
        """The backend's fitness of each body (or ``fitness``'s, e.g. one rescoring run)."""
        return (fitness or self.fitness)(morphologies)

    def close(self):
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RayUnavailable(ImportError):
    """Ray is not installed; the message says how to install it."""


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RayUnavailable(
            "the Ray backend needs Ray, which is not installed: pip install 'softregen[ray]'") from None
    return ray


def _evaluate_chunk(fitness, bodies):
    """Runs on a Ray worker: one chunk of bodies through the fitness function."""
    return fitness(bodies)


def balanced_chunks(bodies: np.ndarray, n_chunks: int) -> list[np.ndarray]:
    """Split body indices into ``n_chunks`` groups of similar total voxel count.

    Simulation cost grows with the voxel count, so bodies are dealt out largest first,
    round robin; each group's indices are returned in increasing order.
    """
    n = len(bodies)
    n_chunks = max(1, min(n_chunks, n))
    size = (bodies.reshape(n, -1) > 0).sum(1)
    order = np.argsort(-size, kind="stable")
    return [np.sort(order[k::n_chunks]) for k in range(n_chunks) if len(order[k::n_chunks])]


class RayBackend:
    """Evaluate bodies on Ray workers, one balanced chunk per worker.

    With ``address`` it joins an existing cluster (``ray start --head`` elsewhere, or
    ``"auto"``); without, it starts a local Ray instance with ``num_cpus`` CPUs (default: all)
    and shuts it down on ``close()``. ``workers`` caps the number of chunks per batch
    (default: the cluster's CPU count).
    """

    name = "ray"

    def __init__(self, fitness, *, address: str | None = None, num_cpus: int | None = None,
                 workers: int | None = None):
        ray = _import_ray()
        self._ray = ray
        self.fitness = fitness
        self._owns = not ray.is_initialized()
        if self._owns:
            kwargs = {"include_dashboard": False, "logging_level": "WARNING", "log_to_driver": False}
            if address:
                ray.init(address=address, **kwargs)
            else:
                ray.init(num_cpus=num_cpus, **kwargs)
        self.workers = int(workers or max(1, int(ray.cluster_resources().get("CPU", 1))))
        self._remote = ray.remote(num_cpus=1)(_evaluate_chunk)
        self._fitness_ref = ray.put(fitness)

    def evaluate(self, morphologies, fitness=None) -> Evaluation:
        """The backend's fitness of each body (or ``fitness``'s, e.g. one rescoring run)."""
        bodies = _as_bodies(morphologies)
        if len(bodies) == 0:
            return Evaluation.empty(0)
        chunks = balanced_chunks(bodies, self.workers)
        ref = self._fitness_ref if fitness is None else self._ray.put(fitness)
        refs = [self._remote.remote(ref, bodies[idx]) for idx in chunks]
        parts = self._ray.get(refs)
        out = Evaluation.empty(len(bodies))
        for idx, part in zip(chunks, parts):
            out.fitness[idx], out.distance[idx], out.diverged[idx] = part.fitness, part.distance, part.diverged
        return out

    def close(self):
        if self._owns and self._ray.is_initialized():
            self._ray.shutdown()
        self._owns = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def make_backend(name: str, fitness, *, address: str | None = None, num_cpus: int | None = None,
                 workers: int | None = None):
    """``local`` or ``ray``; ``address``/``num_cpus``/``workers`` only apply to Ray."""
    if name == "local":
        if address:
            raise ValueError("--address only applies to the ray backend")
        return LocalBackend(fitness)
    if name == "ray":
        return RayBackend(fitness, address=address, num_cpus=num_cpus, workers=workers)
    raise ValueError(f"unknown backend {name!r}; known: local, ray")
