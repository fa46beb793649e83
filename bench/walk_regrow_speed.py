"""Cost of a body that can change (issue 29), against today's engine, same machine, same command.

    python bench/walk_regrow_speed.py [--target biped] [--repeats 3] [--baseline-src DIR]

Prints, for the target's grown body over the same simulated time (the paper's 3D settings):
(a) ``simulate``, today's engine; (b) ``LiveSim`` stepping the unchanged body in segments of
one NCA step (no edits: the hand-on is never taken; the build of its own engine is timed apart),
and (b') in segments of one actuation cycle; (c) ``walk_regrow`` with a left cut at
0.3 s and one NCA step per quarter cycle. The three are timed in turn, ``--repeats`` times; the
best of each is printed, and the median over the rounds of each against (a). With ``--baseline-src DIR`` (a checkout of the code
before issue 29, e.g. ``git worktree add /tmp/before 6ee28e7``), ``simulate`` of that code times
the same body in a subprocess, alternating with today's, so that the engine's own speed is
compared. Times are the best of ``--repeats``, after a warm-up call that compiles the kernels.
Run it with nothing else on the machine.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

import numpy as np


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--target", default="biped")
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--baseline-src", metavar="DIR", help="a source tree whose simulate is timed as well")
    ap.add_argument("--regrow-time", type=float, default=1.25, help="s of walking after the cut (default 1.25)")
    args = ap.parse_args()

    import torch

    torch.set_num_threads(1)  # as the CLI does: idle torch threads would spin beside the simulator's
    from softregen.nca import grow, load_model, types
    from softregen.sim import SimConfig, simulate
    from softregen.sim.live import LiveSim
    from softregen.walk_regrow import WalkRegrowConfig, walk_regrow

    model, payload = load_model(f"data/regen/{args.target}/model.pt")
    cfg = WalkRegrowConfig.paper(regrow_time=args.regrow_time)
    body = types(grow(model, np.shape(payload["target"]), cfg.grow_steps, seed=cfg.seed, cell=payload["seed_cell"]))
    res = walk_regrow(model, payload, ["left"], cfg)  # warm-up, and the run's own length
    sim = SimConfig.paper_3d(sim_time=res["sim_time"])
    seg = res["steps_per_nca_step"]

    def plain():
        return simulate([body], sim)

    built = {}

    def live():
        t = time.perf_counter()
        ls = LiveSim([body], sim)  # builds (compiles) an engine of its own: timed apart
        built["s"] = time.perf_counter() - t
        for _ in range(res["cycles"] * cfg.nca_per_cycle):  # what a walk does per NCA step, without the NCA
            ls.run(seg)
            ls.centre_of_mass()
            ls.edit(ls.bodies)  # unchanged: returns at once
        return ls

    def live_cycles():
        ls = LiveSim([body], sim)
        for _ in range(res["cycles"]):  # one segment per actuation cycle
            ls.run(seg * cfg.nca_per_cycle)
            ls.centre_of_mass()
        return ls

    def regrow():
        return walk_regrow(model, payload, ["left"], cfg)

    plain(), live()
    times = {}
    if args.baseline_src:
        np.save("/tmp/walk_regrow_speed_body.npy", body)
        code = ("import time, numpy as np; from softregen.sim import SimConfig, simulate; "
                "b = np.load('/tmp/walk_regrow_speed_body.npy'); c = SimConfig.paper_3d(sim_time=%r); "
                "simulate([b], c); best = 1e9\n"
                "for _ in range(%d):\n t = time.perf_counter(); simulate([b], c); best = min(best, time.perf_counter() - t)\n"
                "print(best)" % (res["sim_time"], args.repeats))
        for name, src in (("simulate, before issue 29", args.baseline_src), ("simulate, today (subprocess)", ".")):
            env = dict(os.environ, PYTHONPATH=os.path.abspath(src))
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
            times[name] = float(out.stdout.strip().splitlines()[-1])
    runs = {"simulate": plain, "LiveSim, unchanged": live, "LiveSim, unchanged, cycles": live_cycles,
            "walk-regrow, left cut": regrow}
    took = {name: [] for name in runs}
    for _ in range(args.repeats):  # the variants in turn, so that a slow spell hits them alike
        for name, fn in runs.items():
            t = time.perf_counter()
            fn()
            took[name].append(time.perf_counter() - t - (built.get("s", 0.0) if fn is live else 0.0))
    for name, ts in took.items():
        times[name] = min(ts)
    ratio = {k: np.median(np.array(took[k]) / np.array(took["simulate"])) for k in took}
    base = times["simulate"]
    print(f"{args.target}: {int((body > 0).sum())} voxels, {res['sim_time']:.3f} s simulated, one NCA step every "
          f"{seg} steps")
    for name, t in times.items():
        print(f"  {name:24s} {t:7.2f} s   {t / base:5.3f}x of simulate")
    for k in ("LiveSim, unchanged", "LiveSim, unchanged, cycles", "walk-regrow, left cut"):
        print(f"  {k} / simulate, median over the {args.repeats} rounds timed in turn: {ratio[k]:.3f}")
    print(f"  (LiveSim's own engine took {built['s']:.2f} s to build, not counted above; walk-regrow includes it)")


if __name__ == "__main__":
    main()
