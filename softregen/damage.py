"""Damage to robot bodies: the paper's six side cuts, sphere damage and random damage.

Section 4.2 of the paper evaluates regeneration after six cuts, each removing three of the
seven columns of the grid along one of the three axes of its Fig. 2 (left-right,
top-bottom, front-back); training (Algorithm 1) damages pool members with a sphere of
radius 3. Every kind of damage is a boolean mask over the grid; ``apply`` removes the
masked cells from a morphology (type empty) or from an NCA state (all channels zero except
the empty channel, which is 1: the state of a dead cell, so type empty, alive 0, hidden 0).

Array axes of a morphology ``m[z, y, x]`` (z up, against gravity) and the paper's names:

========  ==================  ======================================
cut       array axis          cells removed (width ``w``, default 3)
========  ==================  ======================================
left      x (last axis)       x < w
right     x                   x >= X - w
bottom    z (first axis)      z < w   (the cells on the floor)
top       z                   z >= Z - w
front     y (middle axis)     y < w
back      y                   y >= Y - w
========  ==================  ======================================

The paper's figure defines the names only by picture; this table is the project's reading
of it (x runs left to right and y from front to back as the robots are drawn).
"""

from __future__ import annotations

import numpy as np

CUTS = ("left", "right", "top", "bottom", "front", "back")
KINDS = CUTS + ("sphere",)

# cut -> (array axis of m[z, y, x], removes the low end?)
_CUT_AXIS = {"left": (2, True), "right": (2, False), "bottom": (0, True), "top": (0, False),
             "front": (1, True), "back": (1, False)}


def cut_mask(shape, side: str, width: int = 3) -> np.ndarray:
    """Boolean (Z, Y, X) mask of the ``width`` outermost layers of cells on one ``side``."""
    if side not in _CUT_AXIS:
        raise ValueError(f"unknown cut {side!r}; cuts are {', '.join(CUTS)}")
    shape = tuple(int(s) for s in shape)
    axis, low = _CUT_AXIS[side]
    n = shape[axis]
    if not 0 < width <= n:
        raise ValueError(f"cut width must be in 1..{n} for axis of size {n}, got {width}")
    coord = np.arange(n) < width if low else np.arange(n) >= n - width
    view = [1, 1, 1]
    view[axis] = n
    return np.broadcast_to(coord.reshape(view), shape).copy()


def sphere_mask(shape, centre, radius: float = 3.0) -> np.ndarray:
    """Boolean mask of the cells within ``radius`` (Euclidean, inclusive) of ``centre`` (z, y, x)."""
    if radius < 0:
        raise ValueError(f"sphere radius must be >= 0, got {radius}")
    z, y, x = np.ogrid[tuple(slice(0, int(s)) for s in shape)]
    cz, cy, cx = centre
    return (z - cz) ** 2 + (y - cy) ** 2 + (x - cx) ** 2 <= radius * radius


def random_centre(shape, rng: np.random.Generator) -> tuple[int, int, int]:
    """A sphere centre drawn uniformly over the grid's cells (as in the authors' training)."""
    return tuple(int(rng.integers(0, s)) for s in shape)


def random_mask(m, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """Mask of ``round(fraction * voxels)`` of the morphology's non-empty voxels, drawn at random."""
    m = np.asarray(m)
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"damage fraction must be in [0, 1], got {fraction}")
    filled = np.flatnonzero(m.ravel() != 0)
    k = int(round(fraction * filled.size))
    mask = np.zeros(m.size, dtype=bool)
    mask[rng.choice(filled, size=k, replace=False)] = True
    return mask.reshape(m.shape)


def mask_for(kind: str, shape, *, rng: np.random.Generator | None = None, radius: float = 3.0,
             width: int = 3) -> np.ndarray:
    """Mask for a named kind of damage: one of the six cuts, or ``sphere`` (random centre)."""
    if kind == "sphere":
        if rng is None:
            raise ValueError("sphere damage needs an rng for its centre")
        return sphere_mask(shape, random_centre(shape, rng), radius)
    if kind in _CUT_AXIS:
        return cut_mask(shape, kind, width)
    raise ValueError(f"unknown damage {kind!r}; choose one of {', '.join(KINDS)}")


def apply(target, mask):
    """Remove the masked cells from a morphology or an NCA state.

    ``target`` is a morphology (Z, Y, X) of type ids (numpy), or an NCA state (..., Z, Y, X, C)
    (torch or numpy) whose channel 0 is the empty-type logit. Returns a damaged copy.
    """
    mask = np.asarray(mask, dtype=bool)
    if hasattr(target, "clone"):  # torch state
        import torch

        if tuple(target.shape[-4:-1]) != mask.shape:
            raise ValueError(f"mask shape {mask.shape} does not match state grid {tuple(target.shape[-4:-1])}")
        out = target.clone()
        mt = torch.from_numpy(mask).to(out.device)
        out[..., mt, :] = 0.0
        out[..., mt, 0] = 1.0
        return out
    arr = np.array(target)
    if arr.ndim == 3 and np.issubdtype(arr.dtype, np.integer):
        if arr.shape != mask.shape:
            raise ValueError(f"mask shape {mask.shape} does not match morphology {arr.shape}")
        arr[mask] = 0
        return arr
    if arr.ndim >= 4 and tuple(arr.shape[-4:-1]) == mask.shape:
        arr[..., mask, :] = 0.0
        arr[..., mask, 0] = 1.0
        return arr
    raise ValueError(f"cannot damage an array of shape {arr.shape} and dtype {arr.dtype} with a "
                     f"{mask.shape} mask (expected a morphology or an NCA state)")
