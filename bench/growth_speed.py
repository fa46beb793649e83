"""How fast the batched growth NCA develops a population (paper section 3).

    python bench/growth_speed.py [--population 1000] [--repeats 5] [--threads N]
                                 [--chunk 64 8 ...] [--regrow data/morphologies/walker.vxa]

Grows ``population`` random genomes (weights N(0, 1) * 0.1, the GA's initial population) for
10 steps, for each dimension and network, and prints the best and median wall time of
``repeats`` calls, and the CPU time of the fastest (all threads together; on an idle
machine with one thread, wall time equals it). The issue's target: 1000 3D genomes in under 1 s on the 2-core machine.
The load average is printed because the machine is shared: timings under load are
pessimistic.

``--chunk`` times each given number of individuals per batch of tensor ops (default: the
package's choice, ``growth.default_chunk``), the chunk sizes taking turns in every repeat so
that a change of load hits them alike; ``--regrow TARGET`` adds 3D rows growing from TARGET
with its left side cut, as regen-evolve does (paper section 4.1).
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
    p.add_argument("--chunk", type=int, nargs="+", default=None, help="individuals per batch (default: the package's)")
    p.add_argument("--regrow", default=None, help="also regrow this 7x7x7 body after a left cut")
    args = p.parse_args(argv)
    if args.chunk and min(args.chunk) < 1:
        p.error("--chunk sizes must be >= 1")
    cases = [(dim, network, None) for dim in (3, 2) for network in ("ff", "lstm")]
    if args.regrow:
        from softregen import morphology, regen_evolve
        task = regen_evolve.start_from_body(morphology.largest_component(morphology.load(args.regrow)), "left")
        cases += [(3, network, (task.start_types, task.start_alpha)) for network in ("ff", "lstm")]
    if args.threads:
        torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(f"{'grid':>9} {'start':>7} {'network':>7} {'params':>7} {'population':>10} {'chunk':>5} {'best s':>8} "
          f"{'median s':>8} {'cpu s':>7}  per genome")
    for dim, network, start in cases:
        config = growth.GrowthConfig.paper(dim, network)
        chunks = args.chunk or [growth.default_chunk(config)]
        genomes = growth.random_genomes(args.population, config, np.random.default_rng(0))
        growth.grow(genomes[:64], config, start=start)  # warm-up
        times, cpu = {c: [] for c in chunks}, {c: [] for c in chunks}
        for _ in range(args.repeats):
            for c in chunks:
                t0, c0 = time.perf_counter(), time.process_time()
                growth.grow(genomes, config, chunk=c, start=start)
                times[c].append(time.perf_counter() - t0)
                cpu[c].append(time.process_time() - c0)
        grid = "x".join([str(config.grid)] * dim)
        for c in chunks:
            best = min(times[c])
            print(f"{grid:>9} {'seed' if start is None else 'damaged':>7} {network:>7} {config.num_params:>7} "
                  f"{args.population:>10} {c:>5} {best:8.3f} {statistics.median(times[c]):8.3f} {min(cpu[c]):7.3f}  "
                  f"{1e3 * best / args.population:.2f} ms")


if __name__ == "__main__":
    main()
