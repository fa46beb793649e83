"""Success rate of differentiable regeneration (paper section 4.2) over many target bodies.

Each target is the largest face-connected piece of a body of Voxelyze's two 3D reference files
(at least ``--min-voxels`` voxels, up to 9x9x9), the first ``--per-file`` of each file in file
order. Every target is trained with ``softregen train-regen``'s defaults and the given seed
(the similarity stopping rule, restarts after a dead pool, the 20,000-step budget), then
evaluated as ``softregen regrow --damage all`` does: growth at 60 steps from the seed, each of
the six cuts after 200 steps of regrowth, stability after 1000 steps, 8 trials each.

    python bench/regen_sweep.py [--per-file 12] [--jobs 2] [--seed 0] [--out runs/regen_sweep]
    python bench/regen_sweep.py --before --steps 1500 --out runs/regen_sweep_before

``--before`` trains with the defaults that preceded issue 11 (the authors' N(0, 0.1) last layer,
the seed at the grid centre, no restarts: a dead pool ends the run at once), so the two tables
show how many targets died before the fix. Trainings run ``--jobs`` at a time, one thread
each, as subprocesses; each target's folder resumes where it stopped when the command is run
again. The table is printed and written as ``results.csv`` / ``results.md`` in ``--out``.
The targets pass when each reaches >= 0.99 growth, >= 0.99 mean and >= 0.97 worst over the six
cuts, and >= 0.99 stability.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen import morphology  # noqa: E402

FILES = ("voxelyze_3d_calibration.json", "voxelyze_3d_legged_calibration.json")
CUTS = ("left", "right", "top", "bottom", "front", "back")
BEFORE = ["--last-layer-init", "normal", "--seed-placement", "centre", "--max-restarts", "0"]


def targets(per_file: int, min_voxels: int, files=FILES) -> list[tuple[str, str]]:
    """(name, FILE.json#ID) of the sweep's targets, in file order."""
    out = []
    for fname in files:
        path = ROOT / "reference" / "voxelyze" / fname
        robots = json.loads(path.read_text())["robots"]
        picked = 0
        for r in robots:
            m = morphology.largest_component(morphology.from_layers(r["layers"], r["shape_zyx"]))
            if morphology.num_voxels(m) < min_voxels or max(m.shape) > 9:
                continue
            out.append((r["id"], f"{path.relative_to(ROOT)}#{r['id']}"))
            picked += 1
            if picked == per_file:
                break
    return out


TERMINAL = ("similarity_threshold", "steps", "pool_died", "grows_nothing")


def finished(folder: Path, args) -> bool:
    """Trained to a terminal stop and, where there is a model and evaluation is asked for, evaluated."""
    summary = folder / "summary.json"
    if not summary.exists() or json.loads(summary.read_text()).get("stop") not in TERMINAL:
        return False
    return args.train_only or not (folder / "model.pt").exists() or (folder / "eval.json").exists()


def softregen() -> str:
    exe = Path(sys.executable).with_name("softregen")
    return str(exe) if exe.exists() else "softregen"


def run_target(name: str, spec: str, args) -> dict:
    folder = Path(args.out) / name
    folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1"}
    row = {"target": name}
    t0 = time.perf_counter()
    summary_path = folder / "summary.json"
    if not summary_path.exists() or json.loads(summary_path.read_text()).get("stop") not in TERMINAL:
        cmd = [softregen(), "train-regen", spec, "--largest-component", "--out", str(folder), "--seed",
               str(args.seed), "--steps", str(args.steps), "--threads", "1", "--quiet"]
        cmd += BEFORE if args.before else []
        with open(folder / "train.log", "w") as log:
            rc = subprocess.call(cmd, stdout=log, stderr=subprocess.STDOUT, env=env)
        row["train_rc"] = rc
    train_s = time.perf_counter() - t0
    summary = json.loads((folder / "summary.json").read_text())
    row.update(voxels=None, seed_cell=str(summary.get("seed_cell")), stop=summary["stop"],
               steps=summary["steps"], restarts=len(summary.get("restarts", [])),
               train_s=round(summary.get("train_wall_s") or train_s, 1),
               it_per_s=summary.get("it_per_s"), batch_similarity=summary.get("mean_similarity_last_window"))
    cfg = json.loads((folder / "config.json").read_text())
    row["voxels"] = int(sum(c != "0" for layer in cfg["target_layers"] for c in layer))
    if (folder / "model.pt").exists() and not (args.train_only and not (folder / "eval.json").exists()):
        ev = folder / "eval.json"
        t1 = time.perf_counter()
        if not ev.exists():
            subprocess.check_call([softregen(), "regrow", str(folder / "model.pt"), "--damage", "all",
                                   "--trials", "8", "--steps", "200", "--grow-steps", "60",
                                   "--stability-steps", "1000", "--threads", "1", "--out", str(ev), "--json"],
                                  stdout=subprocess.DEVNULL, env=env)
        row["eval_s"] = round(time.perf_counter() - t1, 1)
        s = json.loads(ev.read_text())["summary"]
        cuts = [s[c] for c in CUTS]
        row.update(growth=s["growth_final"], cuts_mean=float(np.mean(cuts)), cuts_min=float(np.min(cuts)),
                   stability=s.get("stability"), **{f"cut_{c}": s[c] for c in CUTS})
    print(f"{name}: {row['stop']} at step {row['steps']}, restarts {row['restarts']}, "
          f"growth {row.get('growth', float('nan')):.4f}, cuts {row.get('cuts_mean', float('nan')):.4f}",
          flush=True)
    return row


def degenerate_cuts(folder: Path) -> str:
    """The cuts that leave no voxel of the target (nothing any NCA could regrow from)."""
    cfg = json.loads((folder / "config.json").read_text())
    from softregen import damage

    m = morphology.from_layers(cfg["target_layers"], cfg["target_shape_zyx"])
    return ",".join(c for c in CUTS if not (m * ~damage.mask_for(c, m.shape)).any())


def passes(r) -> bool:
    return bool(r.get("growth") is not None and r["growth"] >= 0.99 and r["cuts_mean"] >= 0.99
                and r["cuts_min"] >= 0.97 and (r["stability"] or 0) >= 0.99)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--per-file", type=int, default=12, help="targets taken from each reference file")
    ap.add_argument("--min-voxels", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--steps", type=int, default=20000, help="step budget of each training")
    ap.add_argument("--jobs", type=int, default=2, help="trainings at a time (one thread each)")
    ap.add_argument("--before", action="store_true", help="the training defaults before issue 11")
    ap.add_argument("--train-only", action="store_true", help="skip the evaluation of targets not yet evaluated")
    ap.add_argument("--files", choices=("both", "3d", "3d_legged"), default="both", help="reference files to draw from")
    ap.add_argument("--report-only", action="store_true",
                    help="tabulate the targets whose folders are finished; train nothing")
    ap.add_argument("--out", default=str(ROOT / "runs" / "regen_sweep"))
    args = ap.parse_args()
    files = FILES if args.files == "both" else (f"voxelyze_{args.files}_calibration.json",)
    todo = targets(args.per_file, args.min_voxels, files)
    if args.report_only:
        todo = [t for t in todo if finished(Path(args.out) / t[0], args)]
    t0 = time.perf_counter()
    with ThreadPoolExecutor(args.jobs) as ex:
        rows = list(ex.map(lambda t: run_target(*t, args), todo))
    df = pd.DataFrame(rows)
    df["pass"] = [passes(r) for r in rows]
    df["degenerate_cuts"] = [degenerate_cuts(Path(args.out) / r["target"]) for r in rows]
    # the same test over the cuts that leave something to regrow from
    ok = []
    for r, bad in zip(rows, df["degenerate_cuts"]):
        kept = [r[f"cut_{c}"] for c in CUTS if c not in bad.split(",")] if r.get("growth") is not None else []
        ok.append(bool(kept) and passes({**r, "cuts_mean": float(np.mean(kept)), "cuts_min": float(np.min(kept))}))
    df["pass_without_degenerate"] = ok
    out = Path(args.out)
    df.to_csv(out / "results.csv", index=False)
    md = df.to_markdown(index=False, floatfmt=".4f")
    (out / "results.md").write_text(md + "\n")
    print(md)
    died = int(df["stop"].isin(["pool_died", "grows_nothing"]).sum())
    print(f"\n{len(df)} targets ({'before issue 11' if args.before else 'defaults'}, seed {args.seed}): "
          f"{int(df['pass'].sum())} pass ({int(df['pass_without_degenerate'].sum())} over the cuts that leave a "
          f"voxel), {died} died, {int(df['restarts'].sum())} restarts; "
          f"wall {time.perf_counter() - t0:.0f} s for this invocation")


if __name__ == "__main__":
    main()
