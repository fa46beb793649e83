"""Bodies per second for three ways of giving a campaign of evolution runs both cores (issue 25).

A generation's cost is the simulation of its population, so each way is timed on the same
populations: the first generation of two seeds (random genomes at the paper's preset, grown by
their growth NCA; their bodies are the large ones that make the early generations the costly
part of a 3D run):

* ``a``, two runs side by side: two processes at once, one thread each, each simulating its
  own population (bodies per second = both populations / the slower process's wall time);
* ``b``, lockstep: one process with two threads simulating both populations as one batch (one
  ``simulate`` call, one compile; what several runs stepped together would do per generation);
* ``c``, one run on both cores: one process with two threads simulating the populations one
  after the other (both populations / the sum of the two wall times).

Each process first simulates its batch for a few steps so that compiling and allocating the
engine is not timed (a run pays that once per engine size). ``--sim-time`` shortens the
simulated time (default 0.15 s of the paper's 0.55 s in 3D: the cost per step is what
differs between the ways); the bodies per second are then scaled to the full run's time.
Run it with nothing else on the machine (pause the campaign: ``kill -STOP``).

    python bench/campaign_cores.py --dim 3 [--precision f64] [--seeds 10 11] [--repeats 2] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def population(dim: int, network: str, seed: int):
    """The first generation's bodies of a paper-preset run with this seed."""
    from softregen import evolve, ga, growth

    cfg = evolve.EvolutionConfig.paper(dim, network)
    gcfg = cfg.growth_config()
    state = ga.init(cfg.ga_params(), gcfg.num_params, seed)
    return growth.grow(ga.ask(state), gcfg, threads=1).morphology


def sim_config(dim: int, precision: str, sim_time: float | None):
    from softregen.sim import SimConfig

    base = SimConfig.paper_3d if dim == 3 else SimConfig.paper_2d
    full = base()
    over = {"settle_early": True, "precision": precision}
    if sim_time is not None:
        over["sim_time"] = full.settle_time + sim_time
    return base(**over), full.sim_time - full.settle_time


def worker(args) -> None:
    """One timed process: warm up on the batch, wait for the go file, time the simulations."""
    import numpy as np

    from softregen.sim import simulate

    pops = [population(args.dim, args.network, s) for s in args.seeds]
    pops = [p[p.reshape(len(p), -1).any(axis=1)] for p in pops]  # empty bodies are not simulated
    batches = [np.concatenate(pops)] if args.together else pops
    cfg, _ = sim_config(args.dim, args.precision, args.sim_time)
    warm = replace(cfg, sim_time=cfg.settle_time + 0.001)
    for b in batches:
        simulate(list(b), warm)
    Path(args.ready).touch()
    while not Path(args.go).exists():
        time.sleep(0.01)
    walls = []
    for b in batches:
        t0 = time.perf_counter()
        simulate(list(b), cfg)
        walls.append(time.perf_counter() - t0)
    voxels = int(sum((b > 0).sum() for b in batches))
    print(json.dumps({"bodies": int(sum(len(b) for b in batches)), "voxels": voxels, "walls": walls}))


def launch(args, seeds, threads: int, together: bool, tmp: Path, tag: str):
    env = {**os.environ, "SOFTREGEN_THREADS": str(threads), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, __file__, "--worker", "--dim", str(args.dim), "--network", args.network,
           "--precision", args.precision, "--ready", str(tmp / f"{tag}.ready"), "--go", str(tmp / "go"),
           "--seeds", *map(str, seeds)]
    if args.sim_time is not None:
        cmd += ["--sim-time", str(args.sim_time)]
    if together:
        cmd.append("--together")
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, text=True), tmp / f"{tag}.ready"


def timed_way(args, way: str) -> dict:
    """Run one way once; returns bodies, wall time and bodies per second (at the full sim time)."""
    with tempfile.TemporaryDirectory() as t:
        tmp = Path(t)
        if way == "a":
            procs = [launch(args, [s], 1, False, tmp, f"p{i}") for i, s in enumerate(args.seeds)]
        else:
            procs = [launch(args, args.seeds, 2, way == "b", tmp, "p0")]
        while not all(r.exists() for _, r in procs):
            if any(p.poll() not in (None, 0) for p, _ in procs):
                raise SystemExit(f"way {way}: a worker failed")
            time.sleep(0.05)
        (tmp / "go").touch()
        outs = []
        for p, _ in procs:
            stdout, _ = p.communicate()
            if p.returncode:
                raise SystemExit(f"way {way}: a worker exited with {p.returncode}")
            outs.append(json.loads(stdout.strip().splitlines()[-1]))
    bodies = sum(o["bodies"] for o in outs)
    wall = max(sum(o["walls"]) for o in outs)  # side by side: the slower; one process: its sum
    _, full = sim_config(args.dim, args.precision, args.sim_time)
    timed_time = args.sim_time if args.sim_time is not None else full
    return {"way": way, "bodies": bodies, "voxels": sum(o["voxels"] for o in outs), "wall_s": round(wall, 3),
            "bodies_per_s": bodies / wall * timed_time / full}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dim", type=int, choices=(2, 3), default=3)
    ap.add_argument("--network", choices=("ff", "lstm"), default="ff")
    ap.add_argument("--precision", choices=("f64", "f32"), default="f64")
    ap.add_argument("--seeds", type=int, nargs="+", default=[10, 11])
    ap.add_argument("--sim-time", type=float, default=None,
                    help="simulated seconds after settling (default: 0.15 in 3D, the paper's 0.25 in 2D)")
    ap.add_argument("--repeats", type=int, default=2, help="rounds of the three ways, interleaved")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--together", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--ready", help=argparse.SUPPRESS)
    ap.add_argument("--go", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")
    if args.sim_time is not None and args.sim_time <= 0:
        ap.error(f"--sim-time must be > 0 s, got {args.sim_time}")
    if args.worker:
        args.seeds = [int(s) for s in args.seeds]
        return worker(args)
    if args.sim_time is None and args.dim == 3:
        args.sim_time = 0.15
    import pandas as pd

    rows = [dict(timed_way(args, w), round=r) for r in range(args.repeats) for w in "abc"]
    df = pd.DataFrame(rows)
    best = df.groupby("way")["bodies_per_s"].median()
    summary = pd.DataFrame({"way": best.index, "bodies_per_s": best.values,
                            "ratio_to_a": best.values / best["a"]})
    if args.json:
        print(json.dumps({"rounds": rows, "median": summary.to_dict("records")}))
        return
    print(df.to_string(index=False))
    print(f"\n{args.dim}D {args.network} {args.precision}, seeds {args.seeds}, median of {args.repeats} rounds "
          "(bodies per second at the full simulated time):")
    print(summary.to_string(index=False, float_format=lambda v: f"{v:.3g}"))


if __name__ == "__main__":
    main()
