"""Fidelity of softregen.sim against Voxelyze's own results (reference/voxelyze/).

For each of the four reference files (3D, 3D legged, 2D, 2D legged) simulate every robot as
one batch at the file's settings and compare distances with Voxelyze's NormFinalDist:

* Spearman rank correlation of distance over the whole file (target >= 0.9);
* median relative error |ours - voxelyze| / voxelyze over the better-moving half, the robots
  whose Voxelyze distance is at or above the file's median (target <= 15 %);
* the number of robots flagged diverged (target 0).

Both engines run by default: ``precision="f64"`` (the reference) with the targets above, and
``"f32"`` (the fast one) with the issue's stricter ones, rho >= 0.99 and median error <= 1 %
(softregen.sim.reference.TARGETS); the fast engine is also compared with the reference one
(rho and median error of f32 against f64 over the same better-moving half).

    python bench/sim_fidelity.py [--files 3d 2d ...] [--precisions f64 f32] [--settle-early] [--json] [--out data/sim_fidelity]

Prints a table (``--json``: one JSON object per file and engine instead); ``--out DIR`` also
writes ``DIR/<file>.json`` with the reference engine's per-robot distances, which
notebooks/fig_sim_fidelity.py plots. Exits non-zero if a file misses a target.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from softregen.sim.reference import FILES, compare, fidelity  # noqa: E402
from softregen import provenance  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--files", nargs="+", default=list(FILES), choices=FILES)
    ap.add_argument("--json", action="store_true", help="one JSON object per file")
    ap.add_argument("--out", type=Path, help="folder for per-robot results (<file>.json)")
    ap.add_argument("--settle-early", action="store_true", help="end settling once a body is at rest")
    ap.add_argument("--precisions", nargs="+", choices=("f64", "f32"), default=["f64", "f32"],
                    help="engines to run (default both; --out writes the f64 results)")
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
        by_precision = {}
        for precision in dict.fromkeys(args.precisions):
            row = compare(name, **overrides, precision=precision)
            by_precision[precision] = row
            if precision != "f64" and "f64" in by_precision:  # against the reference engine
                ref = [r["ours"] for r in by_precision["f64"]["per_robot"]]
                ours = [r["ours"] for r in row["per_robot"]]
                vs = fidelity(ours, ref)
                row["vs_f64"] = {"spearman": vs["spearman"], "median_rel_err": vs["median_rel_err"],
                                 "max_rel_err_top": float(max(abs(o - f) / f for o, f in zip(ours, ref)
                                                              if f >= sorted(ref)[len(ref) // 2]))}
            rows.append(row)
            if args.out and precision == "f64":
                args.out.mkdir(parents=True, exist_ok=True)
                row["provenance"] = provenance.record(overrides=overrides, command="bench/sim_fidelity.py")
                provenance.atomic_write_text(args.out / f"{name}.json", json.dumps(row, indent=1) + "\n")
            if args.json:
                print(json.dumps({k: v for k, v in row.items() if k != "per_robot"}), flush=True)
    if not args.json:
        print(f"{'file':<10} {'engine':>6} {'robots':>6} {'spearman':>9} {'med.rel.err':>11} {'diverged':>8} "
              f"{'wall s':>7} {'voxelyze s':>10}  pass  (against f64: spearman, med.rel.err)")
        for r in rows:
            vs = r.get("vs_f64")
            print(f"{r['file']:<10} {r['precision']:>6} {r['robots']:>6} {r['spearman']:>9.4f} "
                  f"{r['median_rel_err']:>10.2e} {r['diverged']:>8} {r['wall_s']:>7.1f} {r['voxelyze_wall_s']:>10.1f}"
                  f"  {'yes' if r['pass'] else 'NO ':<4}"
                  + (f"  {vs['spearman']:.4f}, {vs['median_rel_err']:.2e}" if vs else ""))
    return 0 if all(r["pass"] for r in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
