"""The Ray backend gives exactly the local backend's results (a local Ray instance, 2 CPUs)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from softregen import backends, evolve, growth
from softregen.evolve import EvolutionConfig

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'softregen[ray]'); "
                                        "the Ray backend is optional")


@pytest.fixture(scope="module")
def ray_backend():
    if ray.is_initialized():
        ray.shutdown()
    backend = backends.RayBackend(backends.StandInFitness(3), num_cpus=2)
    yield backend
    backend.close()


def test_ray_backend_equals_local_backend(ray_backend):
    config = growth.GrowthConfig.paper_3d()
    bodies = growth.grow(growth.random_genomes(37, config, np.random.default_rng(0), scale=0.5), config).morphology
    local = backends.LocalBackend(backends.StandInFitness(3)).evaluate(bodies)
    remote = ray_backend.evaluate(bodies)
    assert ray_backend.workers == 2
    for k in ("fitness", "distance", "diverged"):
        np.testing.assert_array_equal(getattr(remote, k), getattr(local, k))


def test_evolution_on_ray_equals_local(ray_backend, tmp_path):
    config = EvolutionConfig.paper(3, "ff", population=10, generations=3, fitness="stand-in")
    a = evolve.run(config, 5, tmp_path / "local", progress=False)
    b = evolve.run(config, 5, tmp_path / "ray", progress=False, backend=ray_backend)
    cols = [c for c in pd.read_csv(a / "generations.csv").columns if c not in evolve.TIMING_COLUMNS]
    pd.testing.assert_frame_equal(pd.read_csv(a / "generations.csv")[cols], pd.read_csv(b / "generations.csv")[cols])
    with np.load(a / "final_population.npz") as x, np.load(b / "final_population.npz") as y:
        for k in x.files:
            np.testing.assert_array_equal(x[k], y[k])


def test_balanced_chunks_cover_every_body_once():
    bodies = np.zeros((11, 1, 2, 2), np.uint8)
    for i in range(11):
        bodies[i].flat[: i % 5] = 1
    chunks = backends.balanced_chunks(bodies, 3)
    assert len(chunks) == 3
    assert sorted(np.concatenate(chunks).tolist()) == list(range(11))
    sizes = [int((bodies[c] > 0).sum()) for c in chunks]
    assert max(sizes) - min(sizes) <= 4


@pytest.mark.slow
def test_simulator_fitness_on_ray_workers_equals_local():
    try:
        import softregen.sim  # noqa: F401
    except ImportError as e:
        pytest.skip(f"softregen.sim is not importable: {e}")
    config = growth.GrowthConfig.paper_2d()
    bodies = growth.grow(growth.random_genomes(6, config, np.random.default_rng(2)), config).morphology
    fitness = backends.SimulatorFitness(2, {"sim_time": 0.02, "settle_time": 0.01})
    local = backends.LocalBackend(fitness).evaluate(bodies)
    if ray.is_initialized():
        ray.shutdown()
    with backends.RayBackend(fitness, num_cpus=2) as remote:
        got = remote.evaluate(bodies)
    for k in ("fitness", "distance", "diverged"):
        np.testing.assert_array_equal(getattr(got, k), getattr(local, k))
