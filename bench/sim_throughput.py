"""Throughput of softregen.sim: voxel-steps per second, generation wall times, memory, compile time.

* the 100 bodies of the two 3D reference files (3D and 3D legged) as one batch, 0.55 s each
  (the paper's 3D setting; target >= 2e7 voxel-steps/s on the 2-core development machine,
  25x Voxelyze's 7.8e5 on one core);
* one 3D generation: 100 robots for 0.55 s (the same bodies);
* one 2D generation: 300 sheets for 1.25 s, drawn with replacement from the 2D reference files
  (seeded), with and without ``settle_early``;
* peak resident memory of the process, and taichi's compile time (first call of each kernel
  set).

    python bench/sim_throughput.py [--quick] [--repeats 3] [--json] [--arch cpu|cuda]

``--quick`` shortens every run to 0.1 s of simulated time (for a smoke test); voxel-steps/s is
then still meaningful, generation times are not. Each batch is timed ``--repeats`` times
(default 3) and the median run is reported, with the fastest and slowest beside it: on a
shared VM one run can be 25 % off.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen.morphology import from_layers  # noqa: E402


def bodies(name: str):
    data = json.loads((ROOT / "reference" / "voxelyze" / f"voxelyze_{name}_calibration.json").read_text())
    return [from_layers(r["layers"], r["shape_zyx"]) for r in data["robots"]]


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def timed(ms, cfg, driver=None, repeats=1):
    """simulate, timed after a warm-up call on the same batch: the first batch of each
    capacity bucket compiles the kernels (20-60 s on a cold offline cache, about 2 s warm) and
    allocates the engine's fields, once per process; ``first_call_s`` is that overhead.
    Returns the median of ``repeats`` runs (result, wall, cpu) and every run's wall time."""
    from dataclasses import replace

    from softregen.sim import simulate

    t0 = time.perf_counter()
    simulate(ms, replace(cfg, sim_time=1e-6, settle_time=0.0), driver=driver)
    first = time.perf_counter() - t0
    runs = []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = simulate(ms, cfg, driver=driver)
        runs.append((time.perf_counter() - t0, time.process_time() - c0, res))
    walls = sorted(w for w, _, _ in runs)
    wall, cpu, res = sorted(runs, key=lambda run: run[0])[(repeats - 1) // 2]
    res.first_call_s = first
    res.walls = walls
    return res, wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="0.1 s runs (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per batch (the median is reported)")
    ap.add_argument("--arch", default=None, help="taichi arch (default: SOFTREGEN_ARCH or cpu)")
    ap.add_argument("--driver", choices=("robot", "batch"), default=None,
                    help="simulate's driver (default: robot on cpu, batch on cuda)")
    args = ap.parse_args(argv)
    if args.arch:
        os.environ["SOFTREGEN_ARCH"] = args.arch

    from softregen.sim import SimConfig, init_taichi

    t0 = time.perf_counter()
    arch = init_taichi()
    init_s = time.perf_counter() - t0
    short = {"sim_time": 0.1, "settle_time": 0.05} if args.quick else {}
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    out = {"arch": arch, "cpu_count": os.cpu_count(), "taichi_init_s": init_s, "quick": args.quick,
           "repeats": args.repeats}

    three = bodies("3d") + bodies("3d_legged")
    cfg3 = SimConfig.paper_3d(**short)
    # First call compiles the kernels (reported separately), then the measured run.
    res, wall, _ = timed(three[:2], cfg3, args.driver)
    out["compile_s"] = res.first_call_s
    out["driver"] = args.driver or ("robot" if arch == "cpu" else "batch")
    res, wall, cpu = timed(three, cfg3, args.driver, args.repeats)
    out["3d_batch"] = {"robots": len(three), "voxels": int(res.voxels.sum()), "voxel_steps": res.voxel_steps,
                       "max_steps": int(res.steps.max()), "wall_s": wall, "cpu_s": cpu, "walls_s": res.walls,
                       "voxel_steps_per_s": res.voxel_steps / wall,
                       "voxel_steps_per_s_range": [res.voxel_steps / res.walls[-1], res.voxel_steps / res.walls[0]],
                       "voxel_steps_per_cpu_s": res.voxel_steps / cpu, "diverged": int(res.diverged.sum()),
                       "first_call_s": res.first_call_s}
    out["3d_generation_s"] = wall  # the 100 reference bodies are one 3D generation (population 100)

    rng = np.random.default_rng(0)
    two = bodies("2d") + bodies("2d_legged")
    sheets = [two[i] for i in rng.integers(0, len(two), 300)]
    for early in (False, True):
        cfg2 = SimConfig.paper_2d(settle_early=early, **short)
        res, wall, cpu = timed(sheets, cfg2, args.driver, args.repeats)
        out[f"2d_generation{'_settle_early' if early else ''}"] = {
            "robots": len(sheets), "wall_s": wall, "cpu_s": cpu, "walls_s": res.walls, "voxel_steps": res.voxel_steps,
            "voxel_steps_per_s": res.voxel_steps / wall, "first_call_s": res.first_call_s}
    out["peak_rss_mb"] = peak_rss_mb()
    out["load_average"] = os.getloadavg()

    if args.json:
        print(json.dumps(out))
    else:
        b = out["3d_batch"]
        print(f"arch {arch}, driver {out['driver']}, {out['cpu_count']} cpus; taichi init {init_s:.2f} s, "
              f"kernel compile {out['compile_s']:.2f} s\n"
              "(times below exclude each batch's first call: compiling, allocating; see first_call_s in --json)")
        print(f"3D batch: {b['robots']} robots, {b['voxels']} voxels, {b['voxel_steps']:.3g} voxel-steps in "
              f"{b['wall_s']:.1f} s wall ({b['cpu_s']:.1f} s cpu): {b['voxel_steps_per_s']:.3g} voxel-steps/s "
              f"(target 2e7; {args.repeats} runs: {b['voxel_steps_per_s_range'][0]:.3g} to "
              f"{b['voxel_steps_per_s_range'][1]:.3g}), {b['diverged']} diverged")
        print(f"one 3D generation (100 robots x {cfg3.sim_time} s): {out['3d_generation_s']:.1f} s "
              f"(runs {b['walls_s'][0]:.1f} to {b['walls_s'][-1]:.1f} s)")
        for key in ("2d_generation", "2d_generation_settle_early"):
            g = out[key]
            print(f"one 2D generation (300 sheets x {SimConfig.paper_2d(**short).sim_time} s"
                  f"{', settle_early' if 'early' in key else ''}): {g['wall_s']:.1f} s "
                  f"(runs {g['walls_s'][0]:.1f} to {g['walls_s'][-1]:.1f} s) "
                  f"({g['voxel_steps_per_s']:.3g} voxel-steps/s)")
        print(f"peak resident memory {out['peak_rss_mb']:.0f} MB; load average {out['load_average'][0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
