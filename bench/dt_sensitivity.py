"""Distance of robots against the time-step fraction: a check for time-step instabilities.

A faithful run should barely depend on ``dt_frac`` below Voxelyze's 0.9 (on the reference
sets, Voxelyze itself agrees with its 0.8 run at rho 0.98). A body whose distance collapses
as the step shrinks is exploiting an instability of the integration, not moving.

    python bench/dt_sensitivity.py [ROBOT ...] [--dim 2|3] [--fractions 0.9 0.6 0.3]

ROBOT is a .vxa or .npy morphology; without one, ``bench/cases/dt_unstable_3d.npy`` is used:
the best body of generation 89 of a paper-scale 3D ff run (seed 0, code c01023b), which
travelled 38.4 voxel lengths at dt_frac 0.9 but only 9.5 at 0.6 and 8.0 at 0.3.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from softregen import morphology  # noqa: E402
from softregen.sim import SimConfig, simulate  # noqa: E402

CASE = ROOT / "bench" / "cases" / "dt_unstable_3d.npy"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("robots", nargs="*", default=[str(CASE)], metavar="ROBOT")
    ap.add_argument("--dim", type=int, choices=(2, 3), default=None,
                    help="preset (default: 2 for one-layer bodies, else 3)")
    ap.add_argument("--fractions", type=float, nargs="+", default=[0.9, 0.6, 0.3])
    args = ap.parse_args(argv)
    print(f"{'robot':40s} {'voxels':>6s} " + " ".join(f"{f'dt {f:g}':>9s}" for f in args.fractions))
    for path in args.robots:
        m = morphology.load(path)
        dim = args.dim or (2 if m.shape[0] == 1 else 3)
        preset = SimConfig.paper_2d if dim == 2 else SimConfig.paper_3d
        dist = [float(simulate([m], preset(dt_frac=f)).distance[0]) for f in args.fractions]
        print(f"{Path(path).name:40s} {int((m > 0).sum()):6d} " + " ".join(f"{d:9.2f}" for d in dist))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
