"""Seconds per regen-evolve generation (paper section 4.1, Table 1): the first code against today's.

    python bench/regen_evolve_speed.py [--target data/morphologies/walker.vxa] [--network ff lstm]
                                       [--population 1000] [--repeats 3]

A generation of ``softregen.regen_evolve`` regrows the population from the damaged target
(10 steps), counts matched cells and breeds the next generation; every ``checkpoint_every``
generations it also writes a checkpoint. Two paths, timed from the same GA state (generation
1, whose 200 elites carry their fitness):

* ``old``: every individual regrown, 64 individuals per batch of tensor ops, and the whole
  population checkpointed, compressed (the first code);
* ``new``: elites keep their known fitness (``regen_evolve.evaluate``), a 3D LSTM grows 8
  individuals per batch (``growth.default_chunk``), and the checkpoint is the fitness history
  (``ga.replay`` rebuilds the population from it on resume: the last line times that, per
  replayed generation, once per resumed session).

Both give bit-identical runs (tests/test_regen_evolve.py, tests/test_growth.py). For scale, the same command also
times growing 1000 genomes from the seed, as bench/growth_speed.py does (one thread, the
GA's initial weights). Prints the median of ``repeats`` of wall and CPU seconds; one torch
thread throughout, as runs use. The machine is shared: time it with background jobs paused,
and compare only numbers printed by one command.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from softregen import ga, growth, morphology, regen_evolve


def _timed(fn):
    t0, c0 = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t0, time.process_time() - c0


def _checkpoint_bytes(state: ga.GAState, path: str, generations: int = 500) -> int:
    """``old``: the whole population, compressed; ``new``: the fitness history of a run
    ``generations`` generations in (what regen_evolve checkpoints now; ga.replay rebuilds
    the population from it)."""
    if path == "old":
        return len(regen_evolve._npz(compress=True, population=state.population, fitness=state.fitness,
                                     parents=state.parents, elite=state.elite))
    history = np.tile(np.nan_to_num(state.fitness, nan=300.0), (generations, 1))
    return len(regen_evolve._npz(fitness_history=history))


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--target", default="data/morphologies/walker.vxa", help="7x7x7 body (.vxa/.npy/FILE.json#ID)")
    p.add_argument("--network", nargs="+", default=["ff", "lstm"], choices=growth.NETWORKS)
    p.add_argument("--population", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    body = morphology.largest_component(morphology.load(args.target))
    task = regen_evolve.start_from_body(body, "left")
    print(f"torch {torch.__version__}, 1 thread, load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; "
          f"target {args.target} ({morphology.num_voxels(body)} voxels), left cut, population {args.population}")
    print(f"{'network':>7} {'what':>26} {'wall s':>8} {'cpu s':>8}   (median of {args.repeats})")
    for network in args.network:
        cfg = regen_evolve.RegenEvolutionConfig.paper(network, population=args.population,
                                                      truncation=args.population // 5, elitism=args.population // 5)
        params, gcfg = cfg.ga_params(), cfg.growth_config()
        state = ga.init(params, gcfg.num_params, 0)
        state = ga.tell(state, params, regen_evolve.evaluate(state.population, cfg, task))  # generation 1
        lstm_chunk = growth.CHUNK_LSTM_3D
        seeds = growth.random_genomes(args.population, growth.GrowthConfig.paper(3, network), np.random.default_rng(0))
        regen_evolve.regrow(state.population[:64], cfg, task)  # warm-up
        res = {k: [] for k in ("old", "new", "grow")}
        for _ in range(args.repeats):  # interleaved, so that load changes hit every path alike
            for path in ("old", "new"):
                known = None if path == "old" else state.fitness

                def generation(known=known):
                    fit = regen_evolve.evaluate(state.population, cfg, task, known)
                    ga.tell(state, params, fit)
                    return fit
                growth.CHUNK_LSTM_3D = growth.CHUNK if path == "old" else lstm_chunk
                try:
                    fit, wall, cpu = _timed(generation)
                finally:
                    growth.CHUNK_LSTM_3D = lstm_chunk
                # One checkpoint every checkpoint_every generations, charged to each in equal parts.
                _, ck_wall, ck_cpu = _timed(lambda: _checkpoint_bytes(state, path))
                n = cfg.checkpoint_every
                res[path].append((wall + ck_wall / n, cpu + ck_cpu / n, fit))
            _, wall, cpu = _timed(lambda: growth.grow(seeds, growth.GrowthConfig.paper(3, network), threads=1))
            res["grow"].append((wall, cpu, None))
        assert all(np.array_equal(a[2], b[2]) for a, b in zip(res["old"], res["new"])), "paths disagree"
        med = {k: (statistics.median(r[0] for r in v), statistics.median(r[1] for r in v)) for k, v in res.items()}
        labels = {"old": "generation, old path", "new": "generation, new path",
                  "grow": f"grow {args.population} from the seed"}
        for k, label in labels.items():
            print(f"{network:>7} {label:>26} {med[k][0]:8.3f} {med[k][1]:8.3f}")
        print(f"{network:>7} {'old / new':>26} {med['old'][0] / med['new'][0]:8.2f} {med['old'][1] / med['new'][1]:8.2f}")
        print(f"{network:>7} {'new / grow':>26} {med['new'][0] / med['grow'][0]:8.2f} {med['new'][1] / med['grow'][1]:8.2f}")
        history = np.tile(np.nan_to_num(state.fitness, nan=300.0), (20, 1))
        _, wall, cpu = _timed(lambda: ga.replay(params, gcfg.num_params, 0, history))
        print(f"{network:>7} {'replay, per generation':>26} {wall / len(history):8.3f} {cpu / len(history):8.3f}")


if __name__ == "__main__":
    main()
