"""Does a side-view walker's distance depend on the time step? The convergence study of issue 27.

    python bench/side_view_convergence.py [--random 200] [--seed 0] [--init-scales 0.1 1.0]
                                          [--dt-fracs 0.5 0.25 0.125 0.0625] [--no-before | --before-reference]
                                          [--csv runs/side_view_convergence.csv] [--from-csv CSV ...]
                                          [--reference F] [--perturb FIELD=R] [--sensitivity CSV ...]

Bodies: the best body of every cached side-view evolution run (``data/evolution/side*_2d_*/
best.vxa``) and ``--random`` non-empty random 7x7 bodies (the feed-forward growth NCA with
weights N(0, 1) times each of ``--init-scales`` in turn: 0.1 is the GA's first generation,
1.0 gives fuller, more varied bodies). Each body is simulated by ``sim2d.simulate_one`` at
``SideConfig.side_2d(dt_frac=f)`` for every f of ``--dt-fracs`` (default today's 0.5 and its
half, quarter and eighth); the smallest is the reference. To save time, a body is simulated at the reference only if it
travels more than ``--screen`` (1.5) voxel lengths at one of the larger steps: the others are
counted as not travelling (a body that travels more than 2 at the reference and less than 1.5 at
every other step is more than 25 % off at each, so the screen can only raise the share by leaving
out such bodies; ``--screen 0`` simulates every body at the reference). ``--from-csv`` prints
the report of saved ``--csv`` tables (a finished or a stopped study; several are joined) without
simulating, and ``--reference F`` measures against the fraction F instead of the smallest: with
``--dt-fracs 0.0625 0.061875 ...`` and ``--reference 0.0625``, the row of 0.061875 says how far a
1 % change of step moves each distance, the spread of a chaotic body that no finer step removes;
``--movers-of CSV`` simulates only the bodies that such a study simulated at its reference
(the screen's movers), e.g. with ``--solver-iterations 10 --dt-fracs 0.0625 --no-before`` to
see whether fewer solver passes keep those distances (compare with ``--compare CSV``).
``--perturb FIELD=R`` adds, at every fraction, the same world with the ``SideConfig`` field
FIELD (``gravity``, ``friction``, ...) made 1 + R times larger ("perturbed, dt_frac F",
reported against "dt_frac F"): with R = 1e-6 the model itself barely changes, so a distance
that such a change moves by more than ``--tol`` is one the robot's own dynamics make sensitive
(chaos in the model), which no step can make converge; one it leaves alone, but a 1 % change
of step moves, is sensitive to the integrator. ``--sensitivity CSV ...`` splits the report by
such a study: "steady" bodies are those the perturbation moves by at most ``--chaos-tol``
(1 %) at every step it was run at, "sensitive" the others (bodies it did not study are in
neither). Unless ``--no-before``, each body is
also simulated in the world as it was before issue 27 (``SideConfig.side_2d_v1``: 10 solver
passes, no self-collision, loose voxels kept) at the first fraction, the cost baseline, and with
``--before-reference`` at the last one too (8 times the cost), for that world's own share.

Printed, for every setting: the share of the bodies that travel more than ``--min-travel``
voxel lengths at the reference whose distance is within ``--tol`` (10 %) of that reference
(the world before issue 27 against its own reference), the median relative error, and the
mean wall time per body with its ratio to the before-world at today's step. The settings are
timed alternately, body by body, in one process: the ratios hold on a loaded machine, the
absolute times do not (the load average is printed). ``--csv`` keeps every distance and time.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np



def bodies_of_runs(root: Path) -> list[tuple[str, np.ndarray]]:
    from softregen import morphology

    return [(p.parent.name, morphology.load(p)) for p in sorted(root.glob("side*_2d_*/best.vxa"))]


def random_bodies(n: int, scales, seed: int) -> list[tuple[str, np.ndarray]]:
    """``n`` non-empty random 7x7 bodies, the init scales taken in turn."""
    from softregen import growth

    cfg = growth.GrowthConfig.paper(2, "ff")
    rng = np.random.default_rng(seed)
    out: list = []
    while len(out) < n:
        for s in scales:
            grown = growth.grow(growth.random_genomes(64, cfg, rng, scale=s), cfg).morphology
            out += [(f"random_{len(out) + k}_x{s}", b) for k, b in enumerate(b for b in grown if b.any())]
    return out[:n]


def share_within(distance: np.ndarray, reference: np.ndarray, tol: float, min_travel: float) -> tuple[float, float, int]:
    """Share of the bodies travelling more than ``min_travel`` (at the reference) within ``tol``
    of the reference, the median relative error among them, and how many they are."""
    moving = reference > min_travel
    if not moving.any():
        return float("nan"), float("nan"), 0
    err = np.abs(distance[moving] - reference[moving]) / reference[moving]
    return float((err <= tol).mean()), float(np.median(err)), int(moving.sum())


def parse_perturb(parser, text: str) -> tuple[str, float]:
    """``FIELD=R`` of ``--perturb``: a float field of ``SideConfig`` and a small relative change."""
    from dataclasses import fields

    from softregen.sim2d import SideConfig

    floats = sorted(f.name for f in fields(SideConfig) if isinstance(getattr(SideConfig(), f.name), float))
    field, sep, rel = text.partition("=")
    try:
        rel = float(rel)
    except ValueError:
        rel = None
    if not sep or field not in floats or rel is None or not -0.5 < rel < 0.5:
        parser.error(f"--perturb wants FIELD=R with FIELD one of {', '.join(floats)} and |R| < 0.5, got {text!r}")
    return field, rel


def sensitivity_of(paths, chaos_tol: float):
    """Per body of the ``--perturb`` studies ``paths``: True where the perturbed model's distance
    differs from the unperturbed one by more than ``chaos_tol`` (relative) at any of their steps."""
    import pandas as pd

    table = pd.concat([pd.read_csv(f) for f in paths], ignore_index=True).drop_duplicates("body")
    perturbed = [c for c in table.columns if c.startswith("perturbed") and not c.endswith((" s", "diverged"))]
    if not perturbed:
        raise SystemExit(f"side_view_convergence.py: {', '.join(map(str, paths))} holds no --perturb study")
    change = pd.concat([(table[c] - table[c.removeprefix("perturbed, ")]).abs()
                        / table[c.removeprefix("perturbed, ")].abs().clip(lower=1e-9) for c in perturbed], axis=1)
    return pd.Series((change.max(axis=1) > chaos_tol).to_numpy(), index=table["body"]).astype(object)


def simulate_all(args, fracs):
    """Every body at every setting, timed alternately; returns the table (also saved to ``--csv``)."""
    import pandas as pd

    from softregen import paper
    from softregen.sim2d import SideConfig, simulate_one

    more = {} if args.solver_iterations is None else {"solver_iterations": args.solver_iterations}
    settings = {f"dt_frac {f:g}": SideConfig.side_2d(dt_frac=f, **more) for f in fracs}
    if args.perturb:
        field, rel = args.perturb
        value = getattr(SideConfig.side_2d(), field) * (1.0 + rel)
        settings.update({f"perturbed, dt_frac {f:g}": SideConfig.side_2d(dt_frac=f, **{field: value}, **more)
                         for f in fracs})
    if not args.no_before:
        first = args.before_dt_frac or fracs[0]
        before = (first, fracs[-1]) if args.before_reference else (first,)
        settings.update({f"before, dt_frac {f:g}": SideConfig.side_2d_v1(dt_frac=f) for f in before})
    bodies = bodies_of_runs(args.runs or paper.data_dir() / "evolution") + random_bodies(args.random, args.init_scales, args.seed)
    if args.movers_of:
        movers = set()
        for path in args.movers_of:
            saved = pd.read_csv(path)
            ref = [c for c in saved.columns if c.startswith("dt_frac") and c.endswith(" s")][-1]
            movers |= set(saved["body"][saved[ref].notna()])
        bodies = [(n, b) for n, b in bodies if n in movers]
    evolved = sum(not n.startswith("random_") for n, _ in bodies)
    print(f"{len(bodies)} bodies ({evolved} best of the cached runs, {len(bodies) - evolved} random); "
          f"settings: {', '.join(settings)}; load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs", flush=True)
    simulate_one(bodies[0][1], SideConfig.side_2d(sim_time=0.01))  # compile the kernels before timing
    reference, rows = f"dt_frac {fracs[-1]:g}", []
    for k, (name, body) in enumerate(bodies):
        row = {"body": name, "voxels": int(np.count_nonzero(body))}
        for label, cfg in settings.items():
            if label == reference and len(fracs) > 1 and max(row[f"dt_frac {f:g}"] for f in fracs[:-1]) <= args.screen:
                row.update({label: 0.0, f"{label} s": np.nan, f"{label} diverged": False})
                continue
            t0 = time.perf_counter()
            out = simulate_one(body, cfg)
            row[label] = out["distance"]
            row[f"{label} s"] = time.perf_counter() - t0
            row[f"{label} diverged"] = out["diverged"]
        rows.append(row)
        if (k + 1) % 20 == 0 or k + 1 == len(bodies):
            print(f"  {k + 1} of {len(bodies)} bodies, load average {os.getloadavg()[0]:.2f}", flush=True)
            if args.csv:
                args.csv.parent.mkdir(parents=True, exist_ok=True)
                pd.DataFrame(rows).to_csv(args.csv, index=False)
    return pd.DataFrame(rows)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--random", type=int, default=200)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--init-scales", type=float, nargs="+", default=[0.1, 1.0])
    p.add_argument("--dt-fracs", type=float, nargs="+", default=[0.5, 0.25, 0.125, 0.0625])
    p.add_argument("--tol", type=float, default=0.10)
    p.add_argument("--min-travel", type=float, default=2.0)
    p.add_argument("--screen", type=float, default=1.5)
    p.add_argument("--no-before", action="store_true", help="skip the world before issue 27")
    p.add_argument("--before-reference", action="store_true", help="the world before issue 27 at the last fraction too")
    p.add_argument("--runs", type=Path, default=None, help="evolution folder (default: the data dir's)")
    p.add_argument("--csv", type=Path, default=None)
    p.add_argument("--from-csv", type=Path, nargs="+", default=None,
                   help="report on saved --csv tables (several are joined, e.g. a study of the random bodies "
                        "and one of the runs' best) instead of simulating")
    p.add_argument("--reference", type=float, default=None,
                   help="the fraction the others are measured against (default the smallest); with the "
                        "largest and one 1 %% below it, the share says how far a 1 %% change of step moves a "
                        "distance: the spread of a chaotic body, which no finer step removes")
    p.add_argument("--before-dt-frac", type=float, default=None, help="the before-world's step (default the first fraction)")
    p.add_argument("--movers-of", type=Path, nargs="+", default=None,
                   help="only the bodies these saved studies simulated at their reference")
    p.add_argument("--perturb", default=None, metavar="FIELD=R",
                   help="also simulate each fraction with the SideConfig float FIELD 1 + R times larger "
                        "(e.g. gravity=1e-6)")
    p.add_argument("--solver-iterations", type=int, default=None, help="override SideConfig.solver_iterations")
    p.add_argument("--compare", type=Path, default=None,
                   help="a saved study: report each setting here against that study's reference distance")
    p.add_argument("--sensitivity", type=Path, nargs="+", default=None,
                   help="saved --perturb studies: split the shares into the bodies their perturbation moves by "
                        "more than --chaos-tol (sensitive) and the others (steady)")
    p.add_argument("--chaos-tol", type=float, default=0.01)
    args = p.parse_args(argv)
    if args.random < 0 or (len(args.dt_fracs) < 2 and not (args.compare or args.perturb)):
        p.error("--random must be >= 0 and --dt-fracs needs at least two fractions (or --compare or --perturb)")
    if args.perturb is not None:
        args.perturb = parse_perturb(p, args.perturb)

    import pandas as pd

    fracs = sorted(args.dt_fracs, reverse=True)
    if args.from_csv:
        table = pd.concat([pd.read_csv(f) for f in args.from_csv], ignore_index=True)
        settings = [c for c in table.columns if c.startswith(("dt_frac", "before", "perturbed"))
                    and not c.endswith((" s", "diverged"))]
        fracs = sorted({float(c.split()[-1]) for c in settings if c.startswith("dt_frac")}, reverse=True)
        print(f"{len(table)} bodies from {', '.join(map(str, args.from_csv))}")
    else:
        table = simulate_all(args, fracs)
        settings = list(table.columns[2::3])
    if args.compare:  # the reference distances of a saved study
        saved = pd.read_csv(args.compare)
        ref_col = [c for c in saved.columns if c.startswith("dt_frac") and not c.endswith((" s", "diverged"))][-1]
        table = table.merge(saved[["body", ref_col]].rename(columns={ref_col: "reference"}), on="body")
        for label in settings:
            share, median, n = share_within(table[label].to_numpy(), table["reference"].to_numpy(), args.tol,
                                            args.min_travel)
            print(f"{label} against {args.compare}'s {ref_col}: {n} bodies > {args.min_travel:g}, share within "
                  f"{args.tol:.0%} {share:.3g}, median rel. error {median:.3g}, {table[label + ' s'].mean():.3g} s per body")
        before = [c for c in table.columns if c.startswith("before") and c.endswith(" s")]
        for label in settings:
            for b in before:
                if b != f"{label} s":
                    print(f"{label}: {(table[label + ' s'] / table[b]).mean():.3g} x the cost of {b[:-2]} (body by body)")
        return
    base = f"before, dt_frac {fracs[0]:g} s" if f"before, dt_frac {fracs[0]:g} s" in table else f"dt_frac {fracs[0]:g} s"
    ref_frac = fracs[-1] if args.reference is None else args.reference
    if f"dt_frac {ref_frac:g}" not in table:
        p.error(f"--reference {ref_frac:g} is not one of the study's fractions ({', '.join(f'{f:g}' for f in fracs)})")
    sensitive = None
    if args.sensitivity:
        sensitive = sensitivity_of(args.sensitivity, args.chaos_tol).reindex(table["body"]).to_numpy()
        print(f"sensitive bodies (a perturbation in {', '.join(map(str, args.sensitivity))} moves their distance by "
              f"more than {args.chaos_tol:.0%} at some step): {int(np.sum(sensitive == True))} of "  # noqa: E712
              f"{int(np.sum(pd.notna(sensitive)))} studied; {int(np.sum(pd.isna(sensitive)))} bodies not studied")
    report = []
    for label in settings:
        ref = f"before, dt_frac {ref_frac:g}" if label.startswith("before") else f"dt_frac {ref_frac:g}"
        if label.startswith("perturbed"):  # the same step, unperturbed: what the tiny change of the model does
            ref = label.removeprefix("perturbed, ")
        elif ref not in table:
            ref = f"dt_frac {ref_frac:g}"  # the world before, against the new world's reference
        timed = table[table[f"{label} s"].notna()]
        share, median, n = share_within(table[label].to_numpy(), table[ref].to_numpy(), args.tol, args.min_travel)
        report.append({"setting": label, "reference": ref, f"bodies > {args.min_travel:g}": n,
                       "screened out": int(table[f"{label} s"].isna().sum()),
                       f"share within {args.tol:.0%}": share, "median rel. error": median,
                       "diverged": int(table[f"{label} diverged"].sum()), "s per body": timed[f"{label} s"].mean(),
                       # over the bodies this setting simulated (the reference: those the screen let through)
                       f"x cost of {base[:-2]}": (timed[f"{label} s"] / timed[base]).mean()})
        evolved = ~table["body"].str.startswith("random_")
        report[-1]["share, best of runs"] = share_within(table[label][evolved].to_numpy(), table[ref][evolved].to_numpy(),
                                                         args.tol, args.min_travel)[0]
        if sensitive is not None:  # the split by what a tiny change of the model does to each body
            for name, keep in (("steady", sensitive == False), ("sensitive", sensitive == True)):  # noqa: E712
                share, _, n = share_within(table[label][keep].to_numpy(), table[ref][keep].to_numpy(), args.tol,
                                           args.min_travel)
                report[-1][f"{name} movers"] = n
                report[-1][f"share, {name}"] = share
    print(pd.DataFrame(report).to_string(index=False, float_format=lambda v: f"{v:.3g}"))
    print(f"load average at the end {os.getloadavg()[0]:.2f} (the machine is shared: only the ratios hold)")


if __name__ == "__main__":
    main()
