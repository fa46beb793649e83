"""Trials per second of the damage sweeps' batched regrowth, against one trial at a time.

For one target, both methods (the differentiable NCA: 200 regrowth steps; the evolved
regeneration NCA: 10 steps) regrow ``--trials`` bodies damaged by ``chunk:0.5`` in one batch
(``damage_sweep.regrow_trials``, as the sweeps do), and the same number one call each. Prints
trials per second of each and the ratio; both are timed in this command on this machine, so
compare ratios, and read the absolute figures beside the load the machine had.

    python bench/damage_sweep_speed.py [--target biped] [--trials 20] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from softregen import damage, damage_sweep, evolve, regen_evolve  # noqa: E402
from softregen.nca import load_model  # noqa: E402


def methods(target: str):
    model, payload = load_model(ROOT / "data" / "regen" / target / "model.pt")
    res = regen_evolve.load_result(ROOT / "data" / "regen_evolved" / f"{target}_ff")
    g, gcfg, _ = evolve.load_genome(ROOT / "data" / "morphologies" / f"{target}_genome.npz")
    cfg = regen_evolve.RegenEvolutionConfig.from_dict(res["config"]["config"])
    return [damage_sweep.Differentiable(model, payload),
            damage_sweep.Evolved(res["genome"], cfg, res["target"], grown_by=(g, gcfg))]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", default="biped")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many timings")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    dmg = damage.parse("chunk:0.5")
    print(f"{args.target}, {args.trials} trials of {dmg}, one thread; load average {os.getloadavg()[0]:.1f}")
    for m in methods(args.target):
        intact = m.intact(args.trials, 0)
        batched, single = [], []
        for _ in range(args.repeats):
            t = time.perf_counter()
            damage_sweep.regrow_trials(m, dmg, args.trials, seed=1, intact=intact)
            batched.append(time.perf_counter() - t)
            t = time.perf_counter()
            for i in range(args.trials):
                one = tuple(a[i:i + 1] for a in intact) if isinstance(intact, tuple) else intact[i:i + 1]
                damage_sweep.regrow_trials(m, dmg, 1, seed=1 + i, intact=one)
            single.append(time.perf_counter() - t)
        b, s = min(batched), min(single)
        print(f"{m.name:>14} ({m.steps()} steps): batched {args.trials / b:8.1f} trials/s ({b:.2f} s), "
              f"one at a time {args.trials / s:8.1f} trials/s ({s:.2f} s): x{s / b:.1f}")


if __name__ == "__main__":
    main()
