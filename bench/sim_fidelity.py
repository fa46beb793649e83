"""Fidelity of softregen.sim against Voxelyze's own results (reference/voxelyze/).

For each of the four reference files (3D, 3D legged, 2D, 2D legged) simulate every robot as
one batch at the file's settings and compare distances with Voxelyze's NormFinalDist:

* Spearman rank correlation of distance over the whole file (target >= 0.9);
* median relative error |ours - voxelyze| / voxelyze over the better-moving half, the robots
  whose Voxelyze distance is at or above the file's median (target <= 15 %);
* the number of robots flagged diverged (target 0).

    python bench/sim_fidelity.py [--files 3d 2d ...] [--settle-early] [--json] [--out data/sim_fidelity]

Prints a table (``--json``: one JSON object per file instead); ``--out DIR`` also writes
``DIR/<file>.json`` with per-robot distances, which notebooks/fig_sim_fidelity.py plots.
Exits non-zero if a file misses a target.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from softregen.sim.reference import FILES, compare  # noqa: E402
from softregen import provenance  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", nargs="+", default=list(FILES), choices=FILES)
    ap.add_argument("--json", action="store_true", help="one JSON object per file")
    ap.add_argument("--out", type=Path, help="folder for per-robot results (<file>.json)")
    ap.add_argument("--settle-early", action="store_true", help="end settling once a body is at rest")
    ap.add_argument("--dt-frac", type=float, default=None, help="override SimConfig.dt_frac")
    ap.add_argument("--no-self-collision", action="store_true", help="switch self-collision off")
    args = ap.parse_args(argv)
    overrides = {"settle_early": args.settle_early}
    if args.dt_frac is not None:
        overrides["dt_frac"] = args.dt_frac
    if args.no_self_collision:
        overrides["self_collision"] = False
    rows = []
    for name in args.files:
        row = compare(name, **overrides)
        rows.append(row)
        if args.out:
            args.out.mkdir(parents=True, exist_ok=True)
            row["provenance"] = provenance.record(overrides=overrides, command="bench/sim_fidelity.py")
            provenance.atomic_write_text(args.out / f"{name}.json", json.dumps(row, indent=1) + "\n")
        if args.json:
            print(json.dumps({k: v for k, v in row.items() if k != "per_robot"}), flush=True)
    if not args.json:
        print(f"{'file':<10} {'robots':>6} {'spearman':>9} {'med.rel.err':>11} {'diverged':>8} "
              f"{'wall s':>7} {'voxelyze s':>10}  pass")
        for r in rows:
            print(f"{r['file']:<10} {r['robots']:>6} {r['spearman']:>9.3f} {r['median_rel_err']:>10.2%} "
                  f"{r['diverged']:>8} {r['wall_s']:>7.1f} {r['voxelyze_wall_s']:>10.1f}  {'yes' if r['pass'] else 'NO'}")
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
