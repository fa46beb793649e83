"""Pictures of soft robots in the paper's colours: voxel bodies, development strips,
and (from simulator trajectories) locomotion snapshots and GIFs.

Everything draws onto matplotlib axes so notebooks can compose figures; nothing here
computes physics or growth.
"""

from __future__ import annotations

import numpy as np

from .materials import CELL_TYPES, NUM_CELL_TYPES, colour_table
from .morphology import validate


def _facecolors(m: np.ndarray, alpha: float) -> np.ndarray:
    """(X, Y, Z, 4) RGBA array for ax.voxels, which indexes [x, y, z]."""
    rgba = np.concatenate([colour_table(), np.ones((NUM_CELL_TYPES, 1))], axis=1)
    rgba[:, 3] = alpha
    return rgba[m.transpose(2, 1, 0)]


def voxels(ax, m, *, alpha: float = 1.0, edgecolor=(0.15, 0.15, 0.15, 0.6), title: str | None = None,
           elev: float = 25.0, azim: float = -60.0):
    """Draw morphology ``m[z, y, x]`` on a 3-D axes (``projection='3d'``) in the paper's colours."""
    arr = validate(m)
    filled = arr.transpose(2, 1, 0) > 0  # ax.voxels wants [x, y, z]
    ax.voxels(filled, facecolors=_facecolors(arr, alpha), edgecolor=edgecolor, linewidth=0.3)
    z, y, x = arr.shape
    ax.set_xlim(0, max(x, y, z)); ax.set_ylim(0, max(x, y, z)); ax.set_zlim(0, max(x, y, z))
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=elev, azim=azim)
    ax.set_axis_off()
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def sheet(ax, m, *, title: str | None = None):
    """Draw a 2-D sheet (shape (1, Y, X)) or the top-down view of a body as an image."""
    arr = validate(m)
    top = arr[0] if arr.shape[0] == 1 else _top_view(arr)
    rgb = colour_table()[top]
    ax.imshow(rgb, origin="lower", interpolation="nearest")
    ax.set_xticks([]); ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _top_view(arr: np.ndarray) -> np.ndarray:
    """Cell type of the highest non-empty voxel in each (y, x) column."""
    filled = arr > 0
    z_top = arr.shape[0] - 1 - np.argmax(filled[::-1], axis=0)
    top = np.take_along_axis(arr, z_top[None], axis=0)[0]
    return np.where(filled.any(0), top, 0)


def legend_handles():
    """Patches naming the four cell types, for a figure legend."""
    from matplotlib.patches import Patch

    return [Patch(facecolor=m.colour, edgecolor="k", label=m.label) for m in CELL_TYPES[1:]]


def development_strip(fig, history, *, titles=None, three_d: bool | None = None):
    """One panel per morphology in ``history`` (e.g. the 11 states of 10 growth steps)."""
    history = [validate(h) for h in history]
    n = len(history)
    if three_d is None:
        three_d = history[0].shape[0] > 1
    axes = []
    for i, m in enumerate(history):
        ax = fig.add_subplot(1, n, i + 1, projection="3d" if three_d else None)
        t = titles[i] if titles else f"step {i}"
        (voxels if three_d else sheet)(ax, m, title=t)
        axes.append(ax)
    return axes


def locomotion_snapshots(ax, pos, material, *, frames=None, view: str = "top", spacing: float = 0.0,
                         size: float = 18.0, title: str | None = None):
    """Draw a robot's voxels at several moments of a simulated run, side by side.

    ``pos`` is (F, voxels, 3) in voxel lengths, ``material`` the voxels' cell types; ``view``
    ``"top"`` projects onto x-y (flat 2D sheets), ``"side"`` onto x-z (3D bodies). Frames are
    drawn where the robot was, lightest first, so motion reads left to right; ``spacing``
    shifts each later frame further along x when the robot barely moves.
    """
    pos = np.asarray(pos)
    material = np.asarray(material, dtype=int)
    frames = list(range(len(pos))) if frames is None else list(frames)
    cols = colour_table()[material]
    j = 1 if view == "top" else 2
    for k, f in enumerate(frames):
        shade = 0.35 + 0.65 * (k + 1) / len(frames)
        ax.scatter(pos[f, :, 0] + k * spacing, pos[f, :, j], s=size, marker="s",
                   c=cols * shade + (1 - shade), edgecolors="none")
    ax.set_aspect("equal")
    ax.set_xlabel("x (voxels)")
    ax.set_ylabel("y (voxels)" if view == "top" else "z (voxels)")
    if title:
        ax.set_title(title, fontsize=9)
    return ax


