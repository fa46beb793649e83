"""Fidelity of softregen.sim against Voxelyze's own results (reference/voxelyze/).

For each of the four reference files (3D, 3D legged, 2D, 2D legged) simulate every robot as one
batch at the file's settings and compare distances with Voxelyze's NormFinalDist:

* Spearman rank correlation of distance over the whole file (target >= 0.9);
* median relative error |ours - voxelyze| / voxelyze over the better-moving half, the robots
  whose Voxelyze distance is at or above the file's median (target <= 15 %);
* the number of robots flagged diverged (target 0).

    python bench/sim_fidelity.py [--files 3d 2d ...] [--json] [--out data/sim_fidelity] [--settle-early]

Prints a table; ``--json`` prints one JSON object per file instead; ``--out DIR`` also writes
``DIR/<file>.json`` with per-robot distances (what notebooks/fig_sim_fidelity.py plots).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen.morphology import from_layers  # noqa: E402
from softregen.sim import SimConfig, simulate  # noqa: E402

FILES = ("3d", "3d_legged", "2d", "2d_legged")
REFERENCE = ROOT / "reference" / "voxelyze"


def load_reference(name: str):
    data = json.loads((REFERENCE / f"voxelyze_{name}_calibration.json").read_text())
    robots = data["robots"]
    bodies = [from_layers(r["layers"], r["shape_zyx"]) for r in robots]
    return robots, bodies


def config_for(robots, **overrides) -> SimConfig:
    three_d = robots[0]["dim"] == 3
    return (SimConfig.paper_3d if three_d else SimConfig.paper_2d)(**overrides)


def fidelity(ours: np.ndarray, theirs: np.ndarray) -> dict:
    """Spearman rho over all robots; median relative error over the better-moving half."""
    rho = float(spearmanr(ours, theirs).statistic)
    top = theirs >= np.median(theirs)
    rel = np.abs(ours[top] - theirs[top]) / theirs[top]
    return {"spearman": rho, "median_rel_err": float(np.median(rel)), "n_top": int(top.sum())}


def run(name: str, **overrides) -> dict:
    robots, bodies = load_reference(name)
    cfg = config_for(robots, **overrides)
    t0 = time.perf_counter()
    res = simulate(bodies, cfg)
    wall = time.perf_counter() - t0
    theirs = np.array([r["voxelyze"]["NormFinalDist"] for r in robots])
    out = {"file": name, "robots": len(robots), **fidelity(res.distance, theirs),
           "diverged": int(res.diverged.sum()), "wall_s": wall, "compile_s": res.compile_s,
           "voxel_steps": res.voxel_steps, "voxelyze_wall_s": float(sum(r["voxelyze_wall_s"] for r in robots)),
           "per_robot": [{"id": r["id"], "voxels": int(v), "voxelyze": float(t), "ours": float(o),
                          "diverged": bool(dv)}
                         for r, v, t, o, dv in zip(robots, res.voxels, theirs, res.distance, res.diverged)]}
    out["pass"] = bool(out["spearman"] >= 0.9 and out["median_rel_err"] <= 0.15 and out["diverged"] == 0)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", nargs="+", default=list(FILES), choices=FILES)
    ap.add_argument("--json", action="store_true", help="one JSON object per file")
    ap.add_argument("--out", type=Path, help="folder for per-robot results (<file>.json)")
    ap.add_argument("--settle-early", action="store_true", help="end settling once a body is at rest")
    ap.add_argument("--dt-frac", type=float, default=None, help="override SimConfig.dt_frac")
    args = ap.parse_args(argv)
    overrides = {"settle_early": args.settle_early}
    if args.dt_frac is not None:
        overrides["dt_frac"] = args.dt_frac
    rows = []
    for name in args.files:
        row = run(name, **overrides)
        rows.append(row)
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / f"{name}.json").write_text(json.dumps(row, indent=1) + "\n")
        if args.json:
            print(json.dumps({k: v for k, v in row.items() if k != "per_robot"}), flush=True)
    if not args.json:
        print(f"{'file':<10} {'robots':>6} {'spearman':>9} {'med.rel.err':>11} {'diverged':>8} "
              f"{'wall s':>7} {'voxelyze s':>10}  pass")
        for r in rows:
            print(f"{r['file']:<10} {r['robots']:>6} {r['spearman']:>9.3f} {r['median_rel_err']:>10.1%} "
                  f"{r['diverged']:>8} {r['wall_s']:>7.1f} {r['voxelyze_wall_s']:>10.1f}  {'yes' if r['pass'] else 'NO'}")
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
