"""A side-view body as a network of damped springs between shared corner masses.

The model is EvoGym's (Bhatia et al., "Evolution Gym: A Large-Scale Benchmark for Evolving
Soft Robots", NeurIPS 2021), the usual one for 2D voxel robots seen from the side: each voxel
is a square whose four corners are point masses, held by springs along its four edges and its
two diagonals; a voxel shares the corners of every edge it shares with a face neighbour, so two
voxels touching only at a corner stay unjoined, as Voxelyze joins only face neighbours. A
muscle scales the rest lengths of its own springs.

Stiffness. Each voxel adds the same stiffness k = 3/8 E L to each of its six springs. In a
large block every edge then holds 3/4 E L and every diagonal 3/8 E L, the square lattice whose
plane-stress Young's modulus is E (per thickness L) and Poisson ratio 1/3 (the lattice with
diagonals half as stiff as edges is the isotropic one), against the paper's 0.35. Two voxels
on one edge are two springs in parallel, merged into one: stiffness k_a + k_b, rest length
(k_a r_a + k_b r_b) / (k_a + k_b), damping c_a + c_b. Damping: ``bond_damping`` times the
critical damping of one voxel spring between two of its corner masses, 2 sqrt(k m / 8).

Mass: each voxel's mass is shared equally by its four corners. Units inside the simulation:
lengths in voxel sizes, masses in voxel masses, time in seconds.

Time step: the fastest mode of the free lattice has omega^2 <= 2 max_i (sum_j k_ij) / m_i
(Gershgorin), the same 9 E / (rho L^2) at every corner of every body of one material; the
step is ``dt_frac`` times 2 / omega_max, the stability bound of the semi-implicit Euler step.
Half the bound is stable, but distances walked there are not yet those of a finer step (issue
27, bench/side_view_convergence.py): the default is an eighth of that half.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..materials import property_table
from ..morphology import MorphologyError, validate

VOXEL_SPRING = 3.0 / 8.0  # each of a voxel's six springs: 3/8 E L
CORNERS = ((0, 0), (1, 0), (1, 1), (0, 1))  # (dx, dy) of a voxel's corners, counter-clockwise
EDGES = ((0, 1), (1, 2), (2, 3), (3, 0))  # corner pairs along the edges...
DIAGONALS = ((0, 2), (1, 3))  # ...and across


def side_grid(m) -> np.ndarray:
    """A body as the side-view world stands it: ``g[row, col]``, row 0 on the floor.

    Takes the package's 2D bodies, flat sheets ``m[0, y, x]`` of shape (1, Y, X): their y
    rows become heights, x stays along the floor."""
    m = validate(m)
    if m.shape[0] != 1:
        raise MorphologyError(f"the side-view world takes flat sheets of shape (1, Y, X), got shape {m.shape}")
    return m[0]


@dataclass(frozen=True)
class Lattice:
    """The spring network of one body (arrays indexed by node, spring or voxel)."""

    position: np.ndarray  # (nodes, 2) rest positions, voxel sizes: x along the floor, y up
    mass: np.ndarray  # (nodes,) in voxel masses
    a: np.ndarray  # (springs,) first node of each spring
    b: np.ndarray  # (springs,) second node
    stiffness: np.ndarray  # (springs,) per voxel mass, 1/s^2
    damping: np.ndarray  # (springs,) per voxel mass, 1/s
    length: np.ndarray  # (springs,) nominal rest length, voxel sizes (1 or sqrt 2)
    share: np.ndarray  # (springs, groups) fraction of the stiffness from voxels of each CTE group
    cte: np.ndarray  # (groups,) the CTE of each group (0 first: passive)
    quads: np.ndarray  # (voxels, 4) corner nodes of each voxel, counter-clockwise from bottom left
    cell_type: np.ndarray  # (voxels,) material id of each voxel
    omega_max: float  # rad/s, the bound on the fastest mode

    @property
    def n_nodes(self) -> int:
        return len(self.mass)

    @property
    def n_voxels(self) -> int:
        return len(self.cell_type)

    def rest_length(self, scales: np.ndarray) -> np.ndarray:
        """Every spring's rest length (voxel sizes) when CTE group g has rest size ``scales[g]``."""
        return self.length * (self.share @ np.asarray(scales, dtype=np.float64))

    def time_step(self, dt_frac: float) -> float:
        return float(dt_frac * 2.0 / self.omega_max) if self.omega_max > 0 else 0.0


