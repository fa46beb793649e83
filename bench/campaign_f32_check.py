"""May the 3D campaign (Fig. 4b) run in the f32 engine? Its robust distances against f64's.

Issue 25 allows the faster float32 engine (``SimConfig(precision="f32")``) for the campaign if,
on the cached best bodies of the robust runs, the robust distance it gives agrees with the f64
reference within the spread that distance has over time-step fractions. For every distinct
best body of each ``data/evolution/robust_3d_*`` run (one per generation where the best
changed), both engines simulate it at the paper's 3D settings (settle-early, as evolution
runs) at dt_frac 0.9, 0.85, 0.8, 0.75 and 0.7; the robust distance is the median of the five,
the spread their range in f64. A body agrees when |median f32 - median f64| <= its f64
spread. The engines take turns per fraction, and their wall times are summed for the ratio.

    python bench/campaign_f32_check.py [--runs robust_3d_ff_p100_g300_s0 ...] [--csv OUT.csv]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FRACTIONS = (0.9, 0.85, 0.8, 0.75, 0.7)


def distinct_bests(run: Path) -> list[tuple[str, int, np.ndarray]]:
    from softregen import evolve

    r = evolve.load_run(run)
    seen, out = set(), []
    for g, body in enumerate(r.best["morphology"]):
        key = body.tobytes()
        if body.any() and key not in seen:
            seen.add(key)
            out.append((run.name, g, body))
    return out


def main() -> None:
    import pandas as pd

    from softregen.sim import SimConfig, simulate

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", nargs="*", default=None, help="run folder names under data/evolution")
    ap.add_argument("--csv", default=None, help="also write every body's distances here")
    args = ap.parse_args()
    root = ROOT / "data" / "evolution"
    runs = [root / n for n in args.runs] if args.runs else sorted(root.glob("robust_3d_*"))
    bodies = [b for run in runs for b in distinct_bests(run)]
    if not bodies:
        raise SystemExit("no distinct best bodies in the runs given")
    morph = [b for _, _, b in bodies]
    dist = {p: [] for p in ("f64", "f32")}
    wall = {"f64": 0.0, "f32": 0.0}
    for frac in FRACTIONS:
        for p in ("f64", "f32"):
            t0 = time.perf_counter()
            res = simulate(morph, SimConfig.paper_3d(settle_early=True, dt_frac=frac, precision=p))
            wall[p] += time.perf_counter() - t0
            dist[p].append(np.asarray(res.distance, dtype=float))
    d64, d32 = np.stack(dist["f64"], axis=1), np.stack(dist["f32"], axis=1)
    rows = pd.DataFrame({"run": [r for r, _, _ in bodies], "generation": [g for _, g, _ in bodies],
                         "voxels": [int((b > 0).sum()) for b in morph],
                         "robust_f64": np.median(d64, axis=1), "robust_f32": np.median(d32, axis=1),
                         "spread_f64": d64.max(axis=1) - d64.min(axis=1)})
    rows["agrees"] = (rows["robust_f32"] - rows["robust_f64"]).abs() <= rows["spread_f64"]
    if args.csv:
        rows.to_csv(args.csv, index=False)
    print(rows.round(3).to_string(index=False))
    diff = (rows["robust_f32"] - rows["robust_f64"]).abs()
    print(f"\n{len(rows)} distinct best bodies of {len(runs)} runs: {int(rows['agrees'].sum())} agree "
          f"({rows['agrees'].mean():.0%}); |f32 - f64| of the robust distance: median {diff.median():.3f}, "
          f"max {diff.max():.3f} voxel lengths; f64 spread over fractions: median {rows['spread_f64'].median():.3f}")
    print(f"wall time over the {len(FRACTIONS)} fractions: f64 {wall['f64']:.1f} s, f32 {wall['f32']:.1f} s "
          f"(f32 {wall['f64'] / wall['f32']:.2f}x; the engines alternated, first calls compile)")


if __name__ == "__main__":
    main()