def _default_view(pos) -> str:
    """``top`` for a flat sheet (the paper's 2D robots), ``side`` for a 3D body."""
    pos = np.asarray(pos)
    return "top" if pos.size and np.ptp(pos[0, :, 2]) < 0.5 else "side"


def _frame_limits(pos, j: int, pad: float = 1.0):
    lo = pos[:, :, [0, j]].min(axis=(0, 1)) - pad
    hi = pos[:, :, [0, j]].max(axis=(0, 1)) + pad
    if j == 2:
        lo[1] = min(lo[1], -0.5)  # keep the floor in view
    return lo, hi


def _draw_frame(ax, p, cols, j, limits, size, floor):
    ax.scatter(p[:, 0], p[:, j], s=size, marker="s", c=cols, edgecolors="none")
    (x0, y0), (x1, y1) = limits
    if floor:
        ax.axhline(0.0, color="0.4", lw=0.8)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])


def locomotion_strip(fig, pos, material, *, times=None, n: int = 6, view: str | None = None,
                     size: float = 12.0, title: str | None = None):
    """``n`` snapshots of a simulated run in panels side by side, on one common frame.

    ``pos`` (F, voxels, 3) and ``times`` (F,) as in ``SimResult.trajectory``; ``material``
    the voxels' cell types in the same (raster) order, e.g. ``m[m > 0]``. ``view`` is
    ``"side"`` (x-z, with the floor) or ``"top"`` (x-y); by default top for flat sheets.
    """
    pos = np.asarray(pos)
    view = view or _default_view(pos)
    j = 1 if view == "top" else 2
    cols = colour_table()[np.asarray(material, dtype=int)]
    limits = _frame_limits(pos, j)
    picks = np.unique(np.linspace(0, len(pos) - 1, n).round().astype(int))
    axes = fig.subplots(1, len(picks), squeeze=False)[0]
    for ax, f in zip(axes, picks):
        _draw_frame(ax, pos[f], cols, j, limits, size, floor=view == "side")
        if times is not None:
            ax.set_title(f"t = {float(times[f]):.2f} s", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    return axes


# --- the deformed surface of a voxel body, for 3D views and GIFs -----------------------------

class SurfaceMesh:
    """The outer faces of a voxel body as quads over shared corner vertices.

    ``vertices`` (F, V, 3) in voxel lengths (x, y, z), one row per frame; ``quads`` (Q, 4)
    vertex indices of each exposed voxel face (a face whose neighbour is empty); ``cell_type``
    (Q,) the material of the voxel a face belongs to. Interior faces are left out, so a body's
    mesh is its skin, and each corner is shared by the faces around it, so the skin deforms
    with the body.
    """

    def __init__(self, vertices, quads, cell_type):
        self.vertices = np.asarray(vertices, dtype=np.float32)
        self.quads = np.asarray(quads, dtype=np.int32).reshape(-1, 4)
        self.cell_type = np.asarray(cell_type, dtype=np.uint8)

    @property
    def triangles(self) -> np.ndarray:
        """(2Q, 3) vertex indices: each quad split along its 0-2 diagonal."""
        q = self.quads
        return np.concatenate([q[:, [0, 1, 2]], q[:, [0, 2, 3]]], axis=0)

    @property
    def triangle_type(self) -> np.ndarray:
        return np.concatenate([self.cell_type, self.cell_type])


_NEIGHBOURS_26 = np.array([(dx, dy, dz) for dz in (-1, 0, 1) for dy in (-1, 0, 1) for dx in (-1, 0, 1)
                           if (dx, dy, dz) != (0, 0, 0)])
_CORNERS = np.array([(x, y, z) for z in (0, 1) for y in (0, 1) for x in (0, 1)])


def _lookup(xyz: np.ndarray, shape_xyz) -> np.ndarray:
    """Grid (X+2, Y+2, Z+2) of voxel indices by lattice position shifted by one (-1: empty)."""
    grid = -np.ones(tuple(np.asarray(shape_xyz) + 2), dtype=np.int64)
    grid[tuple((xyz + 1).T)] = np.arange(len(xyz))
    return grid


def _sum_rows(index, n: int, values: np.ndarray) -> np.ndarray:
    """Rows of ``values`` summed into ``n`` bins by ``index`` (a sparse product, far faster than
    ``np.add.at``)."""
    from scipy.sparse import csr_matrix

    if not len(index):  # nothing to sum (a body of lone voxels has no neighbour pairs)
        return np.zeros((n,) + values.shape[1:])
    flat = values.reshape(len(index), -1)
    s = csr_matrix((np.ones(len(index)), (index, np.arange(len(index)))), shape=(n, len(index)))
    return np.asarray(s @ flat).reshape((n,) + values.shape[1:])


def voxel_rotations(xyz, pos, *, regularise: float = 1e-3) -> np.ndarray:
    """(F, N, 3, 3) orientation of each voxel, fitted to where its neighbours are.

    ``xyz`` (N, 3) lattice positions, ``pos`` (F, N, 3) simulated voxel centres. For each voxel
    the rotation that best maps the lattice offsets to its 26-neighbours onto their present
    offsets (Kabsch's least squares); ``regularise`` pulls directions the neighbours leave open
    (a voxel with one neighbour, a flat sheet's normal) towards the unrotated frame, and a voxel
    with no neighbour keeps the identity. The trajectories record centres only, so this is how
    a tumbling body's cubes turn with it.
    """
    xyz = np.asarray(xyz, dtype=np.int64)
    pos = np.asarray(pos, dtype=np.float64)
    n = len(xyz)
    lut = _lookup(xyz, xyz.max(0) + 1 if n else (0, 0, 0))
    i_idx, j_idx, offs = [], [], []
    for e in _NEIGHBOURS_26:
        j = lut[tuple((xyz + e + 1).T)]
        ok = j >= 0
        i_idx.append(np.flatnonzero(ok)); j_idx.append(j[ok]); offs.append(np.broadcast_to(e, (ok.sum(), 3)))
    i_idx, j_idx = np.concatenate(i_idx), np.concatenate(j_idx)
    offs = np.concatenate(offs).astype(np.float64)
    d = pos[:, j_idx] - pos[:, i_idx]  # (F, P, 3)
    outer = offs[None, :, :, None] * d[:, :, None, :]  # (F, P, 3, 3): e d^T
    h = _sum_rows(i_idx, n, outer.transpose(1, 0, 2, 3)).transpose(1, 0, 2, 3) + regularise * np.eye(3)
    u, _, vt = np.linalg.svd(h)
    v = vt.transpose(0, 1, 3, 2)
    sign = np.sign(np.linalg.det(v @ u.transpose(0, 1, 3, 2)))
    fix = np.ones(h.shape[:2] + (3,))
    fix[..., 2] = np.where(sign == 0, 1.0, sign)
    return (v * fix[..., None, :]) @ u.transpose(0, 1, 3, 2)


def surface_mesh(morphology, pos=None, *, rotate: bool = True) -> SurfaceMesh:
    """The skin of body ``morphology`` (``m[z, y, x]``), at rest or at every frame of ``pos``.

    ``pos`` (F, N, 3) are the simulated voxel centres in the raster order of the body's
    non-empty voxels (``SimResult.trajectory``); without it the mesh is the body at rest on the
    lattice (one frame). A corner's position is the mean, over the voxels that share it, of the
    voxel's centre plus its half-diagonal turned by the voxel's fitted orientation
    (``voxel_rotations``; ``rotate=False`` keeps every voxel unturned).
    """
    m = validate(morphology)
    xyz = np.argwhere(m > 0)[:, ::-1].astype(np.int64)
    if not len(xyz):
        f = 1 if pos is None else len(pos)
        return SurfaceMesh(np.zeros((f, 0, 3)), np.zeros((0, 4)), np.zeros(0))
    shape_xyz = np.array(m.shape[::-1])
    lut = _lookup(xyz, shape_xyz)
    quads, qtype = [], []
    for axis in range(3):
        b, c = [k for k in range(3) if k != axis]
        for side in (0, 1):
            step = np.zeros(3, np.int64)
            step[axis] = 1 if side else -1
            open_ = lut[tuple((xyz + step + 1).T)] < 0
            corners = np.zeros((4, 3), np.int64)
            corners[:, axis] = side
            corners[:, b] = (0, 1, 1, 0)
            corners[:, c] = (0, 0, 1, 1)
            v = np.flatnonzero(open_)
            quads.append(xyz[v, None, :] + corners[None])
            qtype.append(m[xyz[v, 2], xyz[v, 1], xyz[v, 0]])
    quads = np.concatenate(quads)  # (Q, 4, 3) integer corner positions
    qtype = np.concatenate(qtype)
    corners, inverse = np.unique(quads.reshape(-1, 3), axis=0, return_inverse=True)
    quads_v = inverse.reshape(-1, 4)
    if pos is None:
        return SurfaceMesh(corners[None].astype(np.float32), quads_v, qtype)
    pos = np.asarray(pos, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[1:] != (len(xyz), 3):
        raise ValueError(f"pos must be (frames, {len(xyz)}, 3) for this body's {len(xyz)} voxels, "
                         f"got {pos.shape}")
    # every (corner, voxel sharing it) pair, with the corner's offset from that voxel's centre
    vert, vox, off = [], [], []
    for o in _CORNERS:
        j = lut[tuple((corners - o + 1).T)]
        ok = j >= 0
        vert.append(np.flatnonzero(ok)); vox.append(j[ok]); off.append(np.broadcast_to(o - 0.5, (ok.sum(), 3)))
    vert, vox = np.concatenate(vert), np.concatenate(vox)
    off = np.concatenate(off).astype(np.float64)
    if rotate:
        rot = voxel_rotations(xyz, pos)  # (F, N, 3, 3)
        est = pos[:, vox] + np.einsum("fpij,pj->fpi", rot[:, vox], off)
    else:
        est = pos[:, vox] + off[None]
    total = _sum_rows(vert, len(corners), est.transpose(1, 0, 2))
    count = np.bincount(vert, minlength=len(corners))
    return SurfaceMesh((total / count[:, None, None]).transpose(1, 0, 2), quads_v, qtype)


# --- frames and distance of a recorded run ----------------------------------------------------

def pick_frames(times, max_frames: int, *, settle_time: float = 0.0, settle_frames: int = 10) -> np.ndarray:
    """Indices of at most ``max_frames`` recorded frames, evenly spaced in time: up to
    ``settle_frames`` of them while the body settles (nothing moves but gravity), the rest
    once the muscles act, and always the first and last frame."""
    t = np.asarray(times, float)
    if len(t) <= max_frames:
        return np.arange(len(t))
    cut = int(np.searchsorted(t, settle_time))
    n_settle = min(settle_frames, cut, max_frames // 4) if cut > 0 else 0
    picks = []
    if n_settle:
        picks.append(np.searchsorted(t, np.linspace(t[0], t[cut - 1], n_settle)))
    targets = np.linspace(t[min(cut, len(t) - 1)], t[-1], max_frames - n_settle)
    picks.append(np.searchsorted(t, targets))
    idx = np.unique(np.clip(np.concatenate(picks), 0, len(t) - 1))
    return np.unique(np.concatenate([[0], idx, [len(t) - 1]]))


def travelled(times, pos, settle_time: float) -> np.ndarray:
    """(F,) horizontal distance of the centre of mass (all voxels weigh the same) from where it
    was in the last frame before the muscles start at ``settle_time``; 0 while settling. The
    last value is close to the paper's fitness distance, which the simulator takes from the
    settle time itself (the frames need not fall on it)."""
    t = np.asarray(times, float)
    com = np.asarray(pos, float).mean(axis=1)
    ref = com[max(int(np.searchsorted(t, settle_time, side="right")) - 1, 0)]
    d = np.linalg.norm(com[:, :2] - ref[:2], axis=1)
    return np.where(t < settle_time, 0.0, d)


# --- animated GIFs of the 3D skin -------------------------------------------------------------

_LIGHT = np.array([0.35, -0.55, 0.75]) / np.linalg.norm([0.35, -0.55, 0.75])


def _shaded(vertices, quads, cell_type):
    """(Q, 4) RGBA of each quad: its cell type's colour, dimmed by how far it faces from the light."""
    p = vertices[quads]  # (Q, 4, 3)
    normal = np.cross(p[:, 2] - p[:, 0], p[:, 3] - p[:, 1])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-12)
    shade = 0.6 + 0.4 * np.abs(normal @ _LIGHT)
    rgb = colour_table()[cell_type] * shade[:, None]
    return np.concatenate([rgb, np.ones((len(rgb), 1))], axis=1)


def _floor_quads(x0, x1, y0, y1):
    xs, ys = np.arange(np.floor(x0), np.ceil(x1)), np.arange(np.floor(y0), np.ceil(y1))
    gx, gy = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    quads = np.stack([np.stack([gx, gy], 1), np.stack([gx + 1, gy], 1), np.stack([gx + 1, gy + 1], 1),
                      np.stack([gx, gy + 1], 1)], axis=1)
    quads = np.concatenate([quads, np.zeros(quads.shape[:2] + (1,))], axis=2)
    grey = np.where(((gx + gy) % 2)[:, None] == 0, 0.62, 0.80)
    return quads, np.concatenate([np.repeat(grey, 3, axis=1), np.ones((len(gx), 1))], axis=1)


def _draw_skin(ax, vertices, mesh, centre, half, top, caption, elev, azim, floor=True):
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    ax.clear()
    ax.set_axis_off()
    ax.computed_zorder = False  # the floor lies under everything: draw it first, the body over it
    cx, cy = centre
    if floor:
        fq, fc = _floor_quads(cx - half, cx + half, cy - half, cy + half)
        ax.add_collection3d(Poly3DCollection(fq, facecolors=fc, edgecolors="none", zorder=0))
    if len(mesh.quads):
        ax.add_collection3d(Poly3DCollection(vertices[mesh.quads], facecolors=_shaded(vertices, mesh.quads, mesh.cell_type),
                                             edgecolors=(0.1, 0.1, 0.1, 0.25), linewidths=0.25, zorder=1))
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_zlim(0, top)
    ax.set_box_aspect((2 * half, 2 * half, top))
    ax.view_init(elev=elev, azim=azim)
    ax.set_title(caption, fontsize=8, y=0.97)


def _save_gif(path, images, fps: int):
    import imageio.v2 as imageio

    imageio.mimsave(path, images, duration=1000.0 / fps, loop=0)
    return path


def _render_frames(draw, n, *, size, dpi, projection: str | None = "3d"):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=size, dpi=dpi)
    ax = fig.add_axes((0, 0, 1, 1), projection=projection)
    images = []
    try:
        for f in range(n):
            draw(ax, f)
            fig.canvas.draw()
            images.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    finally:
        plt.close(fig)
    return images


def locomotion_gif(path, morphology, pos, times, *, settle_time: float = 0.0, max_frames: int = 80,
                   fps: int = 15, size=(4.0, 3.0), dpi: int = 80, elev: float = 22.0, azim: float = -62.0,
                   title: str = ""):
    """A simulated run as an animated GIF of the body's skin (``surface_mesh``) in the paper's
    colours, the view following the body over a checkerboard floor, with the time and the
    distance travelled since the settle time. ``pos``/``times`` as in ``SimResult.trajectory``;
    frames are thinned to ``max_frames`` as ``view.pick_frames`` does. Returns the path."""
    pos, times = np.asarray(pos), np.asarray(times, float)
    keep = pick_frames(times, max_frames, settle_time=settle_time, settle_frames=4)
    pos, times = pos[keep], times[keep]
    mesh = surface_mesh(morphology, pos)
    dist = travelled(times, pos, settle_time)
    v = mesh.vertices
    com = v.mean(axis=1)[:, :2]
    extent = max(np.ptp(v[:, :, 0], axis=1).max(), np.ptp(v[:, :, 1], axis=1).max())
    half = max(5.0, 0.8 * float(extent))
    top = max(float(v[:, :, 2].max()) + 0.5, 4.0)
    travel = float(np.ptp(com, axis=0).max())
    if travel + extent <= 2.6 * half:  # the whole run fits in a view: keep the camera (and floor) still
        half = max(half, (travel + extent) / 2 + 1.0)
        com = np.broadcast_to((com.min(0) + com.max(0)) / 2, com.shape)
    # else the view follows the body, the floor sliding past (a larger GIF: every frame changes)
    lead = f"{title}: " if title else ""

    def draw(ax, f):
        cap = (f"{lead}t = {times[f]:.2f} s, settling" if times[f] < settle_time else
               f"{lead}t = {times[f]:.2f} s, distance {dist[f]:.1f}")
        _draw_skin(ax, v[f], mesh, com[f], half, top, cap, elev, azim)

    return _save_gif(path, _render_frames(draw, len(times), size=size, dpi=dpi), fps)


def living_gif(path, frames, *, damage_time: float | None = None, settle_time: float = 0.0, max_frames: int = 80,
               fps: int = 12, size=(4.0, 3.0), dpi: int = 80, elev: float = 22.0, azim: float = -62.0,
               title: str = ""):
    """A body that changes as it walks (``softregen.walk_regrow``) as an animated GIF: ``frames``
    a list of {"t", "body" (Z, Y, X), "pos" (voxels, 3) in voxel lengths}, each frame's skin
    drawn from its own body, thinned to ``max_frames`` evenly in time; the view follows the
    body. Returns the path."""
    if not frames:
        raise ValueError("living_gif needs at least one frame")
    frames = [frames[k] for k in pick_frames([f["t"] for f in frames], max_frames, settle_time=settle_time,
                                              settle_frames=2)]
    meshes = [surface_mesh(f["body"], np.asarray(f["pos"])[None]) for f in frames]
    verts = [m.vertices[0] for m in meshes]
    com = np.array([v[:, :2].mean(0) if len(v) else np.zeros(2) for v in verts])
    extent = max(float(np.ptp(v[:, :2], axis=0).max()) if len(v) else 1.0 for v in verts)
    half = max(5.0, 0.8 * extent)
    top = max(max((float(v[:, 2].max()) for v in verts if len(v)), default=1.0) + 0.5, 4.0)
    lead = f"{title}: " if title else ""

    def draw(ax, k):
        t = frames[k]["t"]
        state = ("settling" if t < settle_time else
                 "walking" if damage_time is None or t < damage_time else "regrowing")
        _draw_skin(ax, verts[k], meshes[k], com[k], half, top, f"{lead}t = {t:.2f} s, {state}", elev, azim)

    return _save_gif(path, _render_frames(draw, len(frames), size=size, dpi=dpi), fps)


def regrowth_gif(path, states, labels, *, fps: int = 6, size=(3.6, 3.2), dpi: int = 80, elev: float = 24.0,
                 azim: float = -62.0, hold: int = 4):
    """Morphologies on their lattice, one per frame (growth, a cut, regrowth), as an animated
    GIF with one caption per frame; the first, the cut and the last frame are held ``hold``
    frames so the eye catches them. Returns the path."""
    states = [validate(s) for s in states]
    if len(labels) != len(states):
        raise ValueError(f"{len(states)} states but {len(labels)} labels")
    z, y, x = states[0].shape
    half = max(x, y) / 2 + 1.0
    order = []
    for f, lab in enumerate(labels):
        order += [f] * (hold if f in (0, len(states) - 1) or "damage" in lab else 1)
    meshes = {f: surface_mesh(states[f]) for f in set(order)}

    def draw(ax, k):
        f = order[k]
        _draw_skin(ax, meshes[f].vertices[0], meshes[f], (x / 2, y / 2), half, z + 0.5, labels[f], elev, azim)

    return _save_gif(path, _render_frames(draw, len(order), size=size, dpi=dpi), fps)


# --- the side-view world (softregen.sim2d) ------------------------------------------------------

def side_frame(ax, pos, quads, cell_type, *, xlim=None, top: float | None = None, caption: str = "",
               ground: bool = True):
    """One frame of a side-view body: each voxel the quadrilateral of its four corners
    (``pos`` (corners, 2), ``quads`` (voxels, 4), as ``softregen.sim2d`` records them) in the
    paper's colours, over a floor hatched every voxel length so that motion shows."""
    from matplotlib.collections import PolyCollection

    pos = np.asarray(pos, float)
    colours = colour_table()[np.asarray(cell_type, dtype=np.int64)]
    ax.add_collection(PolyCollection(pos[np.asarray(quads)], facecolors=colours, edgecolors=(0.15, 0.15, 0.15, 0.6),
                                     linewidths=0.5))
    if xlim is None:
        xlim = (pos[:, 0].min() - 1.0, pos[:, 0].max() + 1.0) if len(pos) else (-1.0, 1.0)
    top = top if top is not None else (max(float(pos[:, 1].max()), 1.0) + 1.0 if len(pos) else 2.0)
    if ground:
        ax.axhspan(-0.6, 0.0, color=(0.85, 0.85, 0.85), zorder=0)
        for x in np.arange(np.floor(xlim[0]), np.ceil(xlim[1]) + 1):
            ax.plot([x, x - 0.4], [0.0, -0.5], color=(0.55, 0.55, 0.55), lw=0.6, zorder=0)
    ax.set_xlim(*xlim)
    ax.set_ylim(-0.6, top)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if caption:
        ax.set_title(caption, fontsize=8)


def side_travelled(times, pos, settle_time: float) -> np.ndarray:
    """(F,) distance along the floor of the corners' mean from the last frame before
    ``settle_time``; 0 while settling (the simulator's own distance weighs each corner by its mass)."""
    t = np.asarray(times, float)
    x = np.asarray(pos, float)[:, :, 0].mean(axis=1)
    ref = x[max(int(np.searchsorted(t, settle_time, side="right")) - 1, 0)]
    return np.where(t < settle_time, 0.0, np.abs(x - ref))


def side_view_gif(path, trajectory, *, settle_time: float = 0.0, max_frames: int = 80, fps: int = 15,
                  size=(4.0, 2.4), dpi: int = 80, title: str = ""):
    """A side-view run (one ``softregen.sim2d`` trajectory: ``t``, ``pos``, ``quads``,
    ``cell_type``) as an animated GIF, the view following the body when it walks out of
    the frame, with the time and the distance travelled. Returns the path."""
    times, pos = np.asarray(trajectory["t"], float), np.asarray(trajectory["pos"], float)
    quads, cell_type = trajectory["quads"], trajectory["cell_type"]
    keep = pick_frames(times, max_frames, settle_time=settle_time, settle_frames=4)
    times, pos = times[keep], pos[keep]
    dist = side_travelled(times, pos, settle_time)
    width = max(8.0, float(np.ptp(pos[:, :, 0], axis=1).max()) + 4.0) if pos.shape[1] else 8.0
    top = max(float(pos[:, :, 1].max()) + 1.0, 3.0) if pos.shape[1] else 3.0
    centre = pos[:, :, 0].mean(axis=1) if pos.shape[1] else np.zeros(len(times))
    if np.ptp(centre) + width / 2 <= width:  # the whole run fits: keep the camera still
        centre = np.full_like(centre, (centre.min() + centre.max()) / 2)
        width += float(np.ptp(pos[:, :, 0].mean(axis=1))) if pos.shape[1] else 0.0
    lead = f"{title}: " if title else ""

    def draw(ax, f):
        ax.clear()
        cap = (f"{lead}t = {times[f]:.2f} s, settling" if times[f] < settle_time else
               f"{lead}t = {times[f]:.2f} s, distance {dist[f]:.1f}")
        side_frame(ax, pos[f], quads, cell_type, xlim=(centre[f] - width / 2, centre[f] + width / 2), top=top,
                   caption=cap)

    return _save_gif(path, _render_frames(draw, len(times), size=size, dpi=dpi, projection=None), fps)
