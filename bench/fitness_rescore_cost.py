"""What the rescored fitness costs against the paper's single run, on the paper's 3D setting.

    python bench/fitness_rescore_cost.py [--run data/evolution/3d_ff_p100_g300_s0] [--generations 3]
                                         [--fraction 0.2] [--ensemble 3]

``softregen evolve --fitness-rescore 0.2`` simulates every body once and re-simulates the
top 20 % at two more time-step fractions (softregen.evolve.rescore_top); the issue's estimate
is 1.4x the simulation. This bench runs ``generations`` generations of the paper's 3D GA
(population 100, top 20 % parents and elites, sigma 0.1) both ways from the same late
population, and prints per generation the bodies simulated, the bodies rescored and the
simulation seconds, then the ratio of the totals (seconds, and bodies simulated, which does
not depend on the machine's load).

The late population: the distinct best genomes of the run's last generations (up to 20) as
generation 0's first individuals, the rest their mutants (sigma 0.1, seeded), as a converged
run's population looks. Generation 0 simulates everyone; later generations reuse the elites'
fitness, as runs do. The machine is shared: pause background jobs while timing.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from softregen import evolve, ga, growth


def late_population(run_path, population: int, sigma: float, seed: int) -> np.ndarray:
    run = evolve.load_run(run_path)
    ids = list(dict.fromkeys(int(i) for i in run.best["genome_id"][::-1]))[:population // 5]
    parents = run.best["genomes"][ids]
    rng = np.random.default_rng(seed)
    kids = parents[rng.integers(0, len(parents), population - len(parents))]
    kids = kids + sigma * rng.standard_normal(kids.shape).astype(np.float32)
    return np.concatenate([parents, kids]).astype(np.float32)


COMPILE_S = [0.0]  # kernel compilation inside the simulator calls, not counted


def _count_compiles():
    import softregen.sim as sim

    inner = sim.simulate

    def simulate(*a, **kw):
        res = inner(*a, **kw)
        COMPILE_S[0] += res.compile_s
        return res
    sim.simulate = simulate


def run_path(config: evolve.EvolutionConfig, pop: np.ndarray, generations: int, seed: int):
    """The generation loop of evolve.run, timed; yields one row per generation."""
    from softregen.backends import LocalBackend

    gcfg, params = config.growth_config(), config.ga_params()
    n = len(pop)
    state = ga.GAState(0, pop, np.full(n, np.nan), np.full(n, -1), np.zeros(n, bool), seed)
    backend = LocalBackend(config.make_fitness())
    known_d = known_s = known_r = None
    for g in range(generations):
        bodies = growth.grow(state.population, gcfg, threads=1).morphology
        t0, c0 = time.perf_counter(), COMPILE_S[0]
        ev, n_eval, _ = evolve.evaluate_population(bodies, state.fitness, backend, config.empty_fitness,
                                                   known_distance=known_d)
        n_res = 0
        if config.fitness_rescore:
            single = ev.fitness.copy()
            verified = np.zeros(n, bool)
            if known_s is not None:
                elite = ~np.isnan(state.fitness)
                single[elite], verified[elite] = known_s[elite], known_r[elite]
            ev, verified, n_res, _ = evolve.rescore_top(bodies, ev, single, verified, config.rescore_count(),
                                                        config.rescore_fitnesses(), backend, config.fitness_reduce)
        sim_s = time.perf_counter() - t0 - (COMPILE_S[0] - c0)
        b = int(ga.ranking(ev.fitness)[0])
        yield {"generation": g, "simulated": n_eval, "rescored": n_res, "sim_s": sim_s,
               "compile_s": COMPILE_S[0] - c0, "best": float(ev.fitness[b]), "voxels": int((bodies[b] > 0).sum())}
        state = ga.tell(state, params, ev.fitness)
        carried = state.parents[state.elite]
        known_d = np.full(n, np.nan)
        known_d[state.elite] = ev.distance[carried]
        if config.fitness_rescore:
            known_s, known_r = np.full(n, np.nan), np.zeros(n, bool)
            known_s[state.elite], known_r[state.elite] = single[carried], verified[carried]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default="data/evolution/3d_ff_p100_g300_s0", help="3D run whose late bests seed the population")
    p.add_argument("--generations", type=int, default=3)
    p.add_argument("--fraction", type=float, default=0.2)
    p.add_argument("--ensemble", type=int, default=3)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    from softregen.sim import SimConfig, simulate

    simulate([np.ones((1, 2, 2), np.uint8)], SimConfig.paper_3d(sim_time=0.002, settle_time=0.001))  # start-up
    _count_compiles()
    single = evolve.EvolutionConfig.paper(3, "ff")
    rescored = single.replace(fitness_rescore=args.fraction, fitness_ensemble=args.ensemble)
    pop = late_population(args.run, single.population, single.sigma, args.seed)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; population {len(pop)} from the late "
          f"bests of {args.run}; rescore top {rescored.rescore_count()} by {args.ensemble} runs")
    paths = {"single run": single, f"rescore {args.fraction}": rescored}
    loops = {name: run_path(cfg, pop, args.generations, args.seed) for name, cfg in paths.items()}
    out = {name: [] for name in paths}
    for _ in range(args.generations):  # the two paths alternate, so that load changes hit both alike
        for name, loop in loops.items():
            r = next(loop)
            out[name].append(r)
            print(f"{name:>14} gen {r['generation']}: simulated {r['simulated']:3d}, rescored {r['rescored']:3d}, "
                  f"{r['sim_s']:6.1f} s (+{r['compile_s']:.1f} s compiling); best {r['best']:.2f} "
                  f"({r['voxels']} voxels)", flush=True)
    (a, ra), (b, rb) = out.items()
    sa, sb = sum(r["sim_s"] for r in ra), sum(r["sim_s"] for r in rb)
    na = sum(r["simulated"] for r in ra)
    nb = sum(r["simulated"] + (args.ensemble - 1) * r["rescored"] for r in rb)
    print(f"simulation seconds: {a} {sa:.1f}, {b} {sb:.1f}, ratio {sb / sa:.2f}")
    print(f"body simulations:   {a} {na}, {b} {nb}, ratio {nb / na:.2f}")
    print(f"load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
