"""One body's side-view world: its spring lattice in a pymunk space, with gravity and a floor.

pymunk (Chipmunk2D) integrates the corner masses (semi-implicit Euler), applies each spring
(``DampedSpring``: the spring force explicitly, its damping as an exact exponential decay of
the relative velocity, so damping never destabilises the step) and resolves floor contact
as an inelastic constraint with Coulomb friction. The corners carry no rotation (infinite
moment): they are points, with a small circle each to touch the floor. Every body has a space
of its own, so bodies never interact and a body's result does not depend on what else is
simulated.

Self-collision (``SideConfig.self_collision``): the corner circles never collide with each
other; instead, at the start of every step, a corner mass found inside a voxel it is not a
corner of (two voxels joined at a corner only, or a body folding onto itself) is pushed out
through the voxel's nearest edge by a damped penalty spring, ``self_contact``: force k d
along the edge's outward normal (d: the depth) less c times the closing speed, on the corner,
and the opposite force on the edge's two ends, shared as the corner's projection splits the
edge, so the body's momentum is kept. k is the stiffness of one spring of the body's softest
voxel, c that spring's damping, so the contact is no stiffer than the lattice and the step
stays stable.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
from numba import njit
from pymunk import batch

from .config import SideConfig
from .lattice import Lattice

FLOOR_HALF_LENGTH = 1e6  # voxel sizes: the floor is a segment far longer than any run
CHECK_EVERY = 256  # steps between checks for divergence
SLOP = 1e-3  # voxel sizes of floor penetration the contact solver leaves alone
VOXEL_CONTACT = 1.0  # self-contact stiffness, in springs of the body's softest voxel


def actuation(t: float, config: SideConfig) -> float:
    """The muscles' temperature at time ``t``: 0 before the settle time, then amp sin(2 pi t / T)."""
    if not config.actuation_enabled or t < config.settle_time:
        return 0.0
    return config.temp_amplitude * math.sin(2.0 * math.pi * t / config.temp_period)


def scales(temperature: float, lattice: Lattice, config: SideConfig) -> np.ndarray:
    """Rest size of each CTE group at ``temperature``, clipped to [min_scale, max_scale]."""
    return np.clip(1.0 + lattice.cte * temperature, config.min_scale, config.max_scale)


@njit(cache=True)
def _tension_forces(position, a, b, tension, contraction, force):
    """Adds to ``force[i]`` the sum over muscle springs at corner i of k r (1 - s), along the
    spring towards its other end. ``position``: (corners, 2)."""
    for s in range(len(a)):
        pull = 0.0
        for g in range(len(contraction)):
            pull += tension[s, g] * contraction[g]
        i, j = a[s], b[s]
        dx = position[j, 0] - position[i, 0]
        dy = position[j, 1] - position[i, 1]
        pull /= np.sqrt(dx * dx + dy * dy)
        force[i, 0] += pull * dx
        force[i, 1] += pull * dy
        force[j, 0] -= pull * dx
        force[j, 1] -= pull * dy


@njit(cache=True)
def self_contact(position, velocity, quads, stiffness, damping, force):
    """Adds to ``force`` the penalty forces that push every corner out of each voxel it is
    inside but no corner of (see the module's doc); returns the deepest penetration, in voxel
    sizes. ``position``, ``velocity``: (corners, 2); ``quads``: (voxels, 4) counter-clockwise."""
    deepest = 0.0
    n_vox = quads.shape[0]
    lo = np.empty((n_vox, 2))
    hi = np.empty((n_vox, 2))
    for v in range(n_vox):
        for d in range(2):
            lo[v, d] = min(position[quads[v, 0], d], position[quads[v, 1], d], position[quads[v, 2], d],
                           position[quads[v, 3], d])
            hi[v, d] = max(position[quads[v, 0], d], position[quads[v, 1], d], position[quads[v, 2], d],
                           position[quads[v, 3], d])
    for p in range(position.shape[0]):
        px, py = position[p, 0], position[p, 1]
        for v in range(n_vox):
            if px <= lo[v, 0] or px >= hi[v, 0] or py <= lo[v, 1] or py >= hi[v, 1]:
                continue
            if quads[v, 0] == p or quads[v, 1] == p or quads[v, 2] == p or quads[v, 3] == p:
                continue
            depth, edge = np.inf, -1
            for e in range(4):  # inside: on the left of every edge; the depth: the distance to the nearest
                i, j = quads[v, e], quads[v, (e + 1) % 4]
                ex, ey = position[j, 0] - position[i, 0], position[j, 1] - position[i, 1]
                length = np.sqrt(ex * ex + ey * ey)
                d = (ex * (py - position[i, 1]) - ey * (px - position[i, 0])) / length
                if d <= 0.0:
                    edge = -2
                    break
                if d < depth:
                    depth, edge = d, e
            if edge < 0:
                continue
            i, j = quads[v, edge], quads[v, (edge + 1) % 4]
            ex, ey = position[j, 0] - position[i, 0], position[j, 1] - position[i, 1]
            length2 = ex * ex + ey * ey
            u = ((px - position[i, 0]) * ex + (py - position[i, 1]) * ey) / length2
            u = min(max(u, 0.0), 1.0)
            length = np.sqrt(length2)
            nx, ny = ey / length, -ex / length  # outward: the right of a counter-clockwise edge
            closing = ((velocity[p, 0] - (1 - u) * velocity[i, 0] - u * velocity[j, 0]) * nx
                       + (velocity[p, 1] - (1 - u) * velocity[i, 1] - u * velocity[j, 1]) * ny)
            push = stiffness * depth - damping * closing
            force[p, 0] += push * nx
            force[p, 1] += push * ny
            force[i, 0] -= (1 - u) * push * nx
            force[i, 1] -= (1 - u) * push * ny
            force[j, 0] -= u * push * nx
            force[j, 1] -= u * push * ny
            deepest = max(deepest, depth)
    return deepest


