"""Taichi kernels of the batched Voxelyze engine.

A step advances a robot by its own time step, as Voxelyze's ``CVX_Sim::TimeStep`` would:

1. links, in packets of LANES (lanes.py): beam forces and moments of both ends (axial,
   shear/bending, torsion, bond damping) in the link frame, rotated back to the world;
2. voxels: each gathers its <= 6 link ends in a fixed order, its self-collision contacts,
   gravity, floor contact with Coulomb friction; semi-implicit Euler for position and
   orientation; the new rest size (thermal actuation);
3. the robot: time, centre of mass, fastest voxel, stop and divergence checks, and what
   Voxelyze does before the next step (the settle-time centre of mass, the actuation phase,
   rebuilding the self-collision candidate lists once voxels may have crossed the horizon).

Two drivers run these: ``Engine.run`` steps each robot in one thread for many steps (the
CPU default), ``Engine.step`` one step of the whole batch with parallel loops over links,
voxels and robots (for GPUs).

Two precisions (``SimConfig.precision``): "f64", the reference, and "f32", voxel and link state
and maths in float32 with links in packets of 8 instead of 4; per-robot time keeping is
float64 in both, so both take the same steps. One set of functions serves both: the kernels
compile with taichi's default float type set to the engine's (``default_fp``).

No step uses float atomics, so results are bit-identical for the same inputs, machine and
thread count, whatever else is in the batch. The equations are those of the Voxelyze build
the paper ran (evosoro's fork of Voxelyze 0.9: VXS_BondInternal, VXS_Voxel,
VXS_BondCollision, VX_Sim), re-derived and written afresh.
"""

import contextlib

import numpy as np
import taichi as ti

from . import lanes as lanes_
from .layout import NEARBY_INDEX, PRECISIONS

# Voxelyze's numeric constants (PREC_MED build): small-angle bond thresholds and friends.
SMALL_ANGLE_RAD = 1.732e-2
SMALL_ANGLE_W = float(np.cos(SMALL_ANGLE_RAD * 0.5))
SMALLISH_ANGLE_W = float(np.cos(1.1 * SMALL_ANGLE_RAD * 0.5))
SLTHRESH_ACOS2SQRT = 1.0 - 0.9988 * 0.9988
SA_BOND_BEND_RAD = 0.05
SA_BOND_EXT_PERC = 1.30
HYSTERESIS = 1.1
PI_VX = 3.14159265358979
DISCARD_ANGLE_RAD = 1e-7
COS_DISCARD = float(np.cos(PI_VX - DISCARD_ANGLE_RAD))
TWO_PI_F32 = float(2 * np.float32(3.1415926))  # Voxelyze actuates with sin(2*3.1415926f*t/T)

# below this |q|^2 - 1 a quaternion is renormalised by the second-order series (error ~e^3)
RENORM_SERIES = {"f64": 1e-9, "f32": 1e-3}
MAX_CANDIDATES = 64  # self-collision partners kept per voxel
WORKERS = 8192  # iterations of Engine.run's parallel loop (enough for taichi to use 16 threads)

# params[] slots (one small field holds every scalar of the config)
P_L, P_G, P_ZB, P_ZC, P_ZS, P_TEMP_AMP, P_PERIOD, P_SETTLE, P_TEND, P_MAXS, P_MINS, \
    P_FLOOR, P_SELFCOL, P_ACT, P_HORIZON, P_DIVSTRAIN, P_REST_SPEED, P_REST_TIME, P_SETTLE_EARLY = range(19)
N_PARAMS = 19

vec3d = ti.types.vector(3, ti.f64)  # per-robot quantities stay f64 in both precisions
vec5d = ti.types.vector(5, ti.f64)


# --- helpers (quaternions are w, x, y, z, as Voxelyze's CQuat; lane-parallel ones in lanes.py)

@ti.func
def qmul(a, b):
    return ti.Vector([a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                      a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                      a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                      a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]])


@ti.func
def is_finite(x, fp: ti.template()) -> ti.i32:
    """x (of type fp) is neither inf nor NaN: a bit test of the exponent, because fast-math
    may fold isnan/isinf away."""
    ok = 0
    if ti.static(fp == ti.f64):
        ok = ti.i32((ti.bit_cast(x, ti.u64) >> ti.u64(52)) & ti.u64(0x7FF) != ti.u64(0x7FF))
    else:
        ok = ti.i32((ti.bit_cast(x, ti.u32) >> ti.u32(23)) & ti.u32(0xFF) != ti.u32(0xFF))
    return ok


@contextlib.contextmanager
def default_fp(fp):
    """Compile in this block with taichi's default float type ``fp``: literals in the kernels
    take the type of the engine's own fields (``ti.init`` fixes f64 for the process)."""
    from taichi.lang import impl

    runtime = impl.get_runtime()
    old, runtime.default_fp = runtime.default_fp, fp
    try:
        yield
    finally:
        runtime.default_fp = old


