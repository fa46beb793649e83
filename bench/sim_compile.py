"""Start-up of softregen.sim: how long the first ``simulate`` of a process takes, cold and warm.

A new engine size (``simulate``'s capacity buckets) compiles taichi kernels on its first call:
from nothing on a fresh machine ("cold", an empty offline cache), or loaded from taichi's offline
cache ("warm", a later process). Each case runs in a fresh process with its own cache folder:

* one 3D reference body for 0.01 s (the first call of ``softregen simulate``);
* then the 100 3D reference bodies for 0.01 s, a second engine size in the same process.

Each code version runs in the same command, in turns (``--repeats`` rounds), so the ratio is
measured on one machine under one load:

* ``today``: this checkout as it is;
* ``today-full``: this checkout with ``SOFTREGEN_COMPILE=full`` (taichi's advanced_optimization
  on, as before it was turned off);
* ``REV`` (``--rev``, default the commit before the start-up work): that commit's tree,
  extracted with ``git archive`` into a scratch folder.

    python bench/sim_compile.py [--rev 5776d46] [--repeats 3] [--precisions f64 f32] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# what each measuring process runs (the softregen of the tree in its cwd)
CHILD = r"""
import json, sys, time
from dataclasses import replace
sys.path.insert(0, ".")
t0 = time.perf_counter()
from softregen.morphology import from_layers
from softregen.sim import SimConfig, simulate
data = json.load(open(sys.argv[1]))
ms = [from_layers(r["layers"], r["shape_zyx"]) for r in data["robots"]]
cfg = replace(SimConfig.paper_3d(), sim_time=0.01, precision=sys.argv[2])
t1 = time.perf_counter()
a = simulate(ms[:1], cfg)
t2 = time.perf_counter()
b = simulate(ms, cfg)
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "first_s": t2 - t1, "first_compile_s": a.compile_s,
                  "second_s": t3 - t2, "second_compile_s": b.compile_s,
                  "distance": float(b.distance.sum())}))
"""


def extract(rev: str, dest: Path) -> Path:
    """The tree of commit ``rev`` under ``dest``."""
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "softregen"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return dest


def measure(tree: Path, cache: Path, env_extra: dict, precision: str) -> dict:
    env = dict(os.environ, TI_OFFLINE_CACHE_FILE_PATH=str(cache), **env_extra)
    ref = ROOT / "reference" / "voxelyze" / "voxelyze_3d_calibration.json"
    out = subprocess.run([sys.executable, "-c", CHILD, str(ref), precision], cwd=tree, env=env, check=True,
                         capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rev", default="5776d46", help="the baseline commit (default: before the start-up work)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--precisions", nargs="+", default=["f64", "f32"], choices=["f64", "f32"])
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1, got {args.repeats}")

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        try:
            (tmp / "base").mkdir()
            base = extract(args.rev, tmp / "base")
        except subprocess.CalledProcessError as e:
            print(f"sim_compile: cannot extract --rev {args.rev}: {e.stderr.decode().strip()}", file=sys.stderr)
            return 2
        versions = {"today": (ROOT, {}), "today-full": (ROOT, {"SOFTREGEN_COMPILE": "full"}),
                    args.rev: (base, {})}
        runs = {(name, p): {"cold": [], "warm": []} for name in versions for p in args.precisions}
        for rep in range(args.repeats):
            for (name, p), by_state in runs.items():
                tree, env = versions[name]
                cache = tmp / f"cache-{name}-{p}-{rep}"
                by_state["cold"].append(measure(tree, cache, env, p))
                by_state["warm"].append(measure(tree, cache, env, p))  # the same cache, now filled

    keys = ("first_s", "first_compile_s", "second_s", "second_compile_s")
    summary = {key: {state: {k: statistics.median(r[k] for r in rs) for k in keys}
                     for state, rs in by_state.items()} for key, by_state in runs.items()}
    same = all(len({r["distance"] for (n, q), by in runs.items() if q == p for rs in by.values() for r in rs}) == 1
               for p in args.precisions)
    if args.json:
        print(json.dumps({"summary": {f"{n} {p}": v for (n, p), v in summary.items()},
                          "runs": {f"{n} {p}": v for (n, p), v in runs.items()}, "same_results": same}, indent=1))
        return 0
    print(f"first simulate calls of a process, median of {args.repeats} (compile = Engine.run's kernels):")
    print(f"{'version':<12} {'prec':<4} {'cache':<5} {'1 body':>8} {'compile':>8} {'100 bodies':>11} {'compile':>8}")
    for (name, p), by_state in summary.items():
        for state, m in by_state.items():
            print(f"{name:<12} {p:<4} {state:<5} {m['first_s']:7.2f}s {m['first_compile_s']:7.2f}s "
                  f"{m['second_s']:10.2f}s {m['second_compile_s']:7.2f}s")
    for p in args.precisions:
        b, t = summary[(args.rev, p)], summary[("today", p)]
        for state in ("cold", "warm"):
            print(f"{p} {state}: {args.rev} / today = {b[state]['first_s'] / t[state]['first_s']:.2f}x on the first "
                  f"call, {b[state]['second_s'] / t[state]['second_s']:.2f}x on the second engine size")
    print("every version gave the same distances" if same else "THE VERSIONS' DISTANCES DIFFER")
    return 0


if __name__ == "__main__":
    sys.exit(main())
