"""How fast the batched growth NCA develops a population (paper section 3).

    python bench/growth_speed.py [--population 1000] [--repeats 5] [--threads N]

Grows ``population`` random genomes (weights N(0, 1) * 0.1, the GA's initial population) for
10 steps, for each dimension and network, and prints the best and median wall time of
``repeats`` calls, and the CPU time of the fastest (all threads together; on an idle
machine with one thread, wall time equals it). The issue's target: 1000 3D genomes in under 1 s on the 2-core machine.
The load average is printed because the machine is shared: timings under load are
pessimistic.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from softregen import growth


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--population", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'grid':>9} {'network':>7} {'params':>7} {'population':>10} {'best s':>8} {'median s':>8} {'cpu s':>7}  per genome")
    for dim in (3, 2):
        for network in ("ff", "lstm"):
            config = growth.GrowthConfig.paper(dim, network)
            genomes = growth.random_genomes(args.population, config, np.random.default_rng(0))
            growth.grow(genomes[:64], config)  # warm-up
            times, cpu = [], []
            for _ in range(args.repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                growth.grow(genomes, config)
                times.append(time.perf_counter() - t0)
                cpu.append(time.process_time() - c0)
            best = min(times)
            grid = "x".join([str(config.grid)] * dim)
            print(f"{grid:>9} {network:>7} {config.num_params:>7} {args.population:>10} {best:8.3f} "
                  f"{statistics.median(times):8.3f} {min(cpu):7.3f}  {1e3 * best / args.population:.2f} ms")


if __name__ == "__main__":
    main()
