"""Taichi kernels of the batched Voxelyze engine.

One call of ``Engine.step`` advances every active robot of the batch by its own time step, in
the order Voxelyze's ``CVX_Sim::TimeStep`` uses:

1. per robot: take the settle-time centre of mass; accumulate the largest voxel motion and
   decide whether the self-collision candidate lists must be rebuilt (collision horizon);
2. per surface voxel of a robot that needs it: rebuild its candidate list;
3. per link: beam forces and moments of both ends (axial, shear/bending, torsion, bond
   damping), in the link frame, rotated back to the world;
4. per voxel: gather its <= 6 link ends in a fixed order, its contact forces, gravity, floor
   contact with Coulomb friction; semi-implicit Euler for position and orientation; the new
   rest size (thermal actuation);
5. per robot: advance time, centre of mass and fastest voxel, stop and divergence checks.

No step uses float atomics (the one ``atomic_max`` is order-independent), so results are
bit-identical for the same inputs, machine and thread count. The equations are those of the
Voxelyze build the paper ran (the evosoro fork of Hiller's Voxelyze 0.9: VXS_BondInternal,
VXS_Voxel, VXS_BondCollision, VX_Sim), re-derived and written afresh here.
"""

import numpy as np
import taichi as ti

from .layout import NEARBY_INDEX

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
TWO_PI_F32 = float(2 * np.float32(3.1415926))  # Voxelyze actuates with sin(2*3.1415926f*t/T)

MAX_CANDIDATES = 64  # self-collision partners kept per voxel

# params[] slots (one small field holds every scalar of the config)
P_L, P_G, P_ZB, P_ZC, P_ZS, P_TEMP_AMP, P_PERIOD, P_SETTLE, P_TEND, P_MAXS, P_MINS, \
    P_FLOOR, P_SELFCOL, P_ACT, P_HORIZON, P_DIVSTRAIN, P_REST_SPEED, P_REST_TIME, P_SETTLE_EARLY = range(19)
N_PARAMS = 19

vec3 = ti.types.vector(3, ti.f64)
vec4 = ti.types.vector(4, ti.f64)


# --- quaternion helpers (w, x, y, z), exactly as Voxelyze's CQuat -------------------------

