"""Throughput of softregen.sim: voxel-steps per second, generation wall times, memory, compile time.

Both engines are timed in the same run, interleaved, ``SimConfig(precision="f64")`` (the
reference) and ``"f32"`` (the fast one), and the ratio of their median wall times printed
for each batch: machines of this kind differ 3.5x in speed, so only a ratio measured side by
side means anything.

* the 100 bodies of the two 3D reference files (3D and 3D legged) as one batch, 0.55 s each
  (the paper's 3D setting; target >= 2e7 voxel-steps/s on the 2-core development machine,
  25x Voxelyze's 7.8e5 on one core);
* one 3D generation: 100 robots for 0.55 s (the same bodies);
* one 2D generation: 300 sheets for 1.25 s, drawn with replacement from the 2D reference files
  (seeded), with ``settle_early`` as evolution runs them (``--full-2d``: also without);
* peak resident memory of the process, and taichi's compile time (first call of each kernel
  set).

    python bench/sim_throughput.py [--quick] [--repeats 3] [--json] [--arch cpu|cuda] [--precisions f64 f32]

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
from dataclasses import replace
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


def timed(ms, cfgs, driver=None, repeats=1):
    """simulate each config of ``cfgs`` (the same batch in each precision), timed after a
    warm-up call: the first batch of each capacity bucket compiles the kernels (a minute or
    more on a cold offline cache, seconds warm) and allocates the engine's fields, once per
    process; ``first_call_s`` is that overhead. The configs take turns in every repeat, so
    that a change of machine load hits them alike. Returns per config the median of
    ``repeats`` runs (result, wall, cpu), with every run's wall time on the result."""
    from softregen.sim import simulate

    first, runs = [], [[] for _ in cfgs]
    for cfg in cfgs:
        t0 = time.perf_counter()
        simulate(ms, replace(cfg, sim_time=1e-6, settle_time=0.0), driver=driver)
        first.append(time.perf_counter() - t0)
    for _ in range(repeats):
        for k, cfg in enumerate(cfgs):
            t0, c0 = time.perf_counter(), time.process_time()
            res = simulate(ms, cfg, driver=driver)
            runs[k].append((time.perf_counter() - t0, time.process_time() - c0, res))
    out = []
    for k in range(len(cfgs)):
        wall, cpu, res = sorted(runs[k], key=lambda run: run[0])[(repeats - 1) // 2]
        res.first_call_s = first[k]
        res.walls = sorted(w for w, _, _ in runs[k])
        out.append((res, wall, cpu))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="0.1 s runs (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs per batch (the median is reported)")
    ap.add_argument("--arch", default=None, help="taichi arch (default: SOFTREGEN_ARCH or cpu)")
    ap.add_argument("--driver", choices=("robot", "batch"), default=None,
                    help="simulate's driver (default: robot on cpu, batch on cuda)")
    ap.add_argument("--precisions", nargs="+", choices=("f64", "f32"), default=["f64", "f32"],
                    help="engines to time, the first the baseline of the ratios (default: f64 f32)")
    ap.add_argument("--full-2d", action="store_true", help="also time the 2D generation without settle_early")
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
    precisions = list(dict.fromkeys(args.precisions))
    out = {"arch": arch, "cpu_count": os.cpu_count(), "taichi_init_s": init_s, "quick": args.quick,
           "repeats": args.repeats, "precisions": precisions,
           "driver": args.driver or ("robot" if arch == "cpu" else "batch")}

    three = bodies("3d") + bodies("3d_legged")
    rng = np.random.default_rng(0)
    two = bodies("2d") + bodies("2d_legged")
    sheets = [two[i] for i in rng.integers(0, len(two), 300)]
    cfg3 = SimConfig.paper_3d(**short)
    # First call compiles the kernels (reported separately), then the measured runs.
    for p, (res, _, _) in zip(precisions, timed(three[:2], [replace(cfg3, precision=p) for p in precisions],
                                                args.driver)):
        out.setdefault(p, {})["compile_s"] = res.first_call_s
    batches = [("3d_batch", three, cfg3)]
    batches += [(f"2d_generation{'_settle_early' if early else ''}", sheets,
                 SimConfig.paper_2d(settle_early=early, **short)) for early in (True, False)[:1 + args.full_2d]]
    for key, ms, cfg in batches:
        for p, (res, wall, cpu) in zip(precisions, timed(ms, [replace(cfg, precision=p) for p in precisions],
                                                         args.driver, args.repeats)):
            out[p][key] = {"robots": len(ms), "voxels": int(res.voxels.sum()), "voxel_steps": res.voxel_steps,
                           "max_steps": int(res.steps.max()), "wall_s": wall, "cpu_s": cpu, "walls_s": res.walls,
                           "voxel_steps_per_s": res.voxel_steps / wall,
                           "voxel_steps_per_s_range": [res.voxel_steps / res.walls[-1],
                                                       res.voxel_steps / res.walls[0]],
                           "voxel_steps_per_cpu_s": res.voxel_steps / cpu, "diverged": int(res.diverged.sum()),
                           "first_call_s": res.first_call_s}
        if len(precisions) > 1:  # every engine against the first (the reference, by default)
            base = out[precisions[0]][key]["wall_s"]
            out.setdefault("speedup", {})[key] = {p: base / out[p][key]["wall_s"] for p in precisions[1:]}
    for p in precisions:
        out[p]["3d_generation_s"] = out[p]["3d_batch"]["wall_s"]  # the 100 reference bodies: one 3D generation
    out["peak_rss_mb"] = peak_rss_mb()
    out["load_average"] = os.getloadavg()

    if args.json:
        print(json.dumps(out))
        return 0
    print(f"arch {arch}, driver {out['driver']}, {out['cpu_count']} cpus; taichi init {init_s:.2f} s; "
          f"{args.repeats} runs per batch and engine, taking turns; times exclude each batch's first call "
          "(compiling, allocating; see first_call_s in --json)")
    for p in precisions:
        o = out[p]
        b = o["3d_batch"]
        print(f"\n[{p}] kernel compile {o['compile_s']:.2f} s (first call, small batch)")
        print(f"  3D batch: {b['robots']} robots, {b['voxels']} voxels, {b['voxel_steps']:.3g} voxel-steps in "
              f"{b['wall_s']:.1f} s wall ({b['cpu_s']:.1f} s cpu): {b['voxel_steps_per_s']:.3g} voxel-steps/s "
              f"(runs: {b['voxel_steps_per_s_range'][0]:.3g} to {b['voxel_steps_per_s_range'][1]:.3g}), "
              f"{b['diverged']} diverged")
        print(f"  one 3D generation (100 robots x {cfg3.sim_time} s): {o['3d_generation_s']:.1f} s "
              f"(runs {b['walls_s'][0]:.1f} to {b['walls_s'][-1]:.1f} s)")
        for key, _, cfg in batches[1:]:
            g = o[key]
            print(f"  one 2D generation (300 sheets x {cfg.sim_time} s{', settle_early' if cfg.settle_early else ''}): "
                  f"{g['wall_s']:.1f} s (runs {g['walls_s'][0]:.1f} to {g['walls_s'][-1]:.1f} s) "
                  f"({g['voxel_steps_per_s']:.3g} voxel-steps/s)")
    for key, ratios in out.get("speedup", {}).items():
        print(f"\nspeedup over {precisions[0]} (ratio of median wall times), {key}: "
              + ", ".join(f"{p} {r:.2f}x" for p, r in ratios.items()))
    print(f"peak resident memory {out['peak_rss_mb']:.0f} MB; load average {out['load_average'][0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
