"""How fast a GA generation of 7x7 bodies simulates in the side-view world (softregen.sim2d)
against the paper's flat sheets (softregen.sim), for the same bodies in the same command.

    python bench/side_view_speed.py [--bodies 300] [--workers N ...] [--seed 0] [--init-scale 0.1]
                                    [--floor full|early|none]

Grows ``bodies`` random 7x7 genomes (the feed-forward growth NCA, weights N(0, 1) * init
scale: 0.1 is the GA's first generation; larger scales give fuller, more varied bodies) and
simulates every body once per engine:

- side view: ``sim2d.simulate(bodies, SideConfig.side_2d(), workers=W)`` for each W of
  ``--workers`` (default: 1 and every core), 0.3 s simulated (0.05 s settle);
- floor: ``sim.simulate(bodies, SimConfig.paper_2d(settle_early=...))`` on every core, the
  paper's 1.25 s (1 s settle), with the settling shortcut evolution uses (``early``, the
  default), the whole settle as Voxelyze ran it (``full``), or not at all (``none``).

It prints, for each, the wall time, bodies per second, simulated body-seconds per wall second
(the runs differ in length) and the ratio to the floor engine's bodies per second. The load
average is printed because the machine is shared: run it with nothing else running.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--bodies", type=int, default=300)
    p.add_argument("--workers", type=int, nargs="+", default=None, help="side-view worker counts (default: 1 and all)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init-scale", type=float, default=0.1)
    p.add_argument("--floor", choices=("early", "full", "none"), default="early")
    args = p.parse_args(argv)
    if args.bodies < 1:
        p.error("--bodies must be >= 1")

    from softregen import growth, sim, sim2d

    cfg = growth.GrowthConfig.paper(2, "ff")
    bodies = growth.grow(growth.random_genomes(args.bodies, cfg, np.random.default_rng(args.seed),
                                               scale=args.init_scale), cfg).morphology
    voxels = (bodies.reshape(len(bodies), -1) > 0).sum(1)
    print(f"{len(bodies)} bodies of 7x7 (seed {args.seed}, init scale {args.init_scale}): {voxels.mean():.1f} voxels "
          f"on average, {(voxels == 0).sum()} empty, {(bodies == 2).reshape(len(bodies), -1).any(1).sum()} with bone; "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    rows = []
    side = sim2d.SideConfig.side_2d()
    for w in args.workers or sorted({1, os.cpu_count() or 1}):
        sim2d.simulate(bodies[:2 * w], sim2d.SideConfig.side_2d(sim_time=0.01), workers=w)  # start the workers
        t0 = time.perf_counter()
        res = sim2d.simulate(bodies, side, workers=w)
        rows.append((f"side view, {w} worker{'s' * (w > 1)}", time.perf_counter() - t0, side.sim_time, res))
    sim2d.shutdown()
    if args.floor != "none":
        floor = sim.SimConfig.paper_2d(settle_early=args.floor == "early")
        sim.simulate(bodies[:4], sim.SimConfig.paper_2d(sim_time=0.01, settle_time=0.005))  # compile
        t0 = time.perf_counter()
        res = sim.simulate(bodies, floor)
        rows.append((f"floor (paper 2D, settle {args.floor})", time.perf_counter() - t0, floor.sim_time, res))
    base = rows[-1][1] if args.floor != "none" else None
    print(f"{'engine':>34} {'wall s':>8} {'bodies/s':>9} {'sim s/s':>8} {'x floor':>8} {'mean dist':>9} {'diverged':>8}")
    for name, wall, length, res in rows:
        ratio = f"{base / wall:8.2f}" if base else f"{'-':>8}"
        print(f"{name:>34} {wall:8.2f} {len(bodies) / wall:9.2f} {len(bodies) * length / wall:8.2f} {ratio} "
              f"{res.distance.mean():9.3f} {int(res.diverged.sum()):8d}")


if __name__ == "__main__":
    main()