@ti.func
def qmul(a, b):
    return vec4(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@ti.func
def qconj(q):
    return vec4(q[0], -q[1], -q[2], -q[3])


@ti.func
def rot_inv(q, f):
    """Rotate f by the inverse of unit quaternion q (CQuat::RotateVec3DInv)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    tw = x * f[0] + y * f[1] + z * f[2]
    tx = w * f[0] - y * f[2] + z * f[1]
    ty = w * f[1] + x * f[2] - z * f[0]
    tz = w * f[2] - x * f[1] + y * f[0]
    return vec3(tw * x + tx * w + ty * z - tz * y,
                tw * y - tx * z + ty * w + tz * x,
                tw * z + tx * y - ty * x + tz * w)


@ti.func
def to_rotation_vector(q):
    sl = 1.0 - q[0] * q[0]
    w = ti.min(q[0], 1.0)
    out = vec3(0.0, 0.0, 0.0)
    if sl > 0:
        if sl < SLTHRESH_ACOS2SQRT:
            out = vec3(q[1], q[2], q[3]) * (2.0 * ti.sqrt((2.0 - 2.0 * w) / sl))
        else:
            out = vec3(q[1], q[2], q[3]) * 2.0 * ti.acos(w) / ti.sqrt(sl)
    return out


@ti.func
def from_angle_to_pos_x(v):
    """Quaternion rotating v onto +x (CQuat::FromAngleToPosX; identity for v = 0)."""
    q = vec4(1.0, 0.0, 0.0, 0.0)
    if not (v[0] == 0 and v[1] == 0 and v[2] == 0):
        y_over_x = v[1] / v[0]
        z_over_x = v[2] / v[0]
        if y_over_x < SMALL_ANGLE_RAD and y_over_x > -SMALL_ANGLE_RAD and z_over_x < SMALL_ANGLE_RAD \
                and z_over_x > -SMALL_ANGLE_RAD:
            qy = 0.5 * z_over_x
            qz = -0.5 * y_over_x
            q = vec4(1.0 + 0.5 * (-qy * qy - qz * qz), 0.0, qy, qz)
        else:
            n = v
            ln = v.norm()
            if ln > 0:
                n = v * (1.0 / ln)
            theta = ti.acos(n[0])
            if theta > PI_VX - DISCARD_ANGLE_RAD:
                q = vec4(0.0, 0.0, 1.0, 0.0)
            else:
                inv = 1.0 / ti.sqrt(n[2] * n[2] + n[1] * n[1])
                s = ti.sin(0.5 * theta)
                q = vec4(ti.cos(0.5 * theta), 0.0, n[2] * inv * s, -n[1] * inv * s)
    return q


@ti.func
def to_x(axis: ti.i32, v):
    """A vector of a link along `axis` expressed as if the link pointed along +x."""
    out = v
    if axis == 1:
        out = vec3(v[1], -v[0], v[2])
    elif axis == 2:
        out = vec3(v[2], v[1], -v[0])
    return out


@ti.func
def to_x_quat(axis: ti.i32, q):
    out = q
    if axis == 1:
        out = vec4(q[0], q[2], -q[1], q[3])
    elif axis == 2:
        out = vec4(q[0], q[3], q[2], -q[1])
    return out


@ti.func
def from_x(axis: ti.i32, v):
    out = v
    if axis == 1:
        out = vec3(-v[1], v[0], v[2])
    elif axis == 2:
        out = vec3(-v[2], v[1], v[0])
    return out


@ti.func
def is_finite(x: ti.f64) -> ti.i32:
    # bit test, because fast-math may fold isnan/isinf away
    return ti.i32((ti.bit_cast(x, ti.u64) >> ti.u64(52)) & ti.u64(0x7FF) != ti.u64(0x7FF))


@ti.data_oriented
class Engine:
    """Fields sized for up to ``cap_robots`` robots, ``cap_voxels`` voxels and ``cap_links`` links.

    Kernels compile once per Engine; ``simulate`` keeps one Engine per capacity bucket.
    """

    def __init__(self, cap_robots: int, cap_voxels: int, cap_links: int, cap_surface: int):
        self.cap_robots, self.cap_voxels, self.cap_links, self.cap_surface = cap_robots, cap_voxels, cap_links, cap_surface
        f64, i32 = ti.f64, ti.i32
        self.n = ti.field(i32, shape=4)  # robots, voxels, links, surface voxels
        self.params = ti.field(f64, shape=N_PARAMS)
        self.mat = ti.field(f64, shape=(5, 12))  # per cell type, see set_tables
        self.pair = ti.field(f64, shape=(25, 18))  # per material pair, see set_tables
        self.nearby_index = ti.field(i32, shape=(7, 7, 7))

        # robots
        self.r_dt = ti.field(f64, shape=cap_robots)
        self.r_t = ti.field(f64, shape=cap_robots)
        self.r_active = ti.field(i32, shape=cap_robots)
        self.r_diverged = ti.field(i32, shape=cap_robots)
        self.r_steps = ti.field(i32, shape=cap_robots)
        self.r_cm_init = ti.field(i32, shape=cap_robots)
        self.r_ini_cm = ti.Vector.field(3, f64, shape=cap_robots)
        self.r_cm = ti.Vector.field(3, f64, shape=cap_robots)
        self.r_maxvel = ti.field(f64, shape=cap_robots)
        self.r_maxdisp = ti.field(f64, shape=cap_robots)
        self.r_rebuild = ti.field(i32, shape=cap_robots)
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
        self.v_nearby = ti.field(ti.u64, shape=cap_voxels)
        self.pose = ti.Vector.field(8, f64, shape=cap_voxels)  # position (3), quaternion w,x,y,z (4), rest size
        self.linmom = ti.Vector.field(3, f64, shape=cap_voxels)
        self.angmom = ti.Vector.field(3, f64, shape=cap_voxels)
        self.vel = ti.Vector.field(3, f64, shape=cap_voxels)
        self.v_ncand = ti.field(i32, shape=cap_voxels)
        self.pose_new = ti.Vector.field(8, f64, shape=cap_voxels)
        self.v_cand = ti.field(i32, shape=(cap_voxels, MAX_CANDIDATES))
        self.surf_list = ti.field(i32, shape=cap_surface)

        # links
        self.l_a = ti.field(i32, shape=cap_links)
        self.l_b = ti.field(i32, shape=cap_links)
        self.l_axis = ti.field(i32, shape=cap_links)
        self.l_pair = ti.field(i32, shape=cap_links)
        self.l_small = ti.field(i32, shape=cap_links)
        self.l_last = ti.Vector.field(9, f64, shape=cap_links)  # last Pos2, Angle1, Angle2 (bond damping)
        self.l_out = ti.Vector.field(6, f64, shape=(cap_links, 2))  # force, moment on voxel 1 / voxel 2

        self.nearby_index.from_numpy(NEARBY_INDEX)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def reset_state(self):
        for r in range(self.n[0]):
            self.r_t[r] = 0.0
            self.r_active[r] = ti.i32(self.r_vcount[r] > 0)
            self.r_diverged[r] = 0
            self.r_steps[r] = 0
            self.r_cm_init[r] = 0
            self.r_maxvel[r] = 0.0
            self.r_maxdisp[r] = 1e30  # forces a candidate rebuild on the first step
            self.r_rebuild[r] = 0
            self.r_overflow[r] = 0
            self.r_rest[r] = 0.0
            self.r_ini_cm[r] = vec3(0.0, 0.0, 0.0)
            self.r_cm[r] = self._centre_of_mass(r)
        for i in range(self.n[1]):
            self.linmom[i] = vec3(0.0, 0.0, 0.0)
            self.angmom[i] = vec3(0.0, 0.0, 0.0)
            self.vel[i] = vec3(0.0, 0.0, 0.0)
            self.v_ncand[i] = 0
        for l in range(self.n[2]):
            self.l_small[l] = 1
            self.l_last[l] = ti.Vector([0.0] * 9, dt=ti.f64)

    # ------------------------------------------------------------------------------------------
    @ti.kernel
    def step(self):
        L = self.params[P_L]
        # 1. per robot, before integration (Voxelyze: IniCM, UpdateCollisions)
        for r in range(self.n[0]):
            if self.r_active[r]:
                if self.r_cm_init[r] == 0 and self.r_t[r] > self.params[P_SETTLE]:
                    self.r_ini_cm[r] = self.r_cm[r]
                    self.r_cm_init[r] = 1
                self.r_rebuild[r] = 0
                if self.params[P_SELFCOL] > 0:
                    steps = self.r_steps[r]
                    dt_prev = self.r_dt[r] if steps > 0 else 0.0
                    self.r_maxdisp[r] += ti.abs(self.r_maxvel[r] * dt_prev / L)
                    if self.r_maxdisp[r] > (self.params[P_HORIZON] - 1.0) / 2:
                        self.r_rebuild[r] = 1
                        self.r_maxdisp[r] = 0.0

        # 2. self-collision candidates (Voxelyze CalcL1Bonds): surface voxels of the same robot,
        # not within three bond hops, closer than horizon * rest size of the lower-numbered one.
        for i in range(self.n[1]):
            r = self.v_robot[i]
            if self.r_active[r] and self.r_rebuild[r] and self.v_surface[i]:
                n = 0
                pi = self.pose[i]
                filt = self.params[P_HORIZON] * 1.5 * L
                filt2 = filt * filt
                for k in range(self.r_scount[r]):
                    j = self.surf_list[self.r_sstart[r] + k]
                    if j != i:
                        pj = self.pose[j]
                        d = pj.xyz - pi.xyz
                        d2 = d.dot(d)
                        if d2 < filt2:
                            near = 0
                            o = self.v_cell[j] - self.v_cell[i]
                            if ti.abs(o[0]) + ti.abs(o[1]) + ti.abs(o[2]) <= 3:
                                bit = self.nearby_index[o[0] + 3, o[1] + 3, o[2] + 3]
                                near = ti.i32((self.v_nearby[i] >> ti.u64(bit)) & ti.u64(1))
                            if near == 0:
                                s_lo = pi[7] if i < j else pj[7]
                                act = self.params[P_HORIZON] * (s_lo + s_lo) * 0.5
                                if d2 < act * act:
                                    if n < MAX_CANDIDATES:
                                        self.v_cand[i, n] = j
                                        n += 1
                                    else:
                                        self.r_overflow[r] = 1
                self.v_ncand[i] = n

        # 3. links (Voxelyze CVXS_BondInternal::CalcLinForce + AddDampForces)
        for l in range(self.n[2]):
            a = self.l_a[l]
            b = self.l_b[l]
            r = self.v_robot[a]
            if self.r_active[r]:
                self._link(l, a, b, r, L)

        # 4. voxels (Voxelyze CVXS_Voxel::EulerStep); contacts read the positions before the
        # step, so the new poses go to pose_new and are copied over once every voxel is done
        for i in range(self.n[1]):
            r = self.v_robot[i]
            if self.r_active[r] and self.r_diverged[r] == 0:
                self._voxel(i, r, L)
        for i in range(self.n[1]):
            r = self.v_robot[i]
            if self.r_active[r] and self.r_diverged[r] == 0:
                self.pose[i] = self.pose_new[i]

        # 5. per robot, after integration (Voxelyze: CurTime += dt, UpdateStats, stop condition)
        for r in range(self.n[0]):
            if self.r_active[r]:
                if self.r_diverged[r]:
                    self.r_active[r] = 0
                else:
                    t = self.r_t[r] + self.r_dt[r]
                    self.r_t[r] = t
                    self.r_steps[r] += 1
                    cm = self._centre_of_mass(r)
                    vmax2 = 0.0
                    s = self.r_vstart[r]
                    for k in range(self.r_vcount[r]):
                        v = self.vel[s + k]
                        vmax2 = ti.max(vmax2, v.dot(v))
                    self.r_cm[r] = cm
                    self.r_maxvel[r] = ti.sqrt(vmax2)
                    if not (is_finite(cm[0]) and is_finite(cm[1]) and is_finite(cm[2]) and is_finite(vmax2)):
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
                            self.r_rest[r] = 0.0
                        if self.r_rest[r] >= self.params[P_REST_TIME] and t < self.params[P_SETTLE]:
                            self.r_t[r] = self.params[P_SETTLE]

    @ti.func
    def _centre_of_mass(self, r):
        s = self.r_vstart[r]
        total = 0.0
        cm = vec3(0.0, 0.0, 0.0)
        for k in range(self.r_vcount[r]):
            mass = self.mat[self.v_mat[s + k], 6]
            cm += self.pose[s + k].xyz * mass
            total += mass
        if total > 0:
            cm /= total
        return cm

    @ti.func
    def _link(self, l, a, b, r, L):
        axis = self.l_axis[l]
        pa = self.pose[a]
        pb = self.pose[b]
        rel = to_x(axis, pb.xyz - pa.xyz)
        q1 = to_x_quat(axis, vec4(pa[3], pa[4], pa[5], pa[6]))
        q2 = to_x_quat(axis, vec4(pb[3], pb[4], pb[5], pb[6]))
        p = rot_inv(q1, rel)
        nq2 = qmul(qconj(q1), q2)
        nom = 0.5 * (pa[7] + pb[7])

        small = self.l_small[l]
        changed = 0
        small_turn = (ti.abs(p[2]) + ti.abs(p[1])) / p[0]
        extend = p[0] / nom
        if small == 0 and nq2[0] > SMALL_ANGLE_W and small_turn < SA_BOND_BEND_RAD and extend < SA_BOND_EXT_PERC:
            small = 1
            changed = 1
        elif small == 1 and (not nq2[0] > SMALLISH_ANGLE_W or small_turn > HYSTERESIS * SA_BOND_BEND_RAD
                             or extend > HYSTERESIS * SA_BOND_EXT_PERC):
            small = 0
            changed = 1
        self.l_small[l] = small

        P = vec3(0.0, 0.0, 0.0)
        A1 = vec3(0.0, 0.0, 0.0)
        A2 = vec3(0.0, 0.0, 0.0)
        total_rot = vec4(1.0, 0.0, 0.0, 0.0)
        if small:
            A2 = to_rotation_vector(nq2)
            P = vec3(p[0] - nom, p[1], p[2])
            total_rot = qconj(q1)
        else:
            align = from_angle_to_pos_x(p)
            total_rot = qmul(align, qconj(q1))
            P = vec3(rel.norm() - nom, 0.0, 0.0)
            A1 = to_rotation_vector(align)
            A2 = to_rotation_vector(qmul(total_rot, q2))

        strain = P[0] / L
        if strain > self.params[P_DIVSTRAIN] or not is_finite(strain):
            self.r_diverged[r] = 1

        k = self.l_pair[l]
        stress = self._stress(k, strain)
        area = L * L
        a2, b1, b2, b3 = self.pair[k, 1], self.pair[k, 2], self.pair[k, 3], self.pair[k, 4]
        F1 = vec3(stress * (area + area) / 2, b1 * P[1] - b2 * (A1[2] + A2[2]), b1 * P[2] + b2 * (A1[1] + A2[1]))
        F2 = -F1
        M1 = vec3(a2 * (A1[0] - A2[0]), b2 * P[2] + b3 * (2 * A1[1] + A2[1]), -b2 * P[1] + b3 * (2 * A1[2] + A2[2]))
        M2 = vec3(a2 * (A2[0] - A1[0]), b2 * P[2] + b3 * (A1[1] + 2 * A2[1]), -b2 * P[1] + b3 * (A1[2] + 2 * A2[2]))

        if changed == 0:
            if self.r_steps[r] > 0:  # Voxelyze's dt is still 0 during the first force update
                zb = 0.5 * self.params[P_ZB]
                inv_dt = 1.0 / self.r_dt[r]
                last = self.l_last[l]
                v = (P - vec3(last[0], last[1], last[2])) * inv_dt
                w1 = (A1 - vec3(last[3], last[4], last[5])) * inv_dt
                w2 = (A2 - vec3(last[6], last[7], last[8])) * inv_dt
                # pair[k, 5:10] = 2 sqrt(a1 m1), 2 sqrt(b1 m1), 2 sqrt(b2 fm1), 2 sqrt(a2 i1), 2 sqrt(b3 i1)
                # pair[k, 10:15] the same for voxel 2
                ca1, cb1, cb2, ca2, cb3 = self.pair[k, 5], self.pair[k, 6], self.pair[k, 7], self.pair[k, 8], self.pair[k, 9]
                F1 += zb * vec3(ca1 * v[0], cb1 * v[1] - cb2 * (w1[2] + w2[2]), cb1 * v[2] + cb2 * (w1[1] + w2[1]))
                M1 += 0.5 * zb * vec3(-ca2 * (w2[0] - w1[0]), cb2 * v[2] + cb3 * (2 * w1[1] + w2[1]),
                                      -cb2 * v[1] + cb3 * (2 * w1[2] + w2[2]))
                da1, db1, db2, da2, db3 = self.pair[k, 10], self.pair[k, 11], self.pair[k, 12], self.pair[k, 13], self.pair[k, 14]
                F2 += zb * vec3(-da1 * v[0], -db1 * v[1] + db2 * (w1[2] + w2[2]), -db1 * v[2] - db2 * (w1[1] + w2[1]))
                M2 += 0.5 * zb * vec3(da2 * (w2[0] - w1[0]), db2 * v[2] + db3 * (w1[1] + 2 * w2[1]),
                                      -db2 * v[1] + db3 * (w1[2] + 2 * w2[2]))
            self.l_last[l] = ti.Vector([P[0], P[1], P[2], A1[0], A1[1], A1[2], A2[0], A2[1], A2[2]], dt=ti.f64)

        F1 = from_x(axis, rot_inv(total_rot, F1))
        F2 = from_x(axis, rot_inv(total_rot, F2))
        M1 = from_x(axis, rot_inv(total_rot, M1))
        M2 = from_x(axis, rot_inv(total_rot, M2))
        self.l_out[l, 0] = ti.Vector([F1[0], F1[1], F1[2], M1[0], M1[1], M1[2]], dt=ti.f64)
        self.l_out[l, 1] = ti.Vector([F2[0], F2[1], F2[2], M2[0], M2[1], M2[2]], dt=ti.f64)

    @ti.func
    def _stress(self, k, strain):
        """Axial stress of a link (Voxelyze UpdateBondStrain, linear materials).

        A mixed link splits its strain between the two materials until their stresses agree
        (at most three refinements), which for linear materials is E_link = 2 E1 E2 / (E1 + E2).
        """
        e1, e2 = self.pair[k, 16], self.pair[k, 17]
        stress = e1 * strain
        if e1 != e2:
            s1 = strain
            s2 = strain
            st1 = e1 * s1
            st2 = e2 * s2
            count = 0
            while ti.abs(st1 - st2) > ti.abs(st1 + st2) * 0.0005 and count < 3:
                s1 = 2 * st2 / (st1 + st2) * s1
                s2 = 2 * st1 / (st1 + st2) * s2
                st1 = e1 * s1
                st2 = e2 * s2
                count += 1
            stress = (st1 + st2) / 2
        return stress

    @ti.func
    def _voxel(self, i, r, L):
        dt = self.r_dt[r]
        t = self.r_t[r]
        m = self.v_mat[i]
        mass, inertia = self.mat[m, 6], self.mat[m, 7]
        c_m, c_i = self.mat[m, 8], self.mat[m, 9]  # 2 sqrt(m E L), 2 sqrt(I E L^3)
        pose = self.pose[i]
        pos = pose.xyz
        q = vec4(pose[3], pose[4], pose[5], pose[6])
        scale = pose[7]
        vel = self.vel[i]
        linmom = self.linmom[i]

        F = -self.params[P_ZS] * vel * c_m
        Mt = vec3(0.0, 0.0, 0.0)
        slots = self.v_slot[i]
        for s in ti.static(range(6)):
            l = slots[s]
            if l >= 0:
                o = self.l_out[l, s % 2]
                F += vec3(o[0], o[1], o[2])
                Mt -= vec3(o[3], o[4], o[5])

        for c in range(self.v_ncand[i]):  # contacts, partners in ascending order as in Voxelyze
            j = self.v_cand[i, c]
            pj = self.pose[j]
            d = pj.xyz - pos
            dist = d.norm()
            overlap = (scale + pj[7]) * 0.75 - dist
            if overlap > 0:
                F += (pos - pj.xyz) / dist * self.pair[m * 5 + self.v_mat[j], 15] * overlap

        F[2] += mass * self.params[P_G]

        if self.params[P_FLOOR] > 0:
            static = 0
            pen = 0.5 * scale - pos[2]
            if pen > 0:
                normal = self.mat[m, 10] * pen  # 2 E L * penetration
                Ff = vec3(0.0, 0.0, normal - self.params[P_ZC] * c_m * vel[2])
                surface_speed = ti.sqrt(vel[0] * vel[0] + vel[1] * vel[1])
                d_fric = self.mat[m, 5] * normal
                if vel[0] == 0 and vel[1] == 0:
                    if ti.sqrt(F[0] * F[0] + F[1] * F[1]) < self.mat[m, 4] * normal:
                        static = 1
                else:
                    if d_fric * dt < mass * surface_speed:
                        angle = ti.atan2(vel[1], vel[0])
                        Ff[0] += -(ti.cos(angle) * d_fric)
                        Ff[1] += -(ti.sin(angle) * d_fric)
                    else:
                        static = 1
                        linmom[0] = 0.0
                        linmom[1] = 0.0
                F += Ff
            if static:
                F[0] = 0.0
                F[1] = 0.0

        mass_inv = self.mat[m, 11]
        inertia_inv = 1.0 / inertia
        linmom += F * dt
        pos += linmom * (dt * mass_inv)

        angmom = self.angmom[i] + Mt * dt
        angmom *= 1.0 - 10.0 * self.params[P_ZS] * inertia_inv * c_i * dt
        w = angmom * inertia_inv
        spin = qmul(0.5 * vec4(0.0, w[0], w[1], w[2]), q)
        q += spin * dt
        ln = ti.sqrt(q[1] * q[1] + q[2] * q[2] + q[3] * q[3] + q[0] * q[0])
        if ln != 0:
            q *= 1.0 / ln
        if q[0] >= 1.0:
            q = vec4(1.0, 0.0, 0.0, 0.0)

        # rest size: Voxelyze actuates with CTE * T(t) and refuses to grow past max_scale or
        # shrink past min_scale (a voxel then keeps its last size)
        nominal = L
        ctrl = 0.0
        if self.params[P_ACT] > 0 and t >= self.params[P_SETTLE]:
            ctrl = self.params[P_TEMP_AMP] * ti.sin(TWO_PI_F32 * (t / self.params[P_PERIOD])) * self.mat[m, 3]
        new_scale = ctrl * nominal + nominal
        if new_scale < scale and new_scale < self.params[P_MINS] * nominal:
            new_scale = scale
        if new_scale > scale and new_scale > self.params[P_MAXS] * nominal:
            new_scale = scale

        self.pose_new[i] = ti.Vector([pos[0], pos[1], pos[2], q[0], q[1], q[2], q[3], new_scale], dt=ti.f64)
        self.linmom[i] = linmom
        self.angmom[i] = angmom
        self.vel[i] = linmom * mass_inv


# --- host side: tables and loading ----------------------------------------------------------

def _tables(config):
    """Per-cell-type and per-material-pair constants (Voxelyze CVX_Voxel / CVX_Bond caches)."""
    from .layout import material_table

    L = config.voxel_size
    base = material_table(config)  # E, density, nu, cte, mu_s, mu_k, mass, inertia
    mat = np.zeros((5, 12))
    mat[:, :8] = base
    E, mass, inertia = base[:, 0], base[:, 6], base[:, 7]
    mat[:, 8] = 2 * np.sqrt(mass * E * L)  # critical damping of a voxel's linear motion
    mat[:, 9] = 2 * np.sqrt(inertia * E * L ** 3)  # ... and of its rotation
    mat[:, 10] = 2 * E * L  # floor contact stiffness (half a voxel in compression)
    with np.errstate(divide="ignore"):
        mat[:, 11] = np.where(mass > 0, 1 / np.where(mass > 0, mass, 1), 0)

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


def _padded(a, n, dtype):
    out = np.zeros((n,) + a.shape[1:], dtype=dtype)
    out[: len(a)] = a
    return out


def load(engine: Engine, batch, config) -> None:
    """Copy a packed batch and a config into the engine's fields and reset the state."""
    mat, pair = _tables(config)
    engine.mat.from_numpy(mat)
    engine.pair.from_numpy(pair)
    engine.params.from_numpy(_params(config))
    engine.n.from_numpy(np.array([batch.n_robots, batch.n_voxels, batch.n_links, len(batch.surf_list)], np.int32))
    R, N, B, S = engine.cap_robots, engine.cap_voxels, engine.cap_links, engine.cap_surface
    i32 = np.int32
    engine.r_dt.from_numpy(_padded(batch.dt, R, np.float64))
    engine.r_vstart.from_numpy(_padded(batch.vox_start, R, i32))
    engine.r_vcount.from_numpy(_padded(batch.vox_count, R, i32))
    engine.r_sstart.from_numpy(_padded(batch.surf_start, R, i32))
    engine.r_scount.from_numpy(_padded(batch.surf_count, R, i32))
    engine.v_robot.from_numpy(_padded(batch.robot, N, i32))
    engine.v_mat.from_numpy(_padded(batch.material, N, i32))
    engine.v_cell.from_numpy(_padded(batch.cell, N, i32))
    engine.v_slot.from_numpy(_padded(batch.link_slot, N, i32))
    engine.v_surface.from_numpy(_padded(batch.surface, N, i32))
    engine.v_nearby.from_numpy(_padded(batch.nearby, N, np.uint64))
    pose = np.zeros((N, 8))
    pose[: batch.n_voxels, :3] = batch.position
    pose[: batch.n_voxels, 3] = 1.0
    pose[: batch.n_voxels, 7] = config.voxel_size
    engine.pose.from_numpy(pose)
    engine.surf_list.from_numpy(_padded(batch.surf_list, S, i32))
    engine.l_a.from_numpy(_padded(batch.link_a, B, i32))
    engine.l_b.from_numpy(_padded(batch.link_b, B, i32))
    engine.l_axis.from_numpy(_padded(batch.link_axis, B, i32))
    engine.l_pair.from_numpy(_padded(batch.link_pair, B, i32))
    engine.reset_state()
