"""Bodies that change while they are simulated: voxels removed and added in mid-run (issue 29).

    live = LiveSim([body], SimConfig.paper_3d(sim_time=1.5))
    live.run(300)                       # physics steps, as simulate takes them
    live.edit([regrown_body])           # voxels gone, added or changed in type, in mid-stride
    live.run(300) ...

The mechanism is a hand-on between segments of steps: the engine runs a segment with the
kernels ``simulate`` uses, unchanged; an edit reads the whole state back (every voxel's pose
and momenta, every link's last link-frame values and formula flag, each robot's clock and
bookkeeping), lays the new bodies out as ``simulate`` would, maps the state onto them by
lattice cell, places the new voxels, and loads it all into the engine again
(``Engine.set_state``). The alternative, voxel slots with an active flag inside the step
kernels, would put a test in the innermost loops of every simulation the package runs; the
hand-on leaves them as they are, so a body that never changes steps bit for bit as in
``simulate``, at its speed (``bench/walk_regrow_speed.py``: 0.98x in segments of one actuation
cycle, 1.08x in quarter-cycle segments, the cost of handing back to Python so often), and the
cost of a change is paid only when a body changes.

What an edit does, as Voxelyze does when a voxel is added to or taken from a running
simulation:

- a removed voxel takes its links with it; every other voxel keeps its state;
- a voxel whose type changes keeps its pose and momenta; its links take the new materials;
- a new voxel is placed where the lattice puts it relative to its already-placed face
  neighbours, at their current poses: each neighbour n predicts the centre
  p_n + R(q_n) (-d) (s_n + s) / 2 for the face direction d from the new voxel to n (the rest
  length of the link between them, s the new voxel's rest size at the current actuation), and
  the new voxel takes the mean of the predictions, the neighbours' mean orientation, and the
  velocity of a point carried rigidly by each of them (v_n + w_n x (p - p_n), averaged) with
  their mean spin: at rest relative to them, so the body's momentum per unit mass does not
  change (a voxel that would start inside the floor is lifted onto it). New voxels are placed one at a time, the one with the most placed face neighbours
  first, so that a link between two new voxels is fitted when its second end is placed; a
  voxel joined to none (a lone cell) is placed from its nearest placed voxel on the lattice
  the same way;
- a new link forms only where its two voxels, as placed, are within JOIN_STRAIN (15 %, the
  strain a contracting muscle makes) of the link's rest length; where neighbours' predictions
  disagree by more than that (a gap that opened across the lattice as parts of the body
  moved apart) the voxel goes with the largest group of neighbours that agree, and its links
  to the others wait until their voxels come within JOIN_STRAIN (checked at every edit);
- a new link starts in the small-angle formula with its last link-frame values taken from
  the current poses (no damping kick from a velocity it never had);
- the self-collision lists are rebuilt; each robot keeps its time step (the smaller of its
  first body's and its current one's, so that a stiffer body never steps past its stable step).

A ``LiveSim`` holds an engine of its own while it lives, with room for every robot's whole
grid, so other ``simulate`` calls (and other LiveSims) in the same process neither disturb it
nor are disturbed; engines go back to a pool for later LiveSims, so that their kernels
compile once per process.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np

from ..morphology import MorphologyError, validate_batch
from .config import SimConfig
from .layout import DIRECTIONS, Batch, material_table, pack


@dataclass
class Edit:
    """What one ``LiveSim.edit`` did to one robot."""

    removed: int  # voxels taken away
    added: int  # voxels placed
    retyped: int  # voxels whose type changed
    new_links: int  # links made
    max_link_strain: float  # largest |length / rest length - 1| of the links made, as made (0 if none)
    waiting_links: int = 0  # face neighbours not (yet) linked: too far from rest length when placed


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors v (..., 3) by unit quaternions q (..., 4) = (w, x, y, z)."""
    w, u = q[..., :1], q[..., 1:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


_FREE: dict = {}  # capacity -> engines no LiveSim holds (each LiveSim holds one of its own while it lives)
JOIN_STRAIN = 0.15  # a link forms only when its voxels are within 15 % of its rest length (muscles strain 14 %)
RELAX_SWEEPS = 10  # sweeps that share out the misfit of new voxels closing loops of new links


def _fit_lengths(p0: np.ndarray, centres: np.ndarray, rest: np.ndarray, iterations: int = 8) -> np.ndarray:
    """A point near ``p0`` whose distances to ``centres`` are ``rest``: Gauss-Newton on the
    length misfits, with a weak pull (0.1 of a misfit's weight) back to p0 that keeps every
    step small and the answer unique where the lengths leave the point free to slide. A step
    that does not lower the misfit ends the fit."""
    pull = 0.1
    p = p0.copy()

    def cost(x):
        return np.sum((np.linalg.norm(x - centres, axis=1) - rest) ** 2) + pull ** 2 * np.sum((x - p0) ** 2)

    best = cost(p)
    for _ in range(iterations):
        gap = p - centres
        dist = np.linalg.norm(gap, axis=1)
        if (dist <= 1e-9 * rest).any():
            break
        jac = np.vstack([gap / dist[:, None], pull * np.eye(3)])
        res = np.concatenate([dist - rest, pull * (p - p0)])
        q = p - np.linalg.lstsq(jac, res, rcond=None)[0]
        c = cost(q)
        if not c < best:
            break
        p, best = q, c
    return p


def _link_keys(b: Batch, keys: np.ndarray) -> np.ndarray:
    """One int64 per link slot of ``b``: its voxel 1's key * 3 + axis; -1 for padding."""
    real = b.link_a >= 0
    k = np.full(b.n_links, -1, np.int64)
    k[real] = keys[b.link_a[real]] * 3 + b.link_axis[real]
    return k


def _strain(b: Batch, v: np.ndarray, links: np.ndarray) -> np.ndarray:
    """|length / rest length - 1| of the given links of ``b`` at voxel state ``v``."""
    a, c = b.link_a[links], b.link_b[links]
    length = np.linalg.norm(v[c, :3] - v[a, :3], axis=1)
    return np.abs(length / (0.5 * (v[a, 7] + v[c, 7])) - 1.0)


def _keys(robot: np.ndarray, cell: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """One int64 per voxel: robot, then z, y, x of its lattice cell (raster order, sorted as pack lays voxels)."""
    x, y, z = cell[:, 0].astype(np.int64), cell[:, 1].astype(np.int64), cell[:, 2].astype(np.int64)
    Z, Y, X = (int(s) for s in shape)
    return ((robot.astype(np.int64) * Z + z) * Y + y) * X + x


class LiveSim:
    """A batch of robots simulated in segments, whose bodies may change between segments.

    The state lives in the engine's fields (taichi); ``run`` advances it, ``edit`` changes the
    bodies, and ``centre_of_mass``, ``time``, ``positions`` and ``state`` read it. Bodies keep
    their grid shapes (a cell is a place on the robot's lattice for the whole run).
    """

    def __init__(self, morphologies, config: SimConfig | None = None, *, driver: str | None = None):
        from .api import DRIVERS, _STATE, capacity, init_taichi

        init_taichi()  # before taichi is imported: it keeps stdout clean
        from .kernels import Engine, load

        self.config = config or SimConfig.paper_3d()
        if driver is not None and driver not in DRIVERS:
            raise ValueError(f"driver={driver!r}; use one of {DRIVERS} or None")
        self.bodies = [m.copy() for m in validate_batch(morphologies)]
        if not self.bodies:
            raise MorphologyError("LiveSim needs at least one body")
        self.shapes = [m.shape for m in self.bodies]
        self.grid = np.max(np.array(self.shapes), axis=0)  # (Z, Y, X) for the cell keys
        self.wide = (driver or ("robot" if _STATE["arch"] == "cpu" else "batch")) == "batch"
        self.batch = pack(self.bodies, self.config)
        if not self.batch.n_voxels:
            raise MorphologyError("LiveSim needs at least one voxel")
        self.dt = self.batch.dt.copy()
        whole = sum(int(np.prod(s)) for s in self.shapes)  # room for every grid full
        key = capacity(len(self.bodies), whole, self.config.precision)
        free = _FREE.setdefault(key, [])
        self.engine = free.pop() if free else Engine(*key[1:], precision=key[0])
        weakref.finalize(self, free.append, self.engine)  # back to the pool when this LiveSim is gone
        self._load = load
        load(self.engine, self.batch, self.config)
        compiled = self.engine.__dict__.setdefault("compiled", set())
        if self.wide not in compiled:  # compile the stepping kernel now, not in the first segment
            if self.wide:  # one step, then the batch again from the start
                self.engine.step()
                load(self.engine, self.batch, self.config)
            else:
                self.engine.run(0)
            compiled.add(self.wide)
        self.pending: set = set()  # keys (voxel 1's key * 3 + axis) of links waiting to form
        self._mass = material_table(self.config)[:, 6]
        self._inertia = material_table(self.config)[:, 7]

    # -- stepping and reading -------------------------------------------------------------------

    def run(self, steps: int) -> None:
        """Up to ``steps`` steps of every active robot (a robot stops at sim_time or divergence)."""
        if steps < 0:
            raise ValueError(f"steps must be >= 0, got {steps}")
        if self.wide:
            for _ in range(steps):
                self.engine.step()
        else:
            self.engine.run(int(steps))

    @property
    def n_robots(self) -> int:
        return len(self.bodies)

    def time(self) -> np.ndarray:
        """(R,) each robot's simulated time, s."""
        return self.engine.r_t.to_numpy()[: self.n_robots].copy()

    def steps(self) -> np.ndarray:
        return self.engine.r_steps.to_numpy()[: self.n_robots].astype(np.int64)

    def active(self) -> np.ndarray:
        return self.engine.r_active.to_numpy()[: self.n_robots].astype(bool)

    def diverged(self) -> np.ndarray:
        return self.engine.r_diverged.to_numpy()[: self.n_robots].astype(bool)

    def centre_of_mass(self) -> np.ndarray:
        """(R, 3) each robot's centre of mass, m (after the last step or edit)."""
        return self.engine.r_cm.to_numpy()[: self.n_robots].copy()

    def _voxel_state(self) -> np.ndarray:
        """(N, 14) position, quaternion, rest size, linear and angular momentum of every voxel now."""
        b = self.batch
        pose = self.engine.pose.to_numpy()
        current = self.engine.r_steps.to_numpy()[b.robot] & 1
        out = np.empty((b.n_voxels, 14))
        out[:, :8] = pose[current, np.arange(b.n_voxels)]
        out[:, 8:11] = self.engine.linmom.to_numpy()[: b.n_voxels]
        out[:, 11:14] = self.engine.angmom.to_numpy()[: b.n_voxels]
        return out

    def positions(self) -> list[np.ndarray]:
        """Per robot, its voxels' centres (n, 3) in voxel lengths, in the raster order of its body."""
        b = self.batch
        pos = self._voxel_state()[:, :3] / self.config.voxel_size
        return [pos[s:s + n] for s, n in zip(b.vox_start, b.vox_count)]

    def orientations(self) -> list[np.ndarray]:
        """Per robot, its voxels' orientations (n, 4), quaternions (w, x, y, z), in raster order."""
        b = self.batch
        q = self._voxel_state()[:, 3:7]
        return [q[s:s + n] for s, n in zip(b.vox_start, b.vox_count)]

    def velocities(self) -> list[np.ndarray]:
        """Per robot, its voxels' velocities (n, 3), m/s, in the raster order of its body."""
        b = self.batch
        v = self._voxel_state()[:, 8:11] / self._mass[b.material][:, None]
        return [v[s:s + n] for s, n in zip(b.vox_start, b.vox_count)]

    def state(self) -> dict:
        """The whole state as numpy arrays: what ``edit`` hands on (for tests and checks)."""
        e, b = self.engine, self.batch
        W = e.W
        R = self.n_robots
        last = e.l_last.to_numpy()[: b.n_links // W].transpose(0, 2, 1).reshape(-1, 9)
        return {
            "voxel": self._voxel_state(), "link_last": last, "link_small": e.l_small.to_numpy()[: b.n_links].copy(),
            "t": e.r_t.to_numpy()[:R].copy(), "ini_cm": e.r_ini_cm.to_numpy()[:R].copy(),
            "maxvel": e.r_maxvel.to_numpy()[:R].copy(), "rest": e.r_rest.to_numpy()[:R].copy(),
            "steps": e.r_steps.to_numpy()[:R].copy(), "active": e.r_active.to_numpy()[:R].copy(),
            "diverged": e.r_diverged.to_numpy()[:R].copy(), "cm_init": e.r_cm_init.to_numpy()[:R].copy(),
            "overflow": e.r_overflow.to_numpy()[:R].copy(), "act": e.r_act.to_numpy()[:R].copy(),
            "cm": e.r_cm.to_numpy()[:R].copy(), "maxdisp": e.r_maxdisp.to_numpy()[:R].copy(),
            "ncand": e.v_ncand.to_numpy()[: b.n_voxels].copy(), "cand": e.v_cand.to_numpy()[: b.n_voxels].copy(),
        }

    # -- changing the bodies ----------------------------------------------------------------------

    def edit(self, morphologies, *, force: bool = False) -> list[Edit]:
        """Change the bodies to ``morphologies`` (one per robot, each of its robot's grid shape)
        and hand the state on (see the module's docs). Robots whose body is unchanged keep
        their whole state and step on exactly as before (a waiting link that can now form
        counts as a change); if nothing changes, nothing is reloaded, unless ``force``: then
        the state is handed on all the same, and every robot's contact lists are rebuilt (the
        check that a hand-on loses nothing)."""
        if (not force and not self.pending and len(morphologies) == self.n_robots
                and all(isinstance(m, np.ndarray) and m.dtype == b.dtype and np.array_equal(m, b)
                        for m, b in zip(morphologies, self.bodies))):
            return [Edit(0, 0, 0, 0, 0.0) for _ in self.bodies]  # the same bodies: nothing to do
        new = validate_batch(morphologies)
        if len(new) != self.n_robots:
            raise MorphologyError(f"edit got {len(new)} bodies for {self.n_robots} robots")
        for i, (m, s) in enumerate(zip(new, self.shapes)):
            if m.shape != s:
                raise MorphologyError(f"edit: body {i} has shape {m.shape}, its robot's grid is {s}")
        changed = np.array([not np.array_equal(a, b) for a, b in zip(self.bodies, new)])
        old_b = self.batch
        old_keys = _keys(old_b.robot, old_b.cell, self.grid)
        if not changed.any() and not force and not self.pending:
            return [Edit(0, 0, 0, 0, 0.0) for _ in new]
        st = self.state()
        if not changed.any() and not force:
            # the same bodies: does a waiting link meet its rest length now?
            ready = self._joinable(self.pending, old_keys, st["voxel"])
            if not ready:
                return [Edit(0, 0, 0, 0, 0.0, waiting_links=n) for n in self.waiting_links()]
            changed[np.unique(np.array(sorted(ready)) // 3 // self._cells)] = True

        # the new voxels in pack's order (robot by robot, raster), their keys and the state of
        # those already there
        cells = [np.argwhere(m > 0) for m in new]  # (z, y, x)
        robot = np.concatenate([np.full(len(c), r) for r, c in enumerate(cells)]).astype(np.int64)
        zyx = np.concatenate(cells) if len(robot) else np.zeros((0, 3), np.int64)
        new_keys = _keys(robot, zyx[:, ::-1], self.grid)
        src = np.minimum(np.searchsorted(old_keys, new_keys), max(len(old_keys) - 1, 0))
        kept = old_keys[src] == new_keys if len(old_keys) else np.zeros(len(new_keys), bool)
        # links waiting to form: only between voxels both still there
        pending = {k for k in self.pending if self._link_present(k, new_keys)}

        nb = pack(new, self.config, unlinked=self._unlinked(pending, new_keys))
        v = np.zeros((nb.n_voxels, 14))
        v[kept] = st["voxel"][src[kept]]
        self._place(nb, v, kept, st["act"])
        # a new link forms where its voxels, as placed, are within JOIN_STRAIN of its rest
        # length; the others wait (``pending``) until the voxels come close enough
        old_lk = _link_keys(old_b, old_keys)
        new_lk = _link_keys(nb, new_keys)
        fresh = (new_lk >= 0) & ~np.isin(new_lk, old_lk)
        strain = _strain(nb, v, np.flatnonzero(fresh))
        wait = set(new_lk[fresh][strain > JOIN_STRAIN].tolist())
        join = self._joinable(pending, new_keys, v)
        if wait or join:
            pending = (pending | wait) - join
            nb = pack(new, self.config, unlinked=self._unlinked(pending, new_keys))
            new_lk = _link_keys(nb, new_keys)
        self.pending = pending
        # each robot keeps its step unless its new body needs a shorter one
        nb.dt = np.where(nb.dt > 0, np.minimum(self.dt, np.where(nb.dt > 0, nb.dt, np.inf)), self.dt)
        self.dt = nb.dt.copy()

        order = np.argsort(old_lk)
        pos = np.minimum(np.searchsorted(old_lk[order], new_lk), max(len(order) - 1, 0))
        real = new_lk >= 0
        found = real & (old_lk[order][pos] == new_lk) if len(order) else np.zeros(nb.n_links, bool)
        lf = np.zeros((nb.n_links, 9))
        li = np.zeros((nb.n_links, 2), np.int32)
        li[:, 0] = 1  # the small-angle formula (padding too, as a fresh load has it)
        srcl = order[pos[found]]
        lf[found] = st["link_last"][srcl]
        li[found, 0] = st["link_small"][srcl]
        li[real & ~found, 1] = 1  # fresh links take their last values from the poses

        R = self.n_robots
        counts = np.bincount(nb.robot, minlength=R)
        moved = (changed | force).astype(np.int32)  # robots whose contact lists are rebuilt
        r_f = np.stack([st["t"], *st["ini_cm"].T, *st["cm"].T, st["maxvel"], st["rest"], st["maxdisp"], st["act"]], 1)
        r_i = np.stack([st["steps"], st["active"] * (counts > 0), st["diverged"], st["cm_init"], st["overflow"],
                        moved], 1).astype(np.int32)
        # an unchanged robot's voxels keep their order: its contact partners only shift by the
        # change of its first voxel's index
        v_c = np.zeros((nb.n_voxels, 1 + st["cand"].shape[1]), np.int32)
        for r in np.flatnonzero(moved == 0):
            s_old, s_new, n = old_b.vox_start[r], nb.vox_start[r], nb.vox_count[r]
            nc = st["ncand"][s_old:s_old + n]
            v_c[s_new:s_new + n, 0] = nc
            cand = st["cand"][s_old:s_old + n] + (s_new - s_old)
            v_c[s_new:s_new + n, 1:] = np.where(np.arange(cand.shape[1])[None] < nc[:, None], cand, 0)
        e = self.engine
        pad = lambda a, n: np.concatenate([a, np.zeros((n - len(a),) + a.shape[1:], a.dtype)])  # noqa: E731
        real_t = np.float64 if e.precision == "f64" else np.float32
        self._load(e, nb, self.config)
        e.set_state(pad(r_f, e.cap_robots), pad(r_i, e.cap_robots), pad(v.astype(real_t), e.cap_voxels),
                    pad(v_c, e.cap_voxels), pad(lf.astype(real_t), e.cap_links), pad(li, e.cap_links))

        report = []
        waiting = self.waiting_links()
        made = np.flatnonzero(real & ~found)
        made_strain = _strain(nb, v, made)
        for r in range(R):
            n_old, n_new = int((old_b.robot == r).sum()), int((nb.robot == r).sum())
            both = kept & (nb.robot == r)
            retyped = int(np.sum(old_b.material[src[both]] != nb.material[both]))
            mine = nb.link_robot[made] == r
            report.append(Edit(removed=n_old - int(both.sum()), added=n_new - int(both.sum()), retyped=retyped,
                               new_links=int(mine.sum()),
                               max_link_strain=float(made_strain[mine].max()) if mine.any() else 0.0,
                               waiting_links=waiting[r]))
        self.batch, self.bodies = nb, [m.copy() for m in new]
        return report

    # -- links that wait to form ------------------------------------------------------------------

    def waiting_links(self) -> list[int]:
        """Per robot, the face neighbours not linked (yet): too far from rest length when placed."""
        return np.bincount([k // 3 // self._cells for k in self.pending], minlength=self.n_robots).tolist()

    @property
    def _cells(self) -> int:
        return int(np.prod(self.grid))

    def _partner(self, key: int) -> int:
        """The key of the voxel on the positive side of link ``key`` (voxel key * 3 + axis)."""
        vox, axis = divmod(int(key), 3)
        Z, Y, X = (int(s) for s in self.grid)
        return vox + (1, X, X * Y)[axis]

    def _link_present(self, key: int, keys: np.ndarray) -> bool:
        i = np.searchsorted(keys, [key // 3, self._partner(key)])
        return bool(np.all(i < len(keys)) and keys[min(i[0], len(keys) - 1)] == key // 3
                    and keys[min(i[1], len(keys) - 1)] == self._partner(key))

    def _unlinked(self, pending, keys: np.ndarray) -> np.ndarray:
        out = np.zeros((len(keys), 3), bool)
        for k in pending:
            out[np.searchsorted(keys, k // 3), k % 3] = True
        return out

    def _joinable(self, pending, keys: np.ndarray, v: np.ndarray) -> set:
        """The waiting links whose voxels (state ``v``, indexed like ``keys``) are now within
        JOIN_STRAIN of the link's rest length."""
        out = set()
        for k in pending:
            a, b = np.searchsorted(keys, [k // 3, self._partner(k)])
            length = np.linalg.norm(v[b, :3] - v[a, :3])
            if abs(length / (0.5 * (v[a, 7] + v[b, 7])) - 1.0) <= JOIN_STRAIN:
                out.add(k)
        return out

    # -- placing new voxels -------------------------------------------------------------------------

    def _place(self, nb: Batch, v: np.ndarray, placed: np.ndarray, act: np.ndarray) -> None:
        """Fill ``v`` for the voxels of ``nb`` not yet ``placed`` (see the module's docs)."""
        cfg, L = self.config, self.config.voxel_size
        placed = placed.copy()
        if placed.all():
            return
        cte = material_table(cfg)[:, 3]
        mass, inertia = self._mass[nb.material], self._inertia[nb.material]
        inv_i = np.where(inertia > 0, 1.0 / np.where(inertia > 0, inertia, 1.0), 0.0)
        # the rest size each new voxel has now: Voxelyze's CTE * T(t) (``act``, 0 before the
        # settle time or without actuation), within [min, max] x nominal
        scale = L * np.clip(1.0 + act[nb.robot] * cte[nb.material], cfg.min_scale, cfg.max_scale)
        neighbour = np.full((nb.n_voxels, 6), -1, np.int64)  # voxel index per face direction
        for d in range(6):
            slot = nb.link_slot[:, d]
            has = slot >= 0
            other = np.where(d % 2 == 0, nb.link_b, nb.link_a)[slot[has]]
            neighbour[has, d] = other
        count = np.array([sum(n >= 0 and placed[n] for n in row) for row in neighbour])
        order, joined = [], {}
        while not placed.all():
            # one voxel at a time, the one with the most placed face neighbours first (ties: raster
            # order), so that every link between two new voxels is fitted when its second end is placed
            todo = np.flatnonzero(~placed)
            i = int(todo[np.argmax(count[todo])])
            if count[i] > 0:
                joined[i] = self._place_one(i, [(n, -DIRECTIONS[d]) for d, n in enumerate(neighbour[i])
                                                if n >= 0 and placed[n]], v, scale, mass, inv_i, face=True)
            else:  # joined to no placed voxel: from the nearest placed one of its robot
                same = np.flatnonzero(placed & (nb.robot == nb.robot[i]))
                if not len(same):  # nothing of the robot placed: its lattice position, at rest
                    v[i, :3] = (nb.cell[i] + 0.5) * L
                    v[i, 3:7] = (1.0, 0.0, 0.0, 0.0)
                    v[i, 7] = scale[i]
                    v[i, 8:] = 0.0
                else:
                    gap = np.abs(nb.cell[same] - nb.cell[i]).sum(1)
                    n = same[np.argmin(gap)]
                    self._place_one(i, [(n, nb.cell[i] - nb.cell[n])], v, scale, mass, inv_i, face=False)
            placed[i] = True
            order.append(i)
            for n in neighbour[i]:
                if n >= 0:
                    count[n] += 1
        # a new voxel closing a loop of new voxels cannot fit all its links at once: a few
        # sweeps over the new voxels, each refitted to all its neighbours' rest lengths, share
        # the misfit out (the old voxels stay where they are)
        # (a voxel is refitted to the neighbours it was placed against and to the new voxels
        # placed against it)
        links = {i: set(joined.get(i, [])) for i in order}
        for i in order:
            for n in joined.get(i, []):
                if n in links:
                    links[n].add(i)
        for _ in range(RELAX_SWEEPS):
            for i in order:
                nbrs = sorted(links[i])
                if len(nbrs) > 1:
                    v[i, :3] = _fit_lengths(v[i, :3], v[nbrs, :3], 0.5 * (v[nbrs, 7] + v[i, 7]))

    def _place_one(self, i, sources, v, scale, mass, inv_i, *, face: bool) -> list:
        """Place voxel i from ``sources``, (placed voxel n, lattice offset from n to i) pairs;
        returns the neighbours it was placed against.

        Each source predicts a centre; where they disagree by more than JOIN_STRAIN of a voxel
        (a gap that opened across the lattice, between parts of the body that moved apart), the
        voxel goes with the largest group that agrees (ties: the first source's), and its links
        to the others wait."""
        L = self.config.voxel_size
        preds = []
        for n, off in sources:
            length = 0.5 * (v[n, 7] + scale[i]) if face else L
            preds.append(v[n, :3] + _quat_rotate(v[n, 3:7], np.asarray(off, float) * length))
        preds = np.array(preds)
        near = np.linalg.norm(preds[:, None] - preds[None], axis=2) <= JOIN_STRAIN * L
        group = np.flatnonzero(near[int(np.argmax(near.sum(1)))])
        nbrs = [sources[k][0] for k in group]
        p = preds[group].mean(axis=0)
        if face and len(group) > 1:
            # the neighbours' predictions differ a little where the body is bent or its muscles
            # are contracted: move from their mean to the nearest point whose distance to each
            # neighbour is the link's rest length, so that no new link starts stretched or
            # compressed; the misfit goes into bending and shear instead
            p = _fit_lengths(p, v[nbrs, :3], 0.5 * (v[nbrs, 7] + scale[i]))
        quats = [v[n, 3:7] for n in nbrs]
        quats = [q if np.dot(q, quats[0]) >= 0 else -q for q in quats]
        q = np.sum(quats, axis=0)
        q /= np.linalg.norm(q)
        spins = [v[n, 11:14] * inv_i[n] for n in nbrs]
        vel = np.mean([v[n, 8:11] / mass[n] + np.cross(w_n, p - v[n, :3]) for n, w_n in zip(nbrs, spins)], axis=0)
        if self.config.floor_enabled:  # a new voxel never starts inside the floor: it grows on it
            p[2] = max(p[2], 0.5 * scale[i])
        v[i, :3], v[i, 3:7], v[i, 7] = p, q, scale[i]
        v[i, 8:11] = vel * mass[i]
        v[i, 11:14] = np.mean(spins, axis=0) / inv_i[i] if inv_i[i] > 0 else 0.0
        return nbrs if face else []
