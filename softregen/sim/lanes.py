"""Lane-parallel versions of the link math: each value is a vector of LANES links.

The link kernel works on packets of LANES links at once so that LLVM turns the arithmetic
into SIMD instructions (taichi does not vectorise across loop iterations on the CPU). The
formulas are Voxelyze's (CQuat, CVXS_BondInternal) in its order of operations, except where
noted; branches become selects. Vectors are tuples of lane vectors: ``(x, y, z)`` or
``(w, x, y, z)``.

Every function works for either precision of the engine (f64 packets of 4, f32 packets of 8):
the vectors' type comes from the caller, and the engine compiles its kernels with taichi's
default float type set to its own, so that the literals here take that type too.
"""

import taichi as ti


@ti.func
def sub3(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


# The link frame: a link along y or z is turned onto x by a quarter turn, exactly (a
# permutation with a sign change). ``axis`` is the packet's (a runtime value, the same for
# every lane), so one copy of the link code serves all three axes.

@ti.func
def to_x(axis, v):
    on_y, on_z = axis == 1, axis == 2
    return (ti.select(on_y, v[1], ti.select(on_z, v[2], v[0])),
            ti.select(on_y, -v[0], v[1]),
            ti.select(on_z, -v[0], v[2]))


@ti.func
def to_x_quat(axis, q):
    on_y, on_z = axis == 1, axis == 2
    return (q[0],
            ti.select(on_y, q[2], ti.select(on_z, q[3], q[1])),
            ti.select(on_y, -q[1], q[2]),
            ti.select(on_z, -q[1], q[3]))


@ti.func
def from_x(axis, v):
    on_y, on_z = axis == 1, axis == 2
    return (ti.select(on_y, -v[1], ti.select(on_z, -v[2], v[0])),
            ti.select(on_y, v[0], v[1]),
            ti.select(on_z, v[0], v[2]))


@ti.func
def rot_inv(q, f):
    """Rotate f by the inverse of q (CQuat::RotateVec3DInv)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    tw = x * f[0] + y * f[1] + z * f[2]
    tx = w * f[0] - y * f[2] + z * f[1]
    ty = w * f[1] + x * f[2] - z * f[0]
    tz = w * f[2] - x * f[1] + y * f[0]
    return (tw * x + tx * w + ty * z - tz * y,
            tw * y - tx * z + ty * w + tz * x,
            tw * z + tx * y - ty * x + tz * w)


@ti.func
def conj_mul(a, b):
    """conj(a) * b."""
    return (a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3],
            a[0] * b[1] - a[1] * b[0] - a[2] * b[3] + a[3] * b[2],
            a[0] * b[2] + a[1] * b[3] - a[2] * b[0] - a[3] * b[1],
            a[0] * b[3] - a[1] * b[2] + a[2] * b[1] - a[3] * b[0])


@ti.func
def inv_rotation_matrix(q):
    """Rows of the matrix of rot_inv(q, .)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    ww, xx, yy, zz = w * w, x * x, y * y, z * z
    xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
    return ((ww + xx - yy - zz, 2 * (xy + wz), 2 * (xz - wy)),
            (2 * (xy - wz), ww - xx + yy - zz, 2 * (yz + wx)),
            (2 * (xz + wy), 2 * (yz - wx), ww - xx - yy + zz))


@ti.func
def mat_vec(R, v):
    return (R[0][0] * v[0] + R[0][1] * v[1] + R[0][2] * v[2],
            R[1][0] * v[0] + R[1][1] * v[1] + R[1][2] * v[2],
            R[2][0] * v[0] + R[2][1] * v[1] + R[2][2] * v[2])


@ti.func
def small_factor(w, sl, pos, conditioned: ti.template()):
    """Voxelyze's small-angle factor angle / sin(angle / 2) ~ 2 sqrt(2 - 2w) / sqrt(sl).

    In float32 both 2 - 2w and sl = 1 - w^2 are differences of numbers near 1, with errors of
    tens of percent for the 1e-3 rad turns of a loaded beam, and w rounds to 1 below 5e-4 rad;
    ``conditioned`` evaluates the same expression as 2 sqrt(2 / (1 + w)), equal in exact
    arithmetic and accurate in float32, for every w > -1.
    """
    f = 0.0 * w
    if ti.static(conditioned):
        ok = w > -1.0
        f = ti.select(ok, 2.0 * ti.sqrt(2.0 / ti.select(ok, 1.0 + w, 1.0)), 0.0)
    else:
        f = ti.select(pos, 2.0 * ti.sqrt((2.0 - 2.0 * w) / ti.select(pos, sl, 1.0)), 0.0)
    return f


@ti.func
def small_rotation_vector(q, conditioned: ti.template()):
    """to_rotation_vector for quaternions within the small-angle range (sl < SLTHRESH_ACOS2SQRT)."""
    sl = 1.0 - q[0] * q[0]
    w = ti.min(q[0], 1.0)
    f = small_factor(w, sl, sl > 0, conditioned)
    return q[1] * f, q[2] * f, q[3] * f


@ti.func
def rotation_vector(q, slthresh: ti.template(), W: ti.template(), conditioned: ti.template()):
    """to_rotation_vector: axis * angle of quaternion q, lane by lane.

    Below slthresh (rotations under ~5.6 degrees) Voxelyze uses acos(w) ~ sqrt(2 - 2w); the
    exact acos is evaluated only in the lanes that need it.
    """
    sl = 1.0 - q[0] * q[0]
    w = ti.min(q[0], 1.0)
    f = small_factor(w, sl, sl > 0, conditioned)
    need = sl >= slthresh
    if need.any():
        for j in ti.static(range(W)):
            if need[j]:
                f[j] = 2.0 * ti.acos(w[j]) / ti.sqrt(sl[j])
    return q[1] * f, q[2] * f, q[3] * f


@ti.func
def from_angle_to_pos_x(v, small_rad: ti.template(), cos_discard: ti.template()):
    """Quaternion turning v onto +x (CQuat::FromAngleToPosX), lane by lane.

    Voxelyze takes the half angle from acos and sin/cos; here from the equivalent
    cos(t/2) = sqrt((1 + nx) / 2), sin(t/2) / sin(t) = 1 / sqrt(2 (1 + nx)), which needs no
    trigonometry and agrees to rounding.
    """
    yx = v[1] / v[0]
    zx = v[2] / v[0]
    near = (yx < small_rad) & (yx > -small_rad) & (zx < small_rad) & (zx > -small_rad)
    qy = 0.5 * zx
    qz = -0.5 * yx
    ln = ti.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    zero = ln == 0
    inv = 1.0 / ti.select(zero, 1.0, ln)
    nx, ny, nz = v[0] * inv, v[1] * inv, v[2] * inv
    flip = nx < cos_discard  # (anti)parallel to -x: a half turn about y
    h = ti.sqrt(ti.select(flip, 1.0, 2.0 * (1.0 + nx)))
    w = ti.select(near, 1.0 + 0.5 * (-qy * qy - qz * qz), ti.select(flip, 0.0, 0.5 * h))
    y = ti.select(near, qy, ti.select(flip, 1.0, nz / h))
    z = ti.select(near, qz, ti.select(flip, 0.0, -ny / h))
    w = ti.select(zero, 1.0, w)
    y = ti.select(zero, 0.0, y)
    z = ti.select(zero, 0.0, z)
    return w, 0.0 * w, y, z


@ti.func
def qmul(a, b):
    return (a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])
