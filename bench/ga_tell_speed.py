"""Seconds per ``ga.tell`` (select, mutate, breed) at regen-evolve's scale: today's code against a commit's.

    python bench/ga_tell_speed.py [--rev 4735549] [--network lstm] [--generations 6] [--repeats 3]

A regen-evolve generation tells the GA once, and a resumed run replays every generation so far
through ``tell`` (``ga.replay``: its checkpoint holds the fitness history, not the population):
the population is 1000 genomes of 27,238 float32 weights for the 3D LSTM growth NCA (109 MB),
8070 for the feed-forward one. ``REV``'s ``softregen/ga.py`` is read with ``git show`` and
loaded as its own module; both versions tell the same random fitness history (with a few NaN)
from the same seed, in turns (each round's first alternating), and every state must agree bit for bit. Prints the median of
``repeats`` rounds. Time it with background jobs paused.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen import ga, growth  # noqa: E402
from softregen.regen_evolve import RegenEvolutionConfig  # noqa: E402


def _module_at(rev: str, folder: Path):
    src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:softregen/ga.py"], check=True,
                         capture_output=True, text=True).stdout
    path = folder / "ga_at_rev.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("ga_at_rev", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["ga_at_rev"] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def _tell_all(module, cfg, num_params: int, history) -> tuple[float, list]:
    params = module.GAParams(population=cfg.population, truncation=cfg.truncation, elitism=cfg.elitism,
                             sigma=cfg.sigma)
    state, states, spent = module.init(params, num_params, 0), [], 0.0
    for fitness in history:
        t0 = time.perf_counter()
        state = module.tell(state, params, fitness)
        spent += time.perf_counter() - t0
        states.append((state.population, state.fitness, state.parents, state.elite))
    return spent / len(history), states


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rev", default="4735549", help="commit to compare with (default: the last before in-place tell)")
    p.add_argument("--network", default="lstm", choices=growth.NETWORKS)
    p.add_argument("--generations", type=int, default=6)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args(argv)
    if args.generations < 1 or args.repeats < 1:
        p.error("--generations and --repeats must be >= 1")
    cfg = RegenEvolutionConfig.paper(args.network)
    num_params = growth.GrowthConfig.paper_3d(args.network).num_params
    history = np.random.default_rng(0).normal(size=(args.generations, cfg.population))
    history[1, :25] = np.nan
    with tempfile.TemporaryDirectory() as tmp:
        versions = {args.rev: _module_at(args.rev, Path(tmp)), "today": ga}
        times = {name: [] for name in versions}
        for r in range(args.repeats):
            states = {}
            for name, module in sorted(versions.items(), key=lambda kv: (kv[0] == "today") == (r % 2 == 0)):
                per, states[name] = _tell_all(module, cfg, num_params, history)
                times[name].append(per)
            for a, b in zip(states[args.rev], states["today"]):
                if not all(np.array_equal(x, y, equal_nan=True) for x, y in zip(a, b)):
                    sys.exit(f"{args.rev} and today's tell disagree: not the same GA")
    old, new = (statistics.median(times[n]) for n in versions)
    print(f"{args.network}: population {cfg.population} x {num_params} weights, {args.generations} tells, "
          f"{args.repeats} rounds; bit-identical states")
    print(f"  {args.rev}: {old:.3f} s per tell;  today: {new:.3f} s;  ratio {old / new:.2f}x")


if __name__ == "__main__":
    main()
