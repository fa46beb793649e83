"""Simulation settings: every physical parameter of the paper's Voxelyze setup, in one place.

The defaults are the values the authors' Voxelyze build ran with (DESIGN.md, "The physics the
paper ran"); ``SimConfig.paper_3d()`` and ``SimConfig.paper_2d()`` add the paper's run times.
The switches (gravity, floor, actuation, self-collision, damping ratios) exist so that tests
can isolate one mechanism against an analytic answer.
"""

from __future__ import annotations

from dataclasses import dataclass, fields, replace

PRECISIONS = ("f64", "f32")  # the reference engine and the fast one


@dataclass(frozen=True)
class SimConfig:
    """Physical and numerical settings of one batch of simulations (SI units)."""

    # --- run length and fitness --------------------------------------------------------------
    sim_time: float = 0.55  # s, simulated time per robot (Voxelyze StopConditionValue)
    settle_time: float = 0.05  # s, actuation starts and the centre of mass is taken here (InitCmTime)
    voxel_cost: float = 0.0583  # fitness penalty per non-empty voxel (paper 3D runs; 0 in 2D)

    # --- lattice and environment -------------------------------------------------------------
    voxel_size: float = 1e-3  # m, lattice dimension; distances are reported in these units
    gravity: float = -27.468  # m/s^2 along z
    gravity_enabled: bool = True  # apply gravity at all
    initial_velocity: tuple = (0.0, 0.0, 0.0)  # m/s, every voxel's velocity at t = 0
    floor_enabled: bool = True  # a flat floor at z = 0 with penalty contact and friction

    # --- actuation (Voxelyze thermal expansion) ------------------------------------------------
    actuation_enabled: bool = True  # muscles change rest size once t >= settle_time
    temp_amplitude: float = 14.0  # degrees; Voxelyze TempAmp 39 - TempBase 25
    temp_period: float = 0.025  # s (40 Hz)
    max_scale: float = 1.0  # largest rest size / nominal (Voxelyze 1 + GrowthAmplitude, 0 here)
    min_scale: float = 0.1  # smallest rest size / nominal (Voxelyze MinTempFact)

    # --- damping, as ratios of critical damping 2 sqrt(m k) ------------------------------------
    bond_damping: float = 1.0  # internal, between bonded voxels (BondDampingZ)
    collision_damping: float = 0.8  # normal damping of floor contact (ColDampingZ)
    slow_damping: float = 0.001  # global damping towards rest, linear and angular (SlowDampingZ)

    # --- self-collision ------------------------------------------------------------------------
    self_collision: bool = True  # voxels of one robot repel when closer than 1.5 voxel sizes
    collision_horizon: float = 2.0  # voxel sizes: candidate radius; lists rebuilt after 0.5*(h-1) of motion

    # --- time step and numerics ------------------------------------------------------------------
    dt_frac: float = 0.9  # fraction of Voxelyze's stable step 1 / (2 pi sqrt(k_max / m))
    dt_per_robot: bool = True  # each robot its own dt (True) or the batch's smallest (False)
    divergence_strain: float = 100.0  # an axial strain above this marks the robot diverged
    record_every: int = 0  # record voxel positions every N steps (0: no trajectory)
    precision: str = "f64"  # "f64": the reference engine; "f32": the fast one (float32 voxels and links, 8-wide packets)

    # --- optional shortcut -------------------------------------------------------------------------
    settle_early: bool = False  # end settling once a robot is at rest (see simulate docs)
    rest_speed: float = 1e-4  # m/s: at rest when no voxel moves faster (settle_early)...
    rest_time: float = 0.01  # s: ...for this long

    @classmethod
    def paper_3d(cls, **overrides) -> "SimConfig":
        """The paper's 3D runs: 0.55 s with 0.05 s settle, fitness minus 0.0583 per voxel."""
        return replace(cls(sim_time=0.55, settle_time=0.05, voxel_cost=0.0583), **overrides)

    @classmethod
    def paper_2d(cls, **overrides) -> "SimConfig":
        """The paper's 2D sheets: 1.25 s with 1.0 s settle, no voxel cost."""
        return replace(cls(sim_time=1.25, settle_time=1.0, voxel_cost=0.0), **overrides)

    @classmethod
    def preset(cls, name: str, **overrides) -> "SimConfig":
        """``paper-3d`` / ``paper-2d`` (underscores accepted) by name, as the CLI spells them."""
        key = name.replace("_", "-").lower()
        if key == "paper-3d":
            return cls.paper_3d(**overrides)
        if key == "paper-2d":
            return cls.paper_2d(**overrides)
        raise ValueError(f"unknown preset {name!r}; known: paper-3d, paper-2d")

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and v != v:
                raise ValueError(f"SimConfig.{f.name} is NaN")
        if self.sim_time <= 0 or self.settle_time < 0:
            raise ValueError("sim_time must be > 0 and settle_time >= 0")
        if self.voxel_size <= 0 or self.temp_period <= 0 or not 0 < self.dt_frac <= 1.5:
            raise ValueError("voxel_size and temp_period must be > 0, dt_frac in (0, 1.5]")
        if self.record_every < 0:
            raise ValueError("record_every must be >= 0")
        if self.precision not in PRECISIONS:
            raise ValueError(f"SimConfig.precision={self.precision!r}; use one of {', '.join(PRECISIONS)}")
        if self.collision_horizon < 1:
            raise ValueError("collision_horizon must be >= 1 voxel size")
