"""``SideConfig``: the settings of one batch of side-view simulations, with its preset."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace


V1 = dict(dt_frac=0.5, solver_iterations=10, self_collision=False, largest_piece_only=False)  # side_2d_v1's numerics


@dataclass(frozen=True)
class SideConfig:
    """Physical and numerical settings of the side-view world (SI units, like ``SimConfig``).

    The materials, the lattice, gravity and the actuation are the paper's (``SimConfig``'s
    defaults); what is new is the plane: gravity along -y, the floor the line y = 0, and each
    voxel a square of springs (``softregen.sim2d.lattice``)."""

    # --- run length and fitness --------------------------------------------------------------
    sim_time: float = 0.3  # s, simulated time per robot
    settle_time: float = 0.05  # s, actuation starts and the centre of mass is taken here
    voxel_cost: float = 0.0  # fitness penalty per non-empty voxel (0, as in the paper's 2D runs)

    # --- lattice and environment -------------------------------------------------------------
    voxel_size: float = 1e-3  # m, lattice dimension; distances are reported in these units
    voxel_mass: float = 1e-3  # kg, every material's (density 1e6 kg/m^3 on the 1 mm lattice)
    gravity: float = -27.468  # m/s^2 along y, the paper's
    gravity_enabled: bool = True  # apply gravity at all
    floor_enabled: bool = True  # the floor y = 0, with friction
    friction: float = 1.0  # Coulomb coefficient at the floor (the paper's static 1.0; pymunk has one)
    node_radius: float = 0.05  # voxel sizes: the circle at each corner mass that touches the floor
    self_collision: bool = True  # a corner mass inside a voxel it is no corner of is pushed out (world.self_contact)
    largest_piece_only: bool = True  # walk the largest face-joined piece only; voxels joined to it at most by a corner are removed

    # --- actuation (the paper's thermal muscles) -----------------------------------------------
    actuation_enabled: bool = True  # muscles change rest size once t >= settle_time
    temp_amplitude: float = 14.0  # degrees: rest size 1 + CTE * 14 sin(2 pi t / period)
    temp_period: float = 0.025  # s (40 Hz)
    max_scale: float = 1.0  # largest rest size / nominal (the authors' build: muscles only contract)
    min_scale: float = 0.1  # smallest rest size / nominal

    # --- springs -----------------------------------------------------------------------------
    bond_damping: float = 1.0  # ratio of critical damping of each voxel spring (the paper's bond damping)

    # --- time step and numerics ----------------------------------------------------------------
    dt_frac: float = 0.0625  # fraction of 2 / omega_max, the stable step's bound (bench/side_view_convergence.py)
    solver_iterations: int = 10  # pymunk's contact and damping solver passes per step (at 8x the step 10 leave mirror images unequal)
    divergence_strain: float = 100.0  # a spring stretched this many rest lengths marks the robot diverged
    record_every: int = 0  # record corner positions every N steps (0: no trajectory)

    @classmethod
    def side_2d(cls, **overrides) -> "SideConfig":
        """The side-view walkers: 0.05 s settle, then 0.25 s (10 cycles, as long as the paper's
        2D runs actuate), no voxel cost."""
        return replace(cls(sim_time=0.3, settle_time=0.05, voxel_cost=0.0), **overrides)

    @classmethod
    def side_2d_v1(cls, **overrides) -> "SideConfig":
        """The world before issue 27, that of the cached ``side_2d_*`` runs: 10 solver passes,
        no self-collision, loose voxels kept, half the stability bound for the step."""
        return cls.side_2d(**{**V1, **overrides})

    @classmethod
    def preset(cls, name: str, **overrides) -> "SideConfig":
        """``side-2d`` or ``side-2d-v1`` (underscores accepted) by name, as the CLI spells it."""
        key = name.replace("_", "-").lower()
        if key == "side-2d":
            return cls.side_2d(**overrides)
        if key == "side-2d-v1":
            return cls.side_2d_v1(**overrides)
        raise ValueError(f"unknown side-view preset {name!r}; known: side-2d, side-2d-v1")

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ValueError(f"SideConfig.{f.name} must be finite, got {v}")
        if self.sim_time <= 0 or self.settle_time < 0:
            raise ValueError("SideConfig: sim_time must be > 0 and settle_time >= 0")
        if self.voxel_size <= 0 or self.voxel_mass <= 0 or self.temp_period <= 0:
            raise ValueError("SideConfig: voxel_size, voxel_mass and temp_period must be > 0")
        if not 0 < self.dt_frac <= 1:
            raise ValueError(f"SideConfig.dt_frac must be in (0, 1], got {self.dt_frac}")
        if not 0 < self.node_radius < 0.5:
            raise ValueError(f"SideConfig.node_radius must be in (0, 0.5) voxel sizes, got {self.node_radius}")
        if self.friction < 0 or self.bond_damping < 0:
            raise ValueError("SideConfig: friction and bond_damping must be >= 0")
        if not 0 < self.min_scale <= 1 <= self.max_scale:
            raise ValueError("SideConfig: need 0 < min_scale <= 1 <= max_scale")
        if isinstance(self.solver_iterations, bool) or not isinstance(self.solver_iterations, int) \
                or self.solver_iterations < 1:
            raise ValueError(f"SideConfig.solver_iterations must be an int >= 1, got {self.solver_iterations!r}")
        for name in ("gravity_enabled", "floor_enabled", "actuation_enabled", "self_collision", "largest_piece_only"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"SideConfig.{name} must be True or False, got {getattr(self, name)!r}")
        if self.record_every < 0 or self.divergence_strain <= 1:
            raise ValueError("SideConfig: record_every must be >= 0 and divergence_strain > 1")

    def replace(self, **changes) -> "SideConfig":
        return replace(self, **changes)
