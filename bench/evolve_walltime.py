"""Wall time of a paper-scale evolution run, measured on a prefix and extrapolated.

    python bench/evolve_walltime.py [--dims 2 3] [--network ff] [--generations 1]

Runs the first ``generations`` generations of the paper presets (2D: population 300 of a
500-generation run; 3D: population 100 of 300) with the real simulator, then extrapolates the
mean time per generation to the whole run. The extrapolation assumes later generations cost
what the first ones did; in practice they cost less (elites are not re-simulated, identical
bodies are simulated once, and in 3D the voxel cost shrinks the bodies), so the figure is an
upper estimate. Targets in the issue: 2D <= 1 h, 3D <= 2 h on the 2-core machine. The load
average is printed: timings on a shared machine are pessimistic.
"""

from __future__ import annotations

import argparse
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pandas as pd

from softregen import evolve


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--dims", type=int, nargs="+", default=[2, 3], choices=(2, 3))
    p.add_argument("--network", choices=("ff", "lstm"), default="ff")
    p.add_argument("--generations", type=int, default=1, help="generations measured (the prefix)")
    p.add_argument("--workdir", default="build/bench_evolve")
    p.add_argument("--full-settle", action="store_true", help="no settle_early shortcut")
    args = p.parse_args(argv)

    from softregen.sim import SimConfig, simulate

    t0 = time.perf_counter()
    simulate([np.ones((1, 2, 2), np.uint8)], SimConfig.paper_2d(sim_time=0.002, settle_time=0.001))
    print(f"taichi start-up and compile: {time.perf_counter() - t0:.1f} s (not counted)")
    for dim in args.dims:
        paper = evolve.EvolutionConfig.paper(dim, args.network)
        config = paper.replace(generations=args.generations, settle_early=not args.full_settle)
        out = Path(args.workdir) / f"{dim}d_{args.network}"
        shutil.rmtree(out, ignore_errors=True)
        load0 = os.getloadavg()[0]
        c0 = time.process_time()
        evolve.run(config, 0, out, progress=False)
        cpu_per_gen = (time.process_time() - c0) / args.generations
        t = pd.read_csv(out / "generations.csv")
        per_gen = float(t["wall_s"].mean())
        total_h = per_gen * paper.generations / 3600
        median_h = float(t["wall_s"].median()) * paper.generations / 3600
        print(f"{dim}D {args.network}: population {paper.population}, {len(t)} generation(s) measured, "
              f"{per_gen:.1f} s per generation (grow {t['grow_s'].mean():.2f} s, simulate "
              f"{t['eval_s'].mean():.1f} s for {t['simulated'].mean():.0f} bodies of "
              f"{t['mean_voxels'].mean():.0f} voxels on average)")
        print(f"    extrapolated to {paper.generations} generations: {total_h:.1f} h from the mean, "
              f"{median_h:.1f} h from the median generation "
              f"(load average {load0:.1f} -> {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs)")
        print("    (a generation that meets a new engine capacity compiles the kernels first: about 2 s "
              "from taichi's offline cache, 20-60 s cold; a whole run meets a handful, so the median "
              "is the better guide for a long run)")
        print(f"    CPU time {cpu_per_gen:.1f} s per generation (all threads), i.e. "
              f"{cpu_per_gen * paper.generations / 3600:.1f} CPU-hours for the run: on an idle machine "
              f"the wall time lies between that and half of it (one or both cores busy)")


if __name__ == "__main__":
    main()
