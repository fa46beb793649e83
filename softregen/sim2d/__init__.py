"""The side-view 2D world: the package's 2D bodies standing in a vertical plane, on pymunk.

    from softregen.sim2d import SideConfig, simulate
    result = simulate([m1, m2, ...], SideConfig.side_2d())   # m: (1, Y, X) sheets, y up
    result.fitness, result.distance, result.diverged

The paper's 2D robots are flat sheets crawling on the floor of Voxelyze's 3D world
(``softregen.sim``, the paper's setting). Most 2D soft-robot work looks from the side instead
(EvoGym; the 2D voxel-based soft robots of Medvet et al.): this world stands the same sheets
up, y as height, under gravity in the plane, on a floor with friction, and lets them walk.
Each voxel is a square of damped springs between corner masses shared with its neighbours
(EvoGym's model, ``lattice``), with the paper's materials (bone 5x as stiff as soft tissue
and muscle) and its 40 Hz muscles in and out of phase; pymunk integrates it and resolves the
floor contact (``world``). Fitness is the distance the centre of mass travels along the
floor, in voxel lengths.

Modules: ``config`` (SideConfig and its preset), ``lattice`` (a body's spring network),
``world`` (one body's pymunk space), ``api`` (``simulate`` over worker processes).
"""

from .api import default_workers, shutdown, simulate, simulate_one
from .config import SideConfig
from .lattice import Lattice, build, side_grid
from .world import World

__all__ = ["Lattice", "SideConfig", "World", "build", "default_workers", "shutdown", "side_grid", "simulate",
           "simulate_one"]