def _find(parent: list, i: int) -> int:
    while parent[i] != i:
        parent[i] = parent[parent[i]]
        i = parent[i]
    return i


def build(m, *, voxel_size: float = 1e-3, voxel_mass: float = 1e-3, bond_damping: float = 1.0) -> Lattice:
    """The spring network of body ``m`` (a (1, Y, X) sheet), corner masses merged across shared edges."""
    grid = side_grid(m)
    rows, cols = np.nonzero(grid)
    types = grid[rows, cols].astype(np.int64)
    n_vox = len(types)
    index = -np.ones(grid.shape, dtype=np.int64)
    index[rows, cols] = np.arange(n_vox)

    # corner slot 4 v + c; union the slots of every shared edge
    parent = list(range(4 * n_vox))
    for v, (r, c) in enumerate(zip(rows, cols)):
        if c + 1 < grid.shape[1] and index[r, c + 1] >= 0:  # right neighbour: my corners 1, 2 are its 0, 3
            w = index[r, c + 1]
            for mine, theirs in ((1, 0), (2, 3)):
                parent[_find(parent, 4 * v + mine)] = _find(parent, 4 * w + theirs)
        if r + 1 < grid.shape[0] and index[r + 1, c] >= 0:  # upper neighbour: my corners 3, 2 are its 0, 1
            w = index[r + 1, c]
            for mine, theirs in ((3, 0), (2, 1)):
                parent[_find(parent, 4 * v + mine)] = _find(parent, 4 * w + theirs)
    roots = np.array([_find(parent, s) for s in range(4 * n_vox)], dtype=np.int64)
    _, node_of_slot = np.unique(roots, return_inverse=True)  # nodes numbered in order of their first slot's root
    node_of_slot = node_of_slot.reshape(-1)
    quads = node_of_slot.reshape(n_vox, 4)
    n_nodes = int(node_of_slot.max()) + 1 if n_vox else 0

    position = np.zeros((n_nodes, 2))
    corner = np.array(CORNERS, dtype=np.float64)
    for v in range(n_vox):
        position[quads[v]] = np.array([cols[v], rows[v]], dtype=np.float64) + corner
    mass = np.zeros(n_nodes)
    np.add.at(mass, quads.reshape(-1), 0.25)

    youngs, cte_of_type = property_table("youngs_modulus"), property_table("cte")
    groups = np.unique(np.r_[0.0, cte_of_type[types]])  # 0 (passive) always present
    groups = np.r_[0.0, groups[groups != 0]]
    k_voxel = VOXEL_SPRING * youngs[types] * voxel_size / voxel_mass  # per voxel mass
    c_voxel = bond_damping * 2.0 * np.sqrt(k_voxel / 8.0)
    g_voxel = np.array([int(np.flatnonzero(groups == cte_of_type[t])[0]) for t in types], dtype=np.int64)

    springs: dict = {}  # (node, node) -> [k, c, length, per-group k]
    for v in range(n_vox):
        for pairs, length in ((EDGES, 1.0), (DIAGONALS, np.sqrt(2.0))):
            for i, j in pairs:
                key = tuple(sorted((int(quads[v, i]), int(quads[v, j]))))
                s = springs.setdefault(key, [0.0, 0.0, length, np.zeros(len(groups))])
                s[0] += k_voxel[v]
                s[1] += c_voxel[v]
                s[3][g_voxel[v]] += k_voxel[v]
    keys = sorted(springs)
    a = np.array([k[0] for k in keys], dtype=np.int64)
    b = np.array([k[1] for k in keys], dtype=np.int64)
    stiffness = np.array([springs[k][0] for k in keys], dtype=np.float64)
    damping = np.array([springs[k][1] for k in keys], dtype=np.float64)
    length = np.array([springs[k][2] for k in keys], dtype=np.float64)
    share = (np.array([springs[k][3] for k in keys], dtype=np.float64).reshape(len(keys), len(groups))
             / np.maximum(stiffness, 1e-300)[:, None]) if keys else np.zeros((0, len(groups)))

    omega_max = 0.0
    if n_nodes:
        load = np.zeros(n_nodes)
        np.add.at(load, a, stiffness)
        np.add.at(load, b, stiffness)
        omega_max = float(np.sqrt(2.0 * np.max(load / mass)))
    return Lattice(position=position, mass=mass, a=a, b=b, stiffness=stiffness, damping=damping, length=length,
                   share=share, cte=groups, quads=quads, cell_type=types.astype(np.uint8), omega_max=omega_max)
