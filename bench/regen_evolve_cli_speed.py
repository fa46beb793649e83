"""Seconds per regen-evolve generation through the command line: today's code against a commit's.

    python bench/regen_evolve_cli_speed.py [--rev 7eb1c3d] [--target data/morphologies/multiped.vxa]
                                           [--network ff lstm] [--population 1000] [--generations 3]
                                           [--repeats 1]

Runs ``softregen regen-evolve TARGET --population 1000 --damage left --seed 0`` (Table 1's
command, paper section 4.1) for 1 and for ``generations`` generations with each code version,
one torch thread, and prints (t_G - t_1) / (G - 1): a generation's cost, start-up and the first
generation (which regrows everyone) left out. ``REV``'s tree is checked out in a temporary git
worktree and imported from there; both versions run the same command in turns, and their
generation tables must agree, so that the two are the same run. The default ``REV`` is the
last commit before regen-evolve's speed work (elites keep their fitness, 8 LSTM individuals
per batch, fitness-history checkpoints). A checkpoint is written every 20 generations, so
short runs leave its cost out. Time it with background jobs paused; the machine's speed
varies between sessions, so compare only numbers printed by one command.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# Run the CLI of the tree at ``sys.argv[1]``, checking that its package is the one imported.
RUNNER = ("import sys; tree = sys.argv.pop(1); sys.path.insert(0, tree); import softregen; "
          "assert softregen.__file__.startswith(tree), softregen.__file__; "
          "from softregen import cli; sys.exit(cli.main(sys.argv[1:]))")


def _run(tree: Path, target: Path, network: str, population: int, generations: int, out: Path) -> float:
    env = dict(os.environ, SOFTREGEN_THREADS="1", OMP_NUM_THREADS="1", MKL_NUM_THREADS="1")
    cmd = [sys.executable, "-c", RUNNER, str(tree), "regen-evolve", str(target), "--network", network,
           "--population", str(population), "--generations", str(generations), "--damage", "left", "--seed", "0",
           "--quiet", "--out", str(out)]
    t0 = time.perf_counter()
    done = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        sys.exit(f"{tree}: regen-evolve failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}")
    return wall


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default="7eb1c3d", help="commit to compare with (default: the first regen-evolve code)")
    p.add_argument("--target", default="data/morphologies/multiped.vxa", help="7x7x7 body (.vxa)")
    p.add_argument("--network", nargs="+", default=["ff", "lstm"], choices=("ff", "lstm"))
    p.add_argument("--population", type=int, default=1000, help="default 1000 (the paper's)")
    p.add_argument("--generations", type=int, default=3, help="the longer run's generations (>= 2)")
    p.add_argument("--repeats", type=int, default=1)
    args = p.parse_args(argv)
    if args.generations < 2 or args.repeats < 1:
        p.error("--generations must be >= 2 and --repeats >= 1")
    target = (ROOT / args.target).resolve()
    if not target.exists():
        p.error(f"no target {target}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old = tmp / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(old), args.rev], check=True)
        try:
            trees = {args.rev: old, "today": ROOT}
            print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; target {args.target}, "
                  f"population {args.population}, left cut, 1 torch thread; median of {args.repeats}")
            for network in args.network:
                per = {k: [] for k in trees}
                tables = {}
                for r in range(args.repeats):
                    order = list(trees) if r % 2 == 0 else list(trees)[::-1]
                    for name in order:
                        runs = {g: tmp / f"{name}_{network}_{g}_{r}" for g in (1, args.generations)}
                        t1 = _run(trees[name], target, network, args.population, 1, runs[1])
                        tg = _run(trees[name], target, network, args.population, args.generations,
                                  runs[args.generations])
                        per[name].append((tg - t1) / (args.generations - 1))
                        tables[name] = (runs[args.generations] / "generations.csv").read_text()
                if tables[args.rev] != tables["today"]:
                    sys.exit(f"{network}: {args.rev} and today's runs differ: not the same run")
                med = {k: statistics.median(v) for k, v in per.items()}
                print(f"  {network:>4}: {args.rev} {med[args.rev]:.2f} s per generation;  today {med['today']:.2f} s;  "
                      f"ratio {med[args.rev] / med['today']:.2f}x  (the same run: generation tables agree)")
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)], check=False)


if __name__ == "__main__":
    main()