@ti.data_oriented
class Engine:
    """Fields sized for up to ``cap_robots`` robots, ``cap_voxels`` voxels and ``cap_links`` links.

    ``precision`` (SimConfig.precision): "f64", the reference engine, with links in packets
    of 4 (one AVX2 register of float64); or "f32", voxel and link state and maths in
    float32, links in packets of 8. Voxels are integrated one at a time in both (8-wide voxel
    packets measured slower: gathering each lane's link ends costs more than the maths
    saves). Per-robot bookkeeping (time, time step, centre of mass, actuation phase) is
    float64 in both.

    Kernels compile once per Engine; ``simulate`` keeps one Engine per precision and capacity
    bucket.
    """

    def __init__(self, cap_robots: int, cap_voxels: int, cap_links: int, cap_surface: int,
                 precision: str = "f64"):
        self.cap_robots, self.cap_voxels, self.cap_links, self.cap_surface = cap_robots, cap_voxels, cap_links, cap_surface
        self.precision = precision
        self.W = PRECISIONS[precision]  # links per packet (and voxels per packet in f32)
        self.fp = fp = ti.f64 if precision == "f64" else ti.f32
        self.lanes = ti.types.vector(self.W, fp)
        self.vec3 = ti.types.vector(3, fp)
        self.vec4 = ti.types.vector(4, fp)
        LANES = self.W
        f64, i32 = ti.f64, ti.i32
        self.n = ti.field(i32, shape=4)  # robots, voxels, links, surface voxels
        self.params = ti.field(f64, shape=N_PARAMS)
        # the same numbers in the engine's precision, for the link and voxel maths
        self.fparams = self.params if fp == f64 else ti.field(fp, shape=N_PARAMS)
        self.mat = ti.field(fp, shape=(5, 13))  # per cell type, see _tables
        self.pair = ti.field(fp, shape=(25, 18))  # per material pair, see _tables
        self.nearby_index = ti.field(i32, shape=(7, 7, 7))

        # robots
        self.r_dt = ti.field(f64, shape=cap_robots)
        self.r_inv_dt = ti.field(f64, shape=cap_robots)
        self.r_act = ti.field(f64, shape=cap_robots)  # actuation temperature factor of this step
        self.r_t = ti.field(f64, shape=cap_robots)
        self.r_active = ti.field(i32, shape=cap_robots)
        self.r_diverged = ti.field(i32, shape=cap_robots)
        self.r_steps = ti.field(i32, shape=cap_robots)
        self.r_cm_init = ti.field(i32, shape=cap_robots)
        self.r_ini_cm = ti.Vector.field(3, f64, shape=cap_robots)
        self.r_cm = ti.Vector.field(3, f64, shape=cap_robots)
        self.r_maxvel = ti.field(f64, shape=cap_robots)
        self.r_maxdisp = ti.field(f64, shape=cap_robots)
        self.r_overflow = ti.field(i32, shape=cap_robots)
        self.r_vstart = ti.field(i32, shape=cap_robots)
        self.r_vcount = ti.field(i32, shape=cap_robots)
        self.r_sstart = ti.field(i32, shape=cap_robots)
        self.r_scount = ti.field(i32, shape=cap_robots)
        self.r_rest = ti.field(f64, shape=cap_robots)  # settle_early: time spent at rest

        # voxels
        self.v_robot = ti.field(i32, shape=cap_voxels)
        self.v_mat = ti.field(i32, shape=cap_voxels)
        self.v_cell = ti.Vector.field(3, i32, shape=cap_voxels)
        self.v_slot = ti.Vector.field(6, i32, shape=cap_voxels)
        self.v_surface = ti.field(i32, shape=cap_voxels)
        self.v_fixed = ti.field(i32, shape=cap_voxels)
        self.v_nearby = ti.field(ti.u64, shape=cap_voxels)
        # position (3), quaternion w,x,y,z (4), rest size; two copies, read and written in turn:
        # a robot's step reads copy (steps taken % 2) and writes the other
        self.pose = ti.Vector.field(8, fp, shape=(2, cap_voxels))
        self.linmom = ti.Vector.field(3, fp, shape=cap_voxels)
        self.angmom = ti.Vector.field(3, fp, shape=cap_voxels)
        self.v_ncand = ti.field(i32, shape=cap_voxels)
        self.v_cand = ti.field(i32, shape=(cap_voxels, MAX_CANDIDATES))
        self.surf_list = ti.field(i32, shape=cap_surface)

        # links
        self.l_robot = ti.field(i32, shape=cap_links)
        self.l_a = ti.field(i32, shape=cap_links)
        self.l_b = ti.field(i32, shape=cap_links)
        self.p_axis = ti.field(i32, shape=cap_links // LANES)  # axis of each packet
        self.r_pstart = ti.field(i32, shape=cap_robots)  # each robot's packets
        self.r_pcount = ti.field(i32, shape=cap_robots)
        self.r_order = ti.field(i32, shape=cap_robots)  # robots by decreasing work (run)
        self.queue = ti.field(i32, shape=())  # next entry of r_order to hand out (run)
        # the link's material-pair constants (pair[., 0:10]), packet by packet: [packet, constant][lane]
        self.l_con = ti.Vector.field(LANES, fp, shape=(cap_links // LANES, 10))
        self.l_small = ti.field(i32, shape=cap_links)
        # last Pos2, Angle1, Angle2 of each link (bond damping), packet by packet: [packet, component][lane]
        self.l_last = ti.Vector.field(LANES, fp, shape=(cap_links // LANES, 9))
        # force on voxel 1 (minus that on voxel 2) and the moments on 1 and 2, packet by packet
        self.l_out = ti.Vector.field(LANES, fp, shape=(cap_links // LANES, 9))

        self.nearby_index.from_numpy(NEARBY_INDEX)

    # the kernels compile on their first call, with literals in the engine's precision
    def reset_state(self):
        with default_fp(self.fp):
            self._reset_state()

    def load_arrays(self, *arrays):
        """Every field ``load`` fills, from numpy arrays already padded to the capacities."""
        with default_fp(self.fp):
            self._load(*(np.ascontiguousarray(a) for a in arrays))

    def set_state(self, *arrays):
        """Put a handed-on state into a freshly loaded batch (``softregen.sim.live``); see _set_state."""
        with default_fp(self.fp):
            self._set_state(*(np.ascontiguousarray(a) for a in arrays))

    def step(self):
        """One step of every active robot, parallel over links, then voxels, then robots (for
        wide devices: a GPU runs thousands of links at once)."""
        with default_fp(self.fp):
            self._step()

    def run(self, n_steps: int):
        """Up to n_steps steps of every active robot, one robot per thread (for CPUs); see _run."""
        with default_fp(self.fp):
            self._run(n_steps)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def _load(self, counts: ti.types.ndarray(), params: ti.types.ndarray(), mat: ti.types.ndarray(),
              pair: ti.types.ndarray(), r_f: ti.types.ndarray(), r_i: ti.types.ndarray(), v_i: ti.types.ndarray(),
              nearby: ti.types.ndarray(), pose: ti.types.ndarray(), surf: ti.types.ndarray(),
              l_i: ti.types.ndarray(), axis: ti.types.ndarray(), con: ti.types.ndarray()):
        W = ti.static(self.W)
        for c in range(4):
            self.n[c] = counts[c]
        for c in range(N_PARAMS):
            self.params[c] = params[c]
            if ti.static(self.precision != "f64"):
                self.fparams[c] = ti.cast(params[c], self.fp)
        for m, c in ti.ndrange(5, 13):
            self.mat[m, c] = mat[m, c]
        for m, c in ti.ndrange(25, 18):
            self.pair[m, c] = pair[m, c]
        for r in range(self.cap_robots):
            self.r_dt[r], self.r_inv_dt[r] = r_f[r, 0], r_f[r, 1]
            self.r_vstart[r], self.r_vcount[r] = r_i[r, 0], r_i[r, 1]
            self.r_sstart[r], self.r_scount[r] = r_i[r, 2], r_i[r, 3]
            self.r_pstart[r], self.r_pcount[r] = r_i[r, 4], r_i[r, 5]
            self.r_order[r] = r_i[r, 6]
        for i in range(self.cap_voxels):
            self.v_robot[i], self.v_mat[i] = v_i[i, 0], v_i[i, 1]
            self.v_cell[i] = ti.Vector([v_i[i, 2 + c] for c in ti.static(range(3))], dt=ti.i32)
            self.v_slot[i] = ti.Vector([v_i[i, 5 + c] for c in ti.static(range(6))], dt=ti.i32)
            self.v_surface[i], self.v_fixed[i] = v_i[i, 11], v_i[i, 12]
            self.v_nearby[i] = nearby[i]
            for p in ti.static(range(2)):
                self.pose[p, i] = ti.Vector([pose[p, i, c] for c in ti.static(range(8))], dt=self.fp)
        for i in range(self.cap_surface):
            self.surf_list[i] = surf[i]
        for l in range(self.cap_links):
            self.l_robot[l], self.l_a[l], self.l_b[l] = l_i[l, 0], l_i[l, 1], l_i[l, 2]
        for k in range(self.cap_links // W):
            self.p_axis[k] = axis[k]
            for c in ti.static(range(10)):
                self.l_con[k, c] = ti.Vector([con[k, c, j] for j in ti.static(range(W))], dt=self.fp)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def _reset_state(self):
        L = self.params[P_L]
        W = ti.static(self.W)
        for i in range(self.n[1]):
            self.linmom[i] = self.vec3(0.0, 0.0, 0.0)
            self.angmom[i] = self.vec3(0.0, 0.0, 0.0)
            self.v_ncand[i] = 0
        for c in range(9):
            self.l_out[self.n[2] // W, c] = self.lanes(0.0)
        for l in range(self.n[2]):
            self.l_small[l] = 1
            for c in ti.static(range(9)):
                self.l_last[l // W, c][l % W] = 0.0
        for r in range(self.n[0]):
            self.r_t[r] = 0.0
            self.r_active[r] = ti.i32(self.r_vcount[r] > 0)
            self.r_diverged[r] = 0
            self.r_steps[r] = 0
            self.r_cm_init[r] = 0
            self.r_maxvel[r] = 0.0
            self.r_maxdisp[r] = 1e30  # forces a candidate rebuild before the first step
            self.r_overflow[r] = 0
            self.r_rest[r] = 0.0
            self.r_ini_cm[r] = vec3d(0.0, 0.0, 0.0)
            self.r_cm[r] = self._centre_of_mass(r)
            if self.r_active[r]:
                self._prepare(r, L)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def _set_state(self, r_f: ti.types.ndarray(), r_i: ti.types.ndarray(), v_f: ti.types.ndarray(),
                   v_c: ti.types.ndarray(), l_f: ti.types.ndarray(), l_i: ti.types.ndarray()):
        """A state handed on from an earlier batch of the same robots (after ``_load``).

        ``r_f`` per robot (t, settle-time centre of mass x y z, centre of mass x y z, fastest
        voxel speed, time at rest, displacement since the contact lists were built, actuation
        factor); ``r_i`` (steps, active, diverged, centre of mass taken, overflow, changed);
        ``v_f`` per voxel (position, quaternion, rest size, linear and angular momentum),
        ``v_c`` its contact partners (count, then the partners); ``l_f`` per link its last
        link-frame values (bond damping), ``l_i`` (small-angle flag, fresh).

        A robot whose body did not change gets its state back as it was, contact lists
        included, so it steps on exactly as if nothing had happened. A changed one recomputes
        its centre of mass and does what comes before a step, with its contact lists rebuilt;
        its fresh links (just made) take their last values from the current poses, so that
        they start without a damping velocity: their packets are evaluated once, and every
        other link of those packets gets its handed-on values back.
        """
        L = self.params[P_L]
        Lf = self.fparams[P_L]
        W = ti.static(self.W)
        for r in range(self.n[0]):
            self.r_t[r] = r_f[r, 0]
            self.r_ini_cm[r] = vec3d(r_f[r, 1], r_f[r, 2], r_f[r, 3])
            self.r_cm[r] = vec3d(r_f[r, 4], r_f[r, 5], r_f[r, 6])
            self.r_maxvel[r], self.r_rest[r] = r_f[r, 7], r_f[r, 8]
            self.r_maxdisp[r], self.r_act[r] = r_f[r, 9], r_f[r, 10]
            self.r_steps[r], self.r_active[r], self.r_diverged[r] = r_i[r, 0], r_i[r, 1], r_i[r, 2]
            self.r_cm_init[r], self.r_overflow[r] = r_i[r, 3], r_i[r, 4]
        for i in range(self.n[1]):
            for p in ti.static(range(2)):
                self.pose[p, i] = ti.Vector([v_f[i, c] for c in ti.static(range(8))], dt=self.fp)
            self.linmom[i] = ti.Vector([v_f[i, 8 + c] for c in ti.static(range(3))], dt=self.fp)
            self.angmom[i] = ti.Vector([v_f[i, 11 + c] for c in ti.static(range(3))], dt=self.fp)
            self.v_ncand[i] = v_c[i, 0]
            for c in range(v_c[i, 0]):
                self.v_cand[i, c] = v_c[i, 1 + c]
        for l in range(self.n[2]):
            self.l_small[l] = l_i[l, 0]
            for c in ti.static(range(9)):
                self.l_last[l // W, c][l % W] = l_f[l, c]
        for k in range(self.n[2] // W):
            fresh = 0
            for j in ti.static(range(W)):
                fresh |= l_i[k * W + j, 1]
            r = ti.max(self.l_robot[k * W], 0)
            if fresh and self.r_active[r]:
                self._link_packet(k, r, Lf, True)
        for l in range(self.n[2]):
            if l_i[l, 1] == 0:
                self.l_small[l] = l_i[l, 0]
                for c in ti.static(range(9)):
                    self.l_last[l // W, c][l % W] = l_f[l, c]
        for r in range(self.n[0]):
            if r_i[r, 5]:
                self.r_cm[r] = self._centre_of_mass(r)
                self.r_maxdisp[r] = 1e30  # the body changed: rebuild its contact lists
                if self.r_active[r]:
                    self._prepare(r, L)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def _step(self):
        L = self.params[P_L]
        Lf = self.fparams[P_L]
        W = ti.static(self.W)
        # 1. links (Voxelyze CVXS_BondInternal::CalcLinForce + AddDampForces), packet by packet
        for k in range(self.n[2] // W):
            self._link_packet(k, ti.max(self.l_robot[k * W], 0), Lf, False)
        # 2. voxels (Voxelyze CVXS_Voxel::EulerStep); contacts read the positions before the
        # step, so the new poses go to the other copy of pose
        for i in range(self.n[1]):
            r = self.v_robot[i]
            if self.r_active[r] and self.r_diverged[r] == 0:
                self._voxel(i, r, Lf)
        # 3. per robot, after integration
        for r in range(self.n[0]):
            if self.r_active[r]:
                self._finish(r, L, self._stats(r))

    @ti.kernel
    def _run(self, n_steps: ti.i32):
        """Up to n_steps steps of every active robot, one robot per thread (for CPUs: a robot's
        voxels and links stay in that core's cache, and there is one launch per n_steps).

        The same functions in the same order per robot as ``step``, so the two give the same
        numbers; robots go out longest first so that the cores finish together.
        """
        L = self.params[P_L]
        Lf = self.fparams[P_L]
        self.queue[None] = 0
        # Taichi gives a CPU range-for of a few hundred iterations to one thread, so the loop
        # runs over many more "workers" than robots, each taking the next robot from a shared
        # counter until none is left (which robot lands on which thread does not change its
        # numbers: robots never interact).
        for w in range(WORKERS):
            while True:
                o = ti.atomic_add(self.queue[None], 1)
                if o >= self.n[0]:
                    break
                r = self.r_order[o]
                for _ in range(n_steps):
                    if self.r_active[r]:
                        for k in range(self.r_pstart[r], self.r_pstart[r] + self.r_pcount[r]):
                            self._link_packet(k, r, Lf, True)
                        stats = vec5d(0.0, 0.0, 0.0, 0.0, 0.0)
                        if self.r_diverged[r] == 0:
                            s = self.r_vstart[r]
                            for i in range(s, s + self.r_vcount[r]):
                                st = self._voxel(i, r, Lf)
                                for c in ti.static(range(4)):
                                    stats[c] += st[c]
                                stats[4] = ti.max(stats[4], st[4])
                        self._finish(r, L, stats)

    @ti.func
    def _stats(self, r):
        """What ``run`` sums while it integrates robot r's voxels (in the same order): mass-weighted
        new positions, total mass, and the largest squared speed."""
        s = self.r_vstart[r]
        new = (self.r_steps[r] + 1) & 1
        stats = vec5d(0.0, 0.0, 0.0, 0.0, 0.0)
        for k in range(self.r_vcount[r]):
            mat = self.v_mat[s + k]
            mass = self.mat[mat, 6]
            v = self.linmom[s + k] * self.mat[mat, 11]
            pos = self.pose[new, s + k]
            for c in ti.static(range(3)):
                stats[c] += ti.cast(pos[c] * mass, ti.f64)
            stats[3] += ti.cast(mass, ti.f64)
            stats[4] = ti.max(stats[4], ti.cast(v.dot(v), ti.f64))
        return stats

    @ti.func
    def _finish(self, r, L, stats):
        """Robot r after integration (Voxelyze: CurTime += dt, UpdateStats, the stop condition),
        then what comes before its next step. ``stats``: see ``_stats``."""
        if self.r_active[r]:
            if self.r_diverged[r]:
                self.r_active[r] = 0
            else:
                t = self.r_t[r] + self.r_dt[r]
                self.r_t[r] = t
                self.r_steps[r] += 1  # the new poses become current
                # the centre of mass and the fastest voxel (Voxelyze UpdateStats)
                cm = vec3d(stats[0], stats[1], stats[2]) / stats[3]
                vmax2 = stats[4]
                self.r_cm[r] = cm
                self.r_maxvel[r] = ti.sqrt(vmax2)
                if not (is_finite(cm[0], ti.f64) and is_finite(cm[1], ti.f64) and is_finite(cm[2], ti.f64)
                        and is_finite(vmax2, ti.f64)):
                    self.r_diverged[r] = 1
                    self.r_active[r] = 0
                elif t > self.params[P_TEND]:
                    self.r_active[r] = 0
                elif self.params[P_SETTLE_EARLY] > 0 and self.r_cm_init[r] == 0:
                    # settle_early: a robot at rest for rest_time before the settle time
                    # jumps its clock to the settle time (nothing would move meanwhile)
                    if ti.sqrt(vmax2) < self.params[P_REST_SPEED]:
                        self.r_rest[r] += self.r_dt[r]
                    else:
                        self.r_rest[r] = ti.f64(0.0)
                    if self.r_rest[r] >= self.params[P_REST_TIME] and t < self.params[P_SETTLE]:
                        self.r_t[r] = self.params[P_SETTLE]
                if self.r_active[r]:
                    self._prepare(r, L)

    @ti.func
    def _prepare(self, r, L):
        """What Voxelyze does at the start of a step, before integrating (TimeStep, UpdateCollisions)."""
        t = self.r_t[r]
        act = ti.f64(0.0)  # Voxelyze: CTE * TempAmplitude * sin(2 pi t / period) once t >= settle time
        if self.params[P_ACT] > 0 and t >= self.params[P_SETTLE]:
            act = self.params[P_TEMP_AMP] * ti.sin(TWO_PI_F32 * (t / self.params[P_PERIOD]))
        self.r_act[r] = act
        if self.r_cm_init[r] == 0 and t > self.params[P_SETTLE]:  # the centre of mass to measure from
            self.r_ini_cm[r] = self.r_cm[r]
            self.r_cm_init[r] = 1
        if self.params[P_SELFCOL] > 0:
            # rebuild the contact lists once the fastest voxel may have moved (horizon - 1) / 2
            # voxel sizes since the last rebuild (Voxelyze's collision horizon)
            dt_prev = self.r_dt[r] if self.r_steps[r] > 0 else ti.f64(0.0)
            self.r_maxdisp[r] += ti.abs(self.r_maxvel[r] * dt_prev / L)
            if self.r_maxdisp[r] > (self.params[P_HORIZON] - ti.f64(1.0)) / 2:
                self.r_maxdisp[r] = ti.f64(0.0)
                self._candidates(r, L)

    @ti.func
    def _candidates(self, r, L):
        """Every surface voxel's contact partners (Voxelyze CalcL1Bonds): surface voxels of the
        same robot, not within three bond hops, closer than horizon x the rest size of the
        lower-numbered one.

        The test is symmetric, so each pair is tested once and goes to both lists; the lists
        still come out in ascending order, as the contact sum needs: voxel i first receives its
        partners below i (from their turns, in order), then those above (in its own turn).
        """
        par = self.r_steps[r] & 1
        start, count = self.r_sstart[r], self.r_scount[r]
        filt = self.params[P_HORIZON] * 1.5 * L
        filt2 = filt * filt
        for a in range(count):
            self.v_ncand[self.surf_list[start + a]] = 0
        for a in range(count):
            i = self.surf_list[start + a]
            pi = self.pose[par, i]
            for b in range(a + 1, count):
                j = self.surf_list[start + b]
                pj = self.pose[par, j]
                d = pj.xyz - pi.xyz
                d2 = d.dot(d)
                if d2 < filt2:
                    near = 0
                    o = self.v_cell[j] - self.v_cell[i]
                    if ti.abs(o[0]) + ti.abs(o[1]) + ti.abs(o[2]) <= 3:
                        bit = self.nearby_index[o[0] + 3, o[1] + 3, o[2] + 3]
                        near = ti.i32((self.v_nearby[i] >> ti.u64(bit)) & ti.u64(1))
                    if near == 0:
                        act = self.params[P_HORIZON] * (pi[7] + pi[7]) * 0.5  # i < j
                        if d2 < act * act:
                            self._add_candidate(i, j, r)
                            self._add_candidate(j, i, r)

    @ti.func
    def _add_candidate(self, i, j, r):
        n = self.v_ncand[i]
        if n < MAX_CANDIDATES:
            self.v_cand[i, n] = j
            self.v_ncand[i] = n + 1
        else:
            self.r_overflow[r] = 1

    @ti.func
    def _centre_of_mass(self, r):
        s = self.r_vstart[r]
        total = ti.f64(0.0)
        cm = vec3d(0.0, 0.0, 0.0)
        for k in range(self.r_vcount[r]):
            mass = self.mat[self.v_mat[s + k], 6]
            cm += ti.cast(self.pose[0, s + k].xyz * mass, ti.f64)
            total += ti.cast(mass, ti.f64)
        if total > 0:
            cm /= total
        return cm

    @ti.func
    def _link_packet(self, k, r, L, whole: ti.template()):
        """LANES links at once (see lanes.py): beam forces and moments on both voxels.

        Every link of a packet belongs to robot r (the layout packs them so). ``whole``: the
        caller knows r is active (``run``); otherwise (``step``) the packet checks.
        The packet is straight-line code (gathers, selects, few branches) so that LLVM can turn
        it into SIMD; dummy lanes (padding: the robot's first voxel twice) compute harmless values.
        """
        W = ti.static(self.W)
        base = k * W
        axis = self.p_axis[k]
        rob = ti.Vector([self.l_robot[base + j] for j in ti.static(range(W))], dt=ti.i32)
        act = rob >= 0
        if ti.static(not whole):
            act &= self.r_active[r] != 0
        if act.any():
            par = self.r_steps[r] & 1
            va = [self.pose[par, self.l_a[base + j]] for j in ti.static(range(W))]
            vb = [self.pose[par, self.l_b[base + j]] for j in ti.static(range(W))]
            pa = [self.lanes([va[j][c] for j in ti.static(range(W))]) for c in ti.static(range(8))]
            pb = [self.lanes([vb[j][c] for j in ti.static(range(W))]) for c in ti.static(range(8))]
            con = [self.l_con[k, c] for c in ti.static(range(10))]
            inv_dt = self.lanes(self.r_inv_dt[r])
            damp = self.r_steps[r] > 0
            small = ti.Vector([self.l_small[base + j] for j in ti.static(range(W))], dt=ti.i32)

            rel = lanes_.to_x(axis, lanes_.sub3((pb[0], pb[1], pb[2]), (pa[0], pa[1], pa[2])))
            q1 = lanes_.to_x_quat(axis, (pa[3], pa[4], pa[5], pa[6]))
            q2 = lanes_.to_x_quat(axis, (pb[3], pb[4], pb[5], pb[6]))
            p = lanes_.rot_inv(q1, rel)  # voxel 2 seen from voxel 1, link along +x
            nq2 = lanes_.conj_mul(q1, q2)  # voxel 2's orientation relative to voxel 1
            nom = 0.5 * (pa[7] + pb[7])  # rest length

            # Voxelyze's switch between small- and large-angle formulas, with hysteresis on
            # turn = (|y| + |z|) / x and extension x / rest length (written without dividing)
            px, lat = p[0], ti.abs(p[2]) + ti.abs(p[1])
            turn_ok = ((px > 0) & (lat < SA_BOND_BEND_RAD * px)) | (px < 0)
            to_small = (small == 0) & (nq2[0] > SMALL_ANGLE_W) & turn_ok & (px < SA_BOND_EXT_PERC * nom)
            turn_big = ((px > 0) & (lat > HYSTERESIS * SA_BOND_BEND_RAD * px)) | ((px == 0) & (lat > 0))
            to_large = (small == 1) & ((nq2[0] > SMALLISH_ANGLE_W) == 0 | turn_big
                                       | (px > HYSTERESIS * SA_BOND_EXT_PERC * nom))
            changed = to_small | to_large
            small = ti.select(to_small, 1, ti.select(to_large, 0, small))

            # small-angle formula: the link frame is voxel 1's, so its end rotation is zero
            A1x, A1y, A1z = self.lanes(0.0), self.lanes(0.0), self.lanes(0.0)
            A2x, A2y, A2z = lanes_.small_rotation_vector(nq2, self.precision == "f32")
            P0, P1, P2 = px - nom, p[1], p[2]  # voxel 2's displacement from rest, link frame
            r0, r1, r2, r3 = q1[0], -q1[1], -q1[2], -q1[3]  # world (axis-permuted) -> link frame
            if (small == 0).any():
                # large-angle formula: the link frame follows the line between the voxels
                align = lanes_.from_angle_to_pos_x(p, SMALL_ANGLE_RAD, COS_DISCARD)
                tr = lanes_.qmul(align, (q1[0], -q1[1], -q1[2], -q1[3]))
                a1 = lanes_.rotation_vector(align, SLTHRESH_ACOS2SQRT, W, self.precision == "f32")
                a2 = lanes_.rotation_vector(lanes_.qmul(tr, q2), SLTHRESH_ACOS2SQRT, W, self.precision == "f32")
                length = ti.sqrt(rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2])
                big = small == 0
                P0 = ti.select(big, length - nom, P0)
                P1 = ti.select(big, 0.0, P1)
                P2 = ti.select(big, 0.0, P2)
                A1x, A1y, A1z = ti.select(big, a1[0], A1x), ti.select(big, a1[1], A1y), ti.select(big, a1[2], A1z)
                A2x, A2y, A2z = ti.select(big, a2[0], A2x), ti.select(big, a2[1], A2y), ti.select(big, a2[2], A2z)
                r0, r1, r2, r3 = ti.select(big, tr[0], r0), ti.select(big, tr[1], r1), ti.select(big, tr[2], r2), \
                    ti.select(big, tr[3], r3)

            strain = P0 / L
            e, a2, b1, b2, b3 = con[0], con[1], con[2], con[3], con[4]
            # beam equations (Voxelyze's 12x12 stiffness matrix: the forces on voxel 1, the
            # moments on both); a mixed link's stress is E_link * strain, what Voxelyze's
            # per-material strain split converges to
            F1x = e * strain * (L * L)
            F1y = b1 * P1 - b2 * (A1z + A2z)
            F1z = b1 * P2 + b2 * (A1y + A2y)
            M1x = a2 * (A1x - A2x)
            M1y = b2 * P2 + b3 * (2 * A1y + A2y)
            M1z = -b2 * P1 + b3 * (2 * A1z + A2z)
            M2x = a2 * (A2x - A1x)
            M2y = b2 * P2 + b3 * (A1y + 2 * A2y)
            M2z = -b2 * P1 + b3 * (A1z + 2 * A2z)

            # bond damping from finite-difference velocities in the link frame; Voxelyze skips
            # it on the step a link changes formula and on the very first step (dt still 0)
            last = [self.l_last[k, c] for c in ti.static(range(9))]
            keep = changed == 0
            on = ti.cast(keep & damp, self.fp)
            zb = 0.5 * self.fparams[P_ZB]
            vx, vy, vz = (P0 - last[0]) * inv_dt, (P1 - last[1]) * inv_dt, (P2 - last[2]) * inv_dt
            w1x, w1y, w1z = (A1x - last[3]) * inv_dt, (A1y - last[4]) * inv_dt, (A1z - last[5]) * inv_dt
            w2x, w2y, w2z = (A2x - last[6]) * inv_dt, (A2y - last[7]) * inv_dt, (A2z - last[8]) * inv_dt
            # 2 sqrt(a1 m), 2 sqrt(b1 m), 2 sqrt(b2 m L / 2), 2 sqrt(a2 I), 2 sqrt(b3 I)
            ca1, cb1, cb2, ca2, cb3 = con[5], con[6], con[7], con[8], con[9]
            zf = zb * on
            F1x += zf * (ca1 * vx)
            F1y += zf * (cb1 * vy - cb2 * (w1z + w2z))
            F1z += zf * (cb1 * vz + cb2 * (w1y + w2y))
            zm = 0.5 * zb * on
            dw = w2x - w1x
            M1x += zm * (-ca2 * dw)
            M1y += zm * (cb2 * vz + cb3 * (2 * w1y + w2y))
            M1z += zm * (-cb2 * vy + cb3 * (2 * w1z + w2z))
            M2x += zm * (ca2 * dw)
            M2y += zm * (cb2 * vz + cb3 * (w1y + 2 * w2y))
            M2z += zm * (-cb2 * vy + cb3 * (w1z + 2 * w2z))
            now = (P0, P1, P2, A1x, A1y, A1z, A2x, A2y, A2z)
            for c in ti.static(range(9)):
                self.l_last[k, c] = ti.select(keep, now[c], last[c])

            # back to the world; the force on voxel 2 is -F1 exactly, since both voxels have
            # the same mass and so the same damping terms
            R = lanes_.inv_rotation_matrix((r0, r1, r2, r3))
            F1 = lanes_.from_x(axis, lanes_.mat_vec(R, (F1x, F1y, F1z)))
            M1 = lanes_.from_x(axis, lanes_.mat_vec(R, (M1x, M1y, M1z)))
            M2 = lanes_.from_x(axis, lanes_.mat_vec(R, (M2x, M2y, M2z)))
            out = (F1[0], F1[1], F1[2], M1[0], M1[1], M1[2], M2[0], M2[1], M2[2])
            for c in ti.static(range(9)):
                self.l_out[k, c] = out[c]
            for j in ti.static(range(W)):
                self.l_small[base + j] = small[j]
            bad = (strain > self.fparams[P_DIVSTRAIN]) & act
            for j in ti.static(range(W)):
                if bad[j] or (act[j] and not is_finite(strain[j], self.fp)):
                    self.r_diverged[r] = 1

    @ti.func
    def _voxel(self, i, r, L):
        """Integrate voxel i of robot r; returns its share of ``_stats`` (f64)."""
        W = ti.static(self.W)
        dt = ti.cast(self.r_dt[r], self.fp)
        m = self.v_mat[i]
        mass, inertia = self.mat[m, 6], self.mat[m, 7]
        c_m, c_i = self.mat[m, 8], self.mat[m, 9]  # 2 sqrt(m E L), 2 sqrt(I E L^3)
        par = self.r_steps[r] & 1
        pose = self.pose[par, i]
        pos = pose.xyz
        q = self.vec4(pose[3], pose[4], pose[5], pose[6])
        scale = pose[7]
        linmom = self.linmom[i]
        vel = linmom * self.mat[m, 11]  # Voxelyze's Vel, as computed at the end of the last step

        F = -self.fparams[P_ZS] * vel * c_m
        Mt = self.vec3(0.0, 0.0, 0.0)
        slots = self.v_slot[i]
        for s in ti.static(range(6)):  # +x, -x, +y, -y, +z, -z; a missing link reads the zero packet
            l = slots[s]
            kk, lane = l // W, l % W
            f = self.vec3(self.l_out[kk, 0][lane], self.l_out[kk, 1][lane], self.l_out[kk, 2][lane])
            if ti.static(s % 2 == 0):  # voxel 1 of this link
                F += f
                Mt -= self.vec3(self.l_out[kk, 3][lane], self.l_out[kk, 4][lane], self.l_out[kk, 5][lane])
            else:
                F -= f
                Mt -= self.vec3(self.l_out[kk, 6][lane], self.l_out[kk, 7][lane], self.l_out[kk, 8][lane])

        for c in range(self.v_ncand[i]):  # contacts, partners in ascending order as in Voxelyze
            j = self.v_cand[i, c]
            pj = self.pose[par, j]
            d = pj.xyz - pos
            dist = d.norm()
            overlap = (scale + pj[7]) * 0.75 - dist
            if overlap > 0:
                F += (pos - pj.xyz) / dist * self.pair[m * 5 + self.v_mat[j], 15] * overlap

        F[2] += mass * self.fparams[P_G]

        if self.fparams[P_FLOOR] > 0:
            static = 0
            pen = 0.5 * scale - pos[2]
            if pen > 0:
                normal = self.mat[m, 10] * pen  # 2 E L * penetration
                Ff = self.vec3(0.0, 0.0, normal - self.fparams[P_ZC] * c_m * vel[2])
                surface_speed = ti.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
                d_fric = self.mat[m, 5] * normal
                if vel[0] == 0 and vel[1] == 0:
                    if ti.sqrt(F[0] * F[0] + F[1] * F[1]) < self.mat[m, 4] * normal:
                        static = 1
                else:
                    if d_fric * dt < mass * surface_speed:  # kinetic friction against the sliding
                        Ff[0] -= vel[0] / surface_speed * d_fric
                        Ff[1] -= vel[1] / surface_speed * d_fric
                    else:
                        static = 1
                        linmom[0] = 0.0
                        linmom[1] = 0.0
                F += Ff
            if static:
                F[0] = 0.0
                F[1] = 0.0

        mass_inv, inertia_inv = self.mat[m, 11], self.mat[m, 12]
        angmom = self.angmom[i]
        if self.v_fixed[i]:  # a clamped voxel (Voxelyze fixed region): no motion, no momentum
            linmom = self.vec3(0.0, 0.0, 0.0)
            angmom = self.vec3(0.0, 0.0, 0.0)
        else:
            linmom += F * dt
            pos += linmom * (dt * mass_inv)
            angmom += Mt * dt
            angmom *= 1.0 - 10.0 * self.fparams[P_ZS] * inertia_inv * c_i * dt
            w = angmom * inertia_inv
            spin = qmul(0.5 * self.vec4(0.0, w[0], w[1], w[2]), q)
            q += spin * dt
            n2 = q[1] * q[1] + q[2] * q[2] + q[3] * q[3] + q[0] * q[0]
            if ti.abs(n2 - 1.0) < RENORM_SERIES[self.precision]:
                # one step of a rotation moves |q|^2 off 1 by ~(w dt)^2: 1 / sqrt(n2) to
                # second order (error < 1e-18, below rounding) skips a sqrt and a divide
                e = n2 - 1.0
                q *= 1.0 - 0.5 * e + 0.375 * e * e
            elif n2 != 0:
                q *= 1.0 / ti.sqrt(n2)
            if ti.static(self.precision == "f64"):  # Voxelyze snaps w >= 1 to no rotation; in
                if q[0] >= 1.0:  # float32 w rounds to 1 below 5e-4 rad, so the turn is kept
                    q = self.vec4(1.0, 0.0, 0.0, 0.0)

        # rest size: Voxelyze actuates with CTE * T(t) and refuses to grow past max_scale or
        # shrink past min_scale (a voxel then keeps its last size)
        nominal = L
        new_scale = ti.cast(self.r_act[r], self.fp) * self.mat[m, 3] * nominal + nominal
        if new_scale < scale and new_scale < self.fparams[P_MINS] * nominal:
            new_scale = scale
        if new_scale > scale and new_scale > self.fparams[P_MAXS] * nominal:
            new_scale = scale

        self.pose[1 - par, i] = ti.Vector([pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3], new_scale], dt=self.fp)
        self.linmom[i] = linmom
        self.angmom[i] = angmom
        v = linmom * mass_inv
        return ti.Vector([pos[0] * mass, pos[1] * mass, pos[2] * mass, mass, v.dot(v)], dt=ti.f64)

# --- host side: tables and loading ----------------------------------------------------------

def _tables(config):
    """Per-cell-type and per-material-pair constants (Voxelyze CVX_Voxel / CVX_Bond caches)."""
    from .layout import material_table

    L = config.voxel_size
    base = material_table(config)  # E, density, nu, cte, mu_s, mu_k, mass, inertia
    mat = np.zeros((5, 13))
    mat[:, :8] = base
    E, mass, inertia = base[:, 0], base[:, 6], base[:, 7]
    mat[:, 8] = 2 * np.sqrt(mass * E * L)  # critical damping of a voxel's linear motion
    mat[:, 9] = 2 * np.sqrt(inertia * E * L ** 3)  # ... and of its rotation
    mat[:, 10] = 2 * E * L  # floor contact stiffness (half a voxel in compression)
    with np.errstate(divide="ignore"):
        mat[:, 11] = np.where(mass > 0, 1 / np.where(mass > 0, mass, 1), 0)
        mat[:, 12] = np.where(inertia > 0, 1 / np.where(inertia > 0, inertia, 1), 0)
    if len(set(mass[1:])) != 1:
        raise ValueError("the link kernel assumes every material has the same density")

    pair = np.zeros((25, 18))
    for i in range(5):
        for j in range(5):
            e1, e2, u1, u2 = base[i, 0], base[j, 0], base[i, 2], base[j, 2]
            if e1 <= 0 or e2 <= 0:
                continue
            e = 2 * e1 * e2 / (e1 + e2)
            u = 0.0 if u1 == 0 and u2 == 0 else 2 * u1 * u2 / (u1 + u2)
            g = e / (2 * (1 + u))
            a1, a2 = e * L, g * L ** 3 / 6  # axial, torsional (J = L^4 / 6)
            b1, b2, b3 = e * L, e * L ** 2 / 2, e * L ** 3 / 6  # 12EI/L^3, 6EI/L^2, 2EI/L with I = L^4/12
            row = [e, a2, b1, b2, b3]
            for v in (i, j):
                m_, fm, iv = base[v, 6], base[v, 6] * L / 2, base[v, 7]
                row += [2 * np.sqrt(a1 * m_), 2 * np.sqrt(b1 * m_), 2 * np.sqrt(b2 * fm),
                        2 * np.sqrt(a2 * iv), 2 * np.sqrt(b3 * iv)]
            row += [a1, e1, e2]
            pair[i * 5 + j] = row
    return mat, pair


def _params(config):
    p = np.zeros(N_PARAMS)
    p[P_L] = config.voxel_size
    p[P_G] = config.gravity if config.gravity_enabled else 0.0
    p[P_ZB], p[P_ZC], p[P_ZS] = config.bond_damping, config.collision_damping, config.slow_damping
    p[P_TEMP_AMP] = float(np.float32(config.temp_amplitude))  # Voxelyze keeps these in floats
    p[P_PERIOD] = float(np.float32(config.temp_period))
    p[P_SETTLE], p[P_TEND] = config.settle_time, config.sim_time
    p[P_MAXS], p[P_MINS] = config.max_scale, config.min_scale
    p[P_FLOOR] = float(config.floor_enabled)
    p[P_SELFCOL] = float(config.self_collision)
    p[P_ACT] = float(config.actuation_enabled)
    p[P_HORIZON] = config.collision_horizon
    p[P_DIVSTRAIN] = config.divergence_strain
    p[P_REST_SPEED], p[P_REST_TIME] = config.rest_speed, config.rest_time
    p[P_SETTLE_EARLY] = float(config.settle_early)
    return p


def _padded(a, n, dtype, fill=0):
    out = np.full((n,) + a.shape[1:], fill, dtype=dtype)
    out[: len(a)] = a
    return out


def load(engine: Engine, batch, config) -> None:
    """Copy a packed batch and a config into the engine's fields and reset the state.

    Everything goes in through one kernel, ``Engine._load``: a ``from_numpy`` per field would
    compile a copy kernel per field on an engine's first call (2 s of a cold first call).
    """
    LANES = engine.W
    real = np.float64 if engine.precision == "f64" else np.float32  # the engine's float
    mat, pair = _tables(config)
    R, N, B, S = engine.cap_robots, engine.cap_voxels, engine.cap_links, engine.cap_surface
    i32 = np.int32
    counts = np.array([batch.n_robots, batch.n_voxels, batch.n_links, len(batch.surf_list)], i32)
    with np.errstate(divide="ignore"):
        inv = np.where(batch.dt > 0, 1.0 / np.where(batch.dt > 0, batch.dt, 1.0), 0.0)
    work = batch.vox_count / np.where(batch.dt > 0, batch.dt, np.inf)  # voxel-steps per simulated second
    order = np.argsort(-work, kind="stable").astype(i32)  # robots by decreasing work (run)
    r_f = np.stack([_padded(batch.dt, R, np.float64), _padded(inv, R, np.float64)], 1)
    r_i = np.stack([_padded(a, R, i32) for a in (batch.vox_start, batch.vox_count, batch.surf_start,
                                                 batch.surf_count, batch.packet_start, batch.packet_count,
                                                 order)], 1)
    zero = batch.n_links  # a missing link reads the packet past the last one, kept at zero
    slot = np.where(batch.link_slot >= 0, batch.link_slot, zero)
    v_i = np.concatenate([_padded(np.asarray(a, i32).reshape(batch.n_voxels, -1), N, i32)
                          for a in (batch.robot, batch.material, batch.cell, slot, batch.surface, batch.fixed)], 1)
    pose = np.zeros((2, N, 8), real)
    pose[:, : batch.n_voxels, :3] = batch.position
    pose[:, : batch.n_voxels, 3] = 1.0
    pose[:, : batch.n_voxels, 7] = config.voxel_size
    # a padding link joins its robot's first voxel to itself (harmless values, data in cache)
    first = batch.vox_start[np.repeat(batch.packet_robot, LANES)] if batch.n_links else np.zeros(0, i32)
    l_i = np.stack([_padded(batch.link_robot, B, i32, fill=-1),
                    _padded(np.where(batch.link_a >= 0, batch.link_a, first), B, i32),
                    _padded(np.where(batch.link_b >= 0, batch.link_b, first), B, i32)], 1)
    con = np.zeros((B // LANES, 10, LANES), real)
    per_link = pair[batch.link_pair, :10]  # padding links read pair 0, all zeros
    con[: batch.n_links // LANES] = per_link.reshape(-1, LANES, 10).transpose(0, 2, 1)
    engine.load_arrays(counts, _params(config), mat.astype(real), pair.astype(real), r_f, r_i, v_i,
                       _padded(batch.nearby, N, np.uint64), pose, _padded(batch.surf_list, S, i32), l_i,
                       _padded(batch.link_axis[::LANES], B // LANES, i32), con)
    engine.reset_state()
    if any(config.initial_velocity):
        mass = _tables(config)[0][:, 6]
        lin = np.zeros((N, 3))
        lin[: batch.n_voxels] = np.asarray(config.initial_velocity) * mass[batch.material][:, None]
        lin[: batch.n_voxels][batch.fixed.astype(bool)] = 0.0
        engine.linmom.from_numpy(lin.astype(real))
