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


def write_gif(path, pos, material, *, times=None, view: str | None = None, fps: int = 20,
              size: float = 24.0, dpi: int = 80, max_frames: int = 200):
    """Write a simulated run (``SimResult.trajectory`` of one robot) as an animated GIF.

    Frames are thinned to at most ``max_frames``. Returns the path.
    """
    import imageio.v2 as imageio
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    pos = np.asarray(pos)
    view = view or _default_view(pos)
    j = 1 if view == "top" else 2
    cols = colour_table()[np.asarray(material, dtype=int)]
    limits = _frame_limits(pos, j)
    picks = np.unique(np.linspace(0, len(pos) - 1, min(len(pos), max_frames)).round().astype(int))
    span = limits[1] - limits[0]
    fig, ax = plt.subplots(figsize=(max(2.0, 0.25 * span[0]), max(1.5, 0.25 * span[1])), dpi=dpi)
    images = []
    try:
        for f in picks:
            ax.clear()
            _draw_frame(ax, pos[f], cols, j, limits, size, floor=view == "side")
            if times is not None:
                ax.set_title(f"t = {float(times[f]):.3f} s", fontsize=8)
            fig.canvas.draw()
            images.append(np.asarray(fig.canvas.buffer_rgba())[:, :, :3].copy())
    finally:
        plt.close(fig)
    imageio.mimsave(path, images, duration=1.0 / fps, loop=0)
    return path
