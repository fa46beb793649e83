"""How chaotic a robot's fitness is: its distance at the paper's settings against an ensemble
of tiny perturbations of them (time-step fraction, gravity).

A body that walks gives about the same distance under every perturbation. A body that hops
and tumbles is a chaotic system: contact timing amplifies float-level differences, so its
distance scatters over a wide range, and evolution, which keeps the luckiest trajectory,
selects bodies whose distance at exactly the paper's settings sits far out in the tail.

    python bench/fitness_chaos.py [ROBOT ...] [--dim 2|3] [--fractions ...] [--gravity-rel ...]

ROBOT is a .vxa or .npy morphology; without one, ``bench/cases/chaotic_hopper_3d.npy`` is used:
the best body of generation 89 of a paper-scale 3D ff run (seed 0, code c01023b; 7x7x7, 316
of its 343 voxels counter-phase muscle). softregen.sim gives it 38.4 voxel lengths at the
paper's settings, and 0.3 to 15.5 (median about 7.5) over 32 time-step fractions from 0.30 to
0.92; nothing diverges. For contrast (same ensemble): the best 2D sheet of
data/evolution/2d_ff_p300_g500_s0 gives 7.31 at the paper's settings and 7.31 to 7.34 over
the ensemble; the best body of data/evolution/3d_ff_p12_g8_s0 gives 25.7, and 21.0 to 25.6.

The authors' own Voxelyze build (the binary in their released code, which reproduces every
distance of reference/voxelyze/voxelyze_3d_calibration.json that was tried to the last
printed digit) behaves the same way on this body, measured here: 5.66 at the paper's
settings, 1.8 to 18.0 (median about 11) over 15 time-step fractions from 0.3 to 0.92, and 5.3
to 14.7 when gravity changes by 4e-6 to 4e-5 of itself. So the body is chaotic in both
simulators; its 38.4 in ours is a tail value that evolution found, not a time-step instability
of our integrator, and not something Voxelyze also gives.

The remedy is an ensemble fitness (``softregen evolve --fitness-ensemble K``, see
``softregen.backends.SimulatorFitness``): the median of K runs at dt_frac 0.9, 0.895, ...
gives the hopper 6.1 voxel lengths with K = 3 (6.7 with K = 5), and the 3D small-scale best
24.1 (its single run: 25.7).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen import morphology  # noqa: E402
from softregen.sim import SimConfig, simulate  # noqa: E402

CASE = ROOT / "bench" / "cases" / "chaotic_hopper_3d.npy"
FRACTIONS = (0.3, 0.5, 0.6, 0.7, 0.8, 0.88, 0.89, 0.895, 0.905, 0.91, 0.92)
GRAVITY_REL = (-1e-5, -1e-6, 1e-6, 1e-5)


def ensemble(m: np.ndarray, preset, fractions, gravity_rel) -> tuple[float, np.ndarray]:
    """(distance at the preset, distances over the perturbed settings)."""
    base = preset()
    paper = float(simulate([m], base).distance[0])
    configs = [preset(dt_frac=f) for f in fractions]
    configs += [preset(gravity=base.gravity * (1.0 + r)) for r in gravity_rel]
    return paper, np.array([float(simulate([m], c).distance[0]) for c in configs])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robots", nargs="*", default=[str(CASE)], metavar="ROBOT")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=None,
                    help="preset (default: 2 for one-layer bodies, else 3)")
    ap.add_argument("--fractions", type=float, nargs="+", default=list(FRACTIONS),
                    help="time-step fractions of the ensemble")
    ap.add_argument("--gravity-rel", type=float, nargs="+", default=list(GRAVITY_REL),
                    help="relative changes of gravity in the ensemble")
    args = ap.parse_args(argv)
    print(f"# ensemble: dt_frac {' '.join(f'{f:g}' for f in args.fractions)}; "
          f"gravity x (1 + {', '.join(f'{r:g}' for r in args.gravity_rel)})")
    print(f"{'robot':40s} {'voxels':>6s} {'paper':>7s} {'median':>7s} {'min':>7s} {'max':>7s} {'paper/median':>12s}")
    for path in args.robots:
        m = morphology.load(path)
        dim = args.dim or (2 if m.shape[0] == 1 else 3)
        preset = SimConfig.paper_2d if dim == 2 else SimConfig.paper_3d
        paper, dist = ensemble(m, preset, args.fractions, args.gravity_rel)
        med = float(np.median(dist))
        name = "/".join(Path(path).parts[-2:])
        print(f"{name[-40:]:40s} {int((m > 0).sum()):6d} {paper:7.2f} {med:7.2f} {dist.min():7.2f} "
              f"{dist.max():7.2f} {paper / med if med > 0 else float('nan'):12.2f}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