class World:
    """A body's pymunk space and its clock; ``step(n)`` advances it, the rest read its state."""

    def __init__(self, lattice: Lattice, config: SideConfig):
        self.lattice, self.config = lattice, config
        self.dt = lattice.time_step(config.dt_frac)
        self.t, self.steps = 0.0, 0
        self.space = space = pymunk.Space()
        space.gravity = (0.0, config.gravity / config.voxel_size if config.gravity_enabled else 0.0)
        space.collision_slop = SLOP
        r = config.node_radius
        if config.floor_enabled:
            floor = pymunk.Segment(space.static_body, (-FLOOR_HALF_LENGTH, 0.0), (FLOOR_HALF_LENGTH, 0.0), 0.0)
            floor.friction = 1.0  # Chipmunk multiplies the two shapes' coefficients
            space.add(floor)
        self.nodes = []
        own = pymunk.ShapeFilter(group=1)  # one group: a body's corners never collide with each other
        for (x, y), m in zip(lattice.position, lattice.mass):
            body = pymunk.Body(float(m), math.inf)
            body.position = (float(x), float(y) + r)  # the circle's bottom on the corner's height
            shape = pymunk.Circle(body, r)
            shape.friction, shape.filter = config.friction, own
            space.add(body, shape)
            self.nodes.append(body)
        self.springs = []
        for i, j, k, c, rest in zip(lattice.a, lattice.b, lattice.stiffness, lattice.damping, lattice.length):
            spring = pymunk.DampedSpring(self.nodes[i], self.nodes[j], (0, 0), (0, 0), float(rest), float(k), float(c))
            space.add(spring)
            self.springs.append(spring)
        space.iterations = config.solver_iterations
        # a muscle's spring at rest length r s pulls with k (l - r s) = k (l - r) + k r (1 - s):
        # the springs stay at r, and the second term, the muscles' tension, is added as a force
        self._tension = (lattice.stiffness * lattice.length)[:, None] * lattice.share[:, 1:]  # (springs, muscle groups)
        muscle = np.flatnonzero(self._tension.any(axis=1))
        self._n_muscle, self._tension = len(muscle), np.ascontiguousarray(self._tension[muscle])
        self._a, self._b = lattice.a[muscle].copy(), lattice.b[muscle].copy()
        self._cte = [float(c) for c in lattice.cte[1:]]
        self._collide = bool(config.self_collision and lattice.n_voxels > 1)
        # the contact spring: one spring of the body's softest voxel (lattice: the same stiffness per voxel spring)
        voxel_k = lattice.stiffness.min() if len(lattice.stiffness) else 0.0
        self._contact_k = float(VOXEL_CONTACT * voxel_k)
        self._contact_c = float(config.bond_damping * 2.0 * math.sqrt(self._contact_k / 8.0))
        self.penetration = 0.0  # the deepest self-penetration seen at a step's start, voxel sizes
        self._force = np.zeros((len(self.nodes) + 1, 2))  # the static body comes last in pymunk's order
        self._force_buffer = batch.Buffer()
        self._force_buffer.set_float_buf(self._force)
        self._buffer = batch.Buffer()

    # --- stepping ------------------------------------------------------------------------------
    def _internal_forces(self):
        """The muscles' tension and the self-contact at this step's start, as forces on the corners."""
        contraction = None
        if self._n_muscle:
            temperature = actuation(self.t, self.config)
            lo, hi = self.config.min_scale, self.config.max_scale
            contraction = [1.0 - min(max(1.0 + c * temperature, lo), hi) for c in self._cte]
            if not any(contraction):
                contraction = None
        if contraction is None and not self._collide:
            return
        buf = self._buffer
        buf.clear()
        batch.get_space_bodies(self.space, batch.BodyFields.POSITION | batch.BodyFields.VELOCITY, buf)
        data = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)[: len(self.nodes)]  # the static body last
        pos, vel = data[:, :2], data[:, 2:]
        self._force[:] = 0.0
        if contraction is not None:
            _tension_forces(pos, self._a, self._b, self._tension, np.array(contraction), self._force)
        if self._collide:
            depth = self_contact(pos, vel, self.lattice.quads, self._contact_k, self._contact_c, self._force)
            self.penetration = max(self.penetration, depth)
        batch.set_space_bodies(self.space, batch.BodyFields.FORCE, self._force_buffer)

    def step(self, n: int = 1):
        """Take ``n`` steps, the muscles' tension and the self-contact taken at the start of each."""
        space, dt = self.space, self.dt
        for _ in range(n):
            self._internal_forces()
            space.step(dt)
            self.steps += 1
            self.t = self.steps * dt

    # --- state ---------------------------------------------------------------------------------
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Corner positions (the floor at y = 0, voxel sizes) and velocities (voxel sizes / s)."""
        buf = self._buffer
        buf.clear()
        batch.get_space_bodies(self.space, batch.BodyFields.POSITION | batch.BodyFields.VELOCITY, buf)
        data = np.frombuffer(buf.float_buf(), dtype=np.float64).reshape(-1, 4)[: len(self.nodes)]  # the static body last
        pos = data[:, :2].copy()
        pos[:, 1] -= self.config.node_radius
        return pos, data[:, 2:].copy()

    def centre_of_mass(self) -> np.ndarray:
        pos, _ = self.state()
        m = self.lattice.mass
        return (pos * m[:, None]).sum(axis=0) / m.sum()

    def spring_lengths(self, pos: np.ndarray | None = None) -> np.ndarray:
        pos = self.state()[0] if pos is None else pos
        d = pos[self.lattice.b] - pos[self.lattice.a]
        return np.hypot(d[:, 0], d[:, 1])

    def diverged(self) -> bool:
        """Non-finite state, or a spring stretched past ``divergence_strain`` rest lengths."""
        pos, vel = self.state()
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            return True
        return bool(len(self.springs) and (self.spring_lengths(pos) > self.config.divergence_strain * self.lattice.length).any())

    def energy(self) -> float:
        """The energy the step conserves without damping, contact or actuation, in voxel masses x
        (voxel sizes / s)^2: kinetic + gravitational + spring energy (springs at their nominal
        rest lengths), less dt/2 v . F(x) (F: gravity and the springs). pymunk moves the corners
        with the old velocities before it updates them, and that semi-implicit Euler step keeps
        this sum, not the plain energy, which it raises by m g^2 dt^2 / 2 a step in free fall."""
        pos, vel = self.state()
        m, lat = self.lattice.mass, self.lattice
        g = self.space.gravity[1]
        force = np.zeros_like(pos)
        force[:, 1] = m * g
        d = pos[lat.b] - pos[lat.a]
        length = np.hypot(d[:, 0], d[:, 1])
        pull = lat.stiffness * (length - lat.length) / np.where(length > 0, length, 1.0)
        for axis in (0, 1):
            force[:, axis] += np.bincount(lat.a, pull * d[:, axis], len(m)) - np.bincount(lat.b, pull * d[:, axis], len(m))
        kinetic = 0.5 * float((m * (vel ** 2).sum(axis=1)).sum())
        potential = -g * float((m * (pos[:, 1] + self.config.node_radius)).sum())
        elastic = 0.5 * float((lat.stiffness * (length - lat.length) ** 2).sum())
        return kinetic + potential + elastic - 0.5 * self.dt * float((vel * force).sum())

    def floor_force(self) -> float:
        """Upward force of the floor on the body over the last step, in voxel masses x voxel sizes / s^2."""
        total = [0.0]

        for body in self.nodes:
            def add(arbiter, body=body):  # the impulse on the first shape's body: flip it if that is the floor
                sign = 1.0 if arbiter.shapes[0].body is body else -1.0
                total[0] += sign * arbiter.total_impulse[1]

            body.each_arbiter(add)
        return total[0] / self.dt if self.dt else 0.0
