"""Packing a batch of morphologies into the flat arrays the kernels run on.

All robots of one ``simulate`` call share one voxel array and one link array; a voxel knows
its robot, its material, its lattice cell and its up-to-six links in a fixed direction order
(+x, -x, +y, -y, +z, -z, Voxelyze's BondDir order), so forces can be gathered per voxel
without atomics. Voxels are numbered robot by robot in Voxelyze's raster order (x fastest,
then y, then z); links are grouped robot by robot, then by axis.

Self-collision needs, per voxel, the set of voxels within three bond hops (Voxelyze excludes
those from contact: ``CalcNearby(CollisionHorizon * 1.5)``). A path of at most three face
steps between two cells must be a shortest lattice path, so the set is a bitmask over the 62
lattice offsets of L1 length 1-3, computed here once with a small dynamic programme.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import product

import numpy as np

from ..materials import CELL_TYPES, NUM_CELL_TYPES
from .config import SimConfig

# Face directions in Voxelyze's BondDir order; a voxel is "voxel 1" of its links in the even
# (positive) slots and "voxel 2" in the odd (negative) ones.
DIRECTIONS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]])  # (dx, dy, dz)

# Lattice offsets (dx, dy, dz) with 1 <= |dx|+|dy|+|dz| <= 3: bit i of a voxel's nearby mask
# says whether the cell at NEARBY_OFFSETS[i] is a voxel within three bond hops.
NEARBY_OFFSETS = np.array(sorted((o for o in product(range(-3, 4), repeat=3) if 1 <= sum(map(abs, o)) <= 3),
                                 key=lambda o: (sum(map(abs, o)), o)), dtype=np.int64)
LANES = 4  # links per packet of the link kernel in f64 (one AVX2 register of float64)
PRECISIONS = {"f64": 4, "f32": 8}  # SimConfig.precision -> links (and voxels) per packet: one AVX2 register

NEARBY_INDEX = np.full((7, 7, 7), -1, dtype=np.int32)  # [dx+3, dy+3, dz+3] -> bit, or -1
for _i, (_dx, _dy, _dz) in enumerate(NEARBY_OFFSETS):
    NEARBY_INDEX[_dx + 3, _dy + 3, _dz + 3] = _i


@dataclass
class Batch:
    """Flat arrays for one batch of robots (numpy; the engine copies them to taichi)."""

    n_robots: int
    n_voxels: int
    n_links: int
    # per robot
    vox_start: np.ndarray  # (R,) int32, first voxel of each robot
    vox_count: np.ndarray  # (R,) int32
    surf_start: np.ndarray  # (R,) int32 into surf_list
    surf_count: np.ndarray  # (R,) int32
    dt: np.ndarray  # (R,) float64
    # per voxel
    robot: np.ndarray  # (N,) int32
    material: np.ndarray  # (N,) int32, cell type id 1-4
    cell: np.ndarray  # (N, 3) int32 lattice (x, y, z) in the robot's grid
    position: np.ndarray  # (N, 3) float64 initial centre, m
    link_slot: np.ndarray  # (N, 6) int32 link index per direction, -1 where no neighbour
    surface: np.ndarray  # (N,) int32, 1 if any face is exposed
    fixed: np.ndarray  # (N,) int32, 1 for a clamped voxel
    nearby: np.ndarray  # (N,) uint64 bitmask over NEARBY_OFFSETS
    surf_list: np.ndarray  # (S,) int32 surface voxels, robot by robot, ascending
    # per link
    link_a: np.ndarray  # (B,) int32 voxel on the negative side ("voxel 1"), -1 for padding
    link_b: np.ndarray  # (B,) int32 voxel on the positive side ("voxel 2"), -1 for padding
    link_axis: np.ndarray  # (B,) int32 0 x, 1 y, 2 z
    link_pair: np.ndarray  # (B,) int32 material pair index a_mat * 5 + b_mat
    link_robot: np.ndarray  # (B,) int32 robot of the link, -1 for padding
    # per packet of LANES links (one robot, one axis) and each robot's packets
    packet_start: np.ndarray  # (R,) int32 first packet of each robot
    packet_count: np.ndarray  # (R,) int32
    packet_robot: np.ndarray  # (B / LANES,) int32


def material_table(config: SimConfig) -> np.ndarray:
    """(5, 8) per-cell-type constants: E, density, Poisson, CTE, mu_s, mu_k, mass, inertia."""
    L = config.voxel_size
    t = np.zeros((NUM_CELL_TYPES, 8), dtype=np.float64)
    for m in CELL_TYPES:
        mass = m.density * L ** 3
        t[m.id] = (m.youngs_modulus, m.density, m.poisson_ratio, m.cte, m.static_friction,
                   m.kinetic_friction, mass, mass * L * L / 6.0)
    return t


def link_stiffness(config: SimConfig) -> np.ndarray:
    """(25,) axial stiffness E_link * L of a link between materials i and j (index i * 5 + j)."""
    mat = material_table(config)
    e1, e2 = np.meshgrid(mat[:, 0], mat[:, 0], indexing="ij")
    with np.errstate(invalid="ignore", divide="ignore"):
        e = np.where(e1 + e2 > 0, 2 * e1 * e2 / (e1 + e2), 0.0)
    return (e * config.voxel_size).ravel()


def _nearby_masks(occ: np.ndarray) -> np.ndarray:
    """Bitmask per cell of a padded occupancy batch (R, Z, Y, X) over NEARBY_OFFSETS.

    reach[o][c] is true when a face path of |o| steps through occupied cells joins c to c + o.
    """
    def shifted(a, d):  # shifted(a, d)[c] = a[c + d]; the padding keeps np.roll from wrapping voxels in
        dx, dy, dz = d
        return np.roll(a, shift=(-dz, -dy, -dx), axis=(1, 2, 3))

    reach = {(0, 0, 0): occ}
    mask = np.zeros(occ.shape, dtype=np.uint64)
    for i, o in enumerate(map(tuple, NEARBY_OFFSETS)):
        acc = np.zeros_like(occ)
        for axis in range(3):
            if o[axis] == 0:
                continue
            e = [0, 0, 0]
            e[axis] = 1 if o[axis] > 0 else -1
            rest = tuple(o[k] - e[k] for k in range(3))
            acc |= shifted(reach[rest], e)
        reach[o] = acc & occ
        mask |= reach[o].astype(np.uint64) << np.uint64(i)
    return mask


def pack(morphologies: list[np.ndarray], config: SimConfig, fixed=None, lanes: int | None = None,
         unlinked=None) -> Batch:
    """Lay out validated morphologies ``m[z, y, x]`` as one batch.

    ``fixed``: optional per-robot boolean arrays of the morphologies' shapes (or None) marking
    clamped voxels. ``lanes``: links per packet (default: that of ``config.precision``).
    ``unlinked``: optional (N, 3) booleans, per voxel (robot by robot, raster order) and axis:
    no link to its face neighbour on the positive side of that axis (a body whose links form
    as it changes, ``softregen.sim.live``; both voxels then count as surface).
    """
    LANES = lanes or PRECISIONS[config.precision]
    R = len(morphologies)
    L = config.voxel_size
    mat = material_table(config)
    k_link = link_stiffness(config)

    vox_count = np.array([int(np.count_nonzero(m)) for m in morphologies], dtype=np.int32)
    vox_start = np.zeros(R, dtype=np.int32)
    if R:
        vox_start[1:] = np.cumsum(vox_count)[:-1]
    N = int(vox_count.sum())

    # One padded occupancy grid for the whole batch, so nearby masks are a few array passes.
    pad = 3
    zmax = max((m.shape[0] for m in morphologies), default=1)
    ymax = max((m.shape[1] for m in morphologies), default=1)
    xmax = max((m.shape[2] for m in morphologies), default=1)
    grid = np.zeros((R, zmax + 2 * pad, ymax + 2 * pad, xmax + 2 * pad), dtype=np.uint8)
    for r, m in enumerate(morphologies):
        z, y, x = m.shape
        grid[r, pad:pad + z, pad:pad + y, pad:pad + x] = m
    occ = grid > 0
    r_idx, z_idx, y_idx, x_idx = np.nonzero(occ)  # C order: robot, then z, y, x -> Voxelyze raster order
    index = np.full(grid.shape, -1, dtype=np.int64)
    index[r_idx, z_idx, y_idx, x_idx] = np.arange(N)

    robot = r_idx.astype(np.int32)
    material = grid[r_idx, z_idx, y_idx, x_idx].astype(np.int32)
    cell = np.stack([x_idx - pad, y_idx - pad, z_idx - pad], axis=1).astype(np.int32)
    position = (cell.astype(np.float64) + 0.5) * L

    neighbour = np.full((N, 6), -1, dtype=np.int64)
    for d, (dx, dy, dz) in enumerate(DIRECTIONS):
        neighbour[:, d] = index[r_idx, z_idx + dz, y_idx + dy, x_idx + dx]
    if unlinked is not None:
        unlinked = np.asarray(unlinked, dtype=bool)
        if unlinked.shape != (N, 3):
            raise ValueError(f"unlinked must be ({N}, 3), got {unlinked.shape}")
        for axis in range(3):
            off = unlinked[:, axis] & (neighbour[:, 2 * axis] >= 0)
            neighbour[neighbour[off, 2 * axis], 2 * axis + 1] = -1
            neighbour[off, 2 * axis] = -1
    surface = (neighbour < 0).any(axis=1).astype(np.int32)
    clamp = np.zeros(grid.shape, dtype=bool)
    for r, f in enumerate(fixed or []):
        if f is not None:
            z, y, x = morphologies[r].shape
            clamp[r, pad:pad + z, pad:pad + y, pad:pad + x] = np.asarray(f, dtype=bool)
    fixed_vox = clamp[r_idx, z_idx, y_idx, x_idx].astype(np.int32)

    # Links grouped robot by robot and, within a robot, by axis (x, y, z; voxel order within
    # each group), each group padded with dummy links (voxels -1) to a whole number of
    # LANES-wide packets: every packet of the link kernel has one robot and one axis, and a
    # robot's packets are contiguous, so one thread can step one robot with its data in cache.
    a_all = np.concatenate([np.flatnonzero(neighbour[:, 2 * axis] >= 0) for axis in range(3)])
    b_all = np.concatenate([neighbour[neighbour[:, 2 * axis] >= 0, 2 * axis] for axis in range(3)])
    ax_all = np.concatenate([np.full(int((neighbour[:, 2 * axis] >= 0).sum()), axis) for axis in range(3)])
    group = robot[a_all].astype(np.int64) * 3 + ax_all  # (robot, axis) group of each link
    order = np.lexsort((a_all, group))
    a_all, b_all, group = a_all[order], b_all[order], group[order]
    counts = np.bincount(group, minlength=3 * R)
    padded = -(-counts // LANES) * LANES
    g_start = np.r_[0, np.cumsum(padded)[:-1]] if R else np.zeros(0, np.int64)
    c_start = np.r_[0, np.cumsum(counts)[:-1]] if R else np.zeros(0, np.int64)
    where = g_start[group] + np.arange(len(a_all)) - c_start[group]
    B = int(padded.sum())
    link_a = np.full(B, -1, dtype=np.int64)
    link_b = np.full(B, -1, dtype=np.int64)
    link_a[where], link_b[where] = a_all, b_all
    link_axis = np.repeat(np.arange(3 * R) % 3, padded)
    packet_robot = np.repeat(np.arange(3 * R) // 3, padded)[::LANES].astype(np.int32)
    per_robot = padded.reshape(R, 3).sum(axis=1) // LANES if R else np.zeros(0, np.int64)
    packet_count = per_robot.astype(np.int32)
    packet_start = (np.r_[0, np.cumsum(per_robot)[:-1]] if R else np.zeros(0)).astype(np.int32)
    real = link_a >= 0
    link_slot = np.full((N, 6), -1, dtype=np.int32)
    ids = np.arange(B)
    for axis in range(3):
        on = real & (link_axis == axis)
        link_slot[link_a[on], 2 * axis] = ids[on]  # voxel 1 of its +axis link
        link_slot[link_b[on], 2 * axis + 1] = ids[on]  # voxel 2 of its -axis link
    link_pair = np.where(real, material[link_a] * NUM_CELL_TYPES + material[link_b], 0).astype(np.int32)
    link_robot = np.where(real, robot[link_a], -1).astype(np.int32)

    nearby = _nearby_masks(occ)[r_idx, z_idx, y_idx, x_idx] if N else np.zeros(0, np.uint64)

    surf_ids = np.flatnonzero(surface).astype(np.int32)
    surf_count = np.bincount(robot[surf_ids], minlength=R).astype(np.int32) if R else np.zeros(0, np.int32)
    surf_start = np.zeros(R, dtype=np.int32)
    if R:
        surf_start[1:] = np.cumsum(surf_count)[:-1]

    # Voxelyze's stable step: dt = dt_frac / (2 pi sqrt(max k / m)) over the robot's links,
    # k = E_link * L. A robot without links uses k = E * L of its stiffest voxel (Voxelyze
    # would use E alone there, a 30x smaller step for a lone voxel; see simulate's docs).
    freq2 = np.zeros(R)
    if real.any():
        a, b = link_a[real], link_b[real]
        m_a, m_b = mat[material[a], 6], mat[material[b], 6]
        k = k_link[link_pair[real]]
        np.maximum.at(freq2, robot[a], np.maximum(k / m_a, k / m_b))
    if N:
        lone = np.zeros(R)
        np.maximum.at(lone, robot, mat[material, 0] * L / mat[material, 6])
        freq2 = np.where(freq2 > 0, freq2, lone)
    with np.errstate(divide="ignore"):
        dt = np.where(freq2 > 0, config.dt_frac / (2 * np.float64(3.1415926) * np.sqrt(freq2)), 0.0)
    if not config.dt_per_robot and (dt > 0).any():
        dt = np.where(dt > 0, dt[dt > 0].min(), 0.0)

    return Batch(
        n_robots=R, n_voxels=N, n_links=B,
        vox_start=vox_start, vox_count=vox_count, surf_start=surf_start, surf_count=surf_count, dt=dt,
        robot=robot, material=material, cell=cell, position=position, link_slot=link_slot,
        surface=surface, fixed=fixed_vox, nearby=nearby.astype(np.uint64), surf_list=surf_ids,
        link_a=link_a.astype(np.int32), link_b=link_b.astype(np.int32),
        link_axis=link_axis.astype(np.int32), link_pair=link_pair, link_robot=link_robot,
        packet_start=packet_start, packet_count=packet_count, packet_robot=packet_robot,
    )
