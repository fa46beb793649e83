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

from dataclasses import dataclass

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


# --- damage kinds named on the command line (issue 28: regrowth against the share removed) ------
#
#   sphere:R            a ball of radius R (voxels, >= 1) centred on a random voxel of the body
#   sphere:R@z,y,x      the same ball at a given cell of the grid
#   random:F            a random fraction F (0 < F < 1) of the body's voxels
#   chunk:F             one face-connected region of the body of about F of its voxels, grown from
#                       a random voxel by adding a random frontier voxel at a time
#   ball:F              a sphere at a random voxel of the body whose radius removes about F of it
#                       (``sphere_for_fraction``: the damage sweeps' sphere)
#   cut:SIDE:W          the W outermost layers on one side (the paper's cuts: W = 3)
#   repeat:K:KIND       K rounds of KIND, each followed by regrowth
#
# The bare names of the paper (``left`` ... ``back``, ``sphere``) stay what they were: the cuts
# of width 3 and training's sphere of radius 3 at a centre drawn over the whole grid.


class DamageError(ValueError):
    """A malformed or impossible damage kind (one line, naming the problem)."""


def _number(text: str, what: str, spec: str, kind=float):
    try:
        v = kind(text)
    except ValueError:
        raise DamageError(f"damage {spec!r}: {what} must be {'an integer' if kind is int else 'a number'}, "
                          f"got {text!r}") from None
    if kind is float and not np.isfinite(v):
        raise DamageError(f"damage {spec!r}: {what} must be finite, got {text!r}")
    return v


def _fraction(text: str, spec: str) -> float:
    f = _number(text, "the fraction", spec)
    if not 0.0 < f < 1.0:
        raise DamageError(f"damage {spec!r}: the fraction must be in (0, 1), got {f:g}")
    return f


def _body_voxels(body) -> np.ndarray:
    body = np.asarray(body)
    if body.ndim != 3:
        raise DamageError(f"damage needs a (Z, Y, X) body, got shape {body.shape}")
    return np.argwhere(body != 0)


def _random_voxel(body, rng: np.random.Generator) -> tuple[int, int, int]:
    filled = _body_voxels(body)
    if not len(filled):
        raise DamageError("the body has no voxels to damage")
    return tuple(int(v) for v in filled[rng.integers(len(filled))])


class Damage:
    """A named damage: ``mask(body, rng)`` is the boolean mask of the cells it removes.

    ``rounds`` is how many times it strikes (each followed by regrowth: ``repeat``), ``each``
    the single damage of one round, and ``str()`` gives back the spec it was parsed from.
    """

    @property
    def rounds(self) -> int:
        return 1

    @property
    def each(self) -> "Damage":
        return self

    def mask(self, body, rng: np.random.Generator | None = None) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True)
class Cut(Damage):
    side: str  # one of CUTS
    width: int = 3  # layers removed (the paper's cuts: 3)
    bare: bool = False  # named by the paper's bare side name

    def __str__(self):
        return self.side if self.bare else f"cut:{self.side}:{self.width}"

    def mask(self, body, rng=None):
        shape = np.shape(body)
        axis = _CUT_AXIS[self.side][0]
        if self.width > shape[axis]:
            raise DamageError(f"damage {str(self)!r}: width {self.width} exceeds the {shape[axis]} layers "
                              f"of the grid along the {self.side} side")
        return cut_mask(shape, self.side, self.width)


@dataclass(frozen=True)
class Sphere(Damage):
    radius: float  # voxels (Euclidean, inclusive)
    centre: tuple | None = None  # (z, y, x); None: a random voxel of the body
    bare: bool = False  # the paper's training sphere: radius 3, centre drawn over the whole grid

    def __str__(self):
        if self.bare:
            return "sphere"
        at = "" if self.centre is None else "@" + ",".join(str(c) for c in self.centre)
        return f"sphere:{self.radius:g}{at}"

    def mask(self, body, rng=None):
        shape = np.shape(body)
        centre = self.centre
        if centre is None:
            if rng is None:
                raise DamageError(f"damage {str(self)!r} needs an rng for its centre")
            # The paper's training sphere draws its centre over the grid; a named one hits the body.
            centre = random_centre(shape, rng) if self.bare else _random_voxel(body, rng)
        elif not all(0 <= c < s for c, s in zip(centre, shape)):
            raise DamageError(f"damage {str(self)!r}: centre {tuple(centre)} is outside the "
                              f"{'x'.join(str(s) for s in shape)} grid")
        return sphere_mask(shape, centre, self.radius)


@dataclass(frozen=True)
class RandomFraction(Damage):
    fraction: float  # share of the body's voxels removed, in (0, 1)

    def __str__(self):
        return f"random:{self.fraction:g}"

    def mask(self, body, rng=None):
        if rng is None:
            raise DamageError(f"damage {str(self)!r} needs an rng")
        return random_mask(body, self.fraction, rng)


@dataclass(frozen=True)
class Chunk(Damage):
    fraction: float  # share of the body's voxels in the connected region removed, in (0, 1)

    def __str__(self):
        return f"chunk:{self.fraction:g}"

    def mask(self, body, rng=None):
        if rng is None:
            raise DamageError(f"damage {str(self)!r} needs an rng")
        return chunk_mask(body, self.fraction, rng)


@dataclass(frozen=True)
class SphereShare(Damage):
    fraction: float  # share of the body's voxels a sphere at a random body voxel removes, about

    def __str__(self):
        return f"ball:{self.fraction:g}"

    def mask(self, body, rng=None):
        if rng is None:
            raise DamageError(f"damage {str(self)!r} needs an rng")
        return sphere_for_fraction(body, self.fraction, rng)[0]


@dataclass(frozen=True)
class Repeat(Damage):
    times: int  # rounds of damage, each followed by regrowth
    once: Damage  # the damage of one round

    @property
    def rounds(self) -> int:
        return self.times

    @property
    def each(self) -> Damage:
        return self.once

    def __str__(self):
        return f"repeat:{self.times}:{self.once}"

    def mask(self, body, rng=None):
        raise DamageError(f"damage {str(self)!r} strikes {self.rounds} times with regrowth between: "
                          f"take each round's mask from .each")


def chunk_mask(body, fraction: float, rng: np.random.Generator) -> np.ndarray:
    """One face-connected region of ``round(fraction * voxels)`` body voxels (at least one),
    grown from a random voxel by adding, one at a time, a voxel drawn uniformly from the
    region's face neighbours in the body. Should the voxel's piece run out first, growth goes
    on from a random voxel of what is left (only bodies in several pieces)."""
    body = np.asarray(body)
    filled = _body_voxels(body)
    if not len(filled):
        raise DamageError("the body has no voxels to damage")
    k = max(1, int(round(fraction * len(filled))))
    inside = body != 0
    taken = np.zeros(body.shape, bool)
    frontier: list[tuple] = []
    in_frontier = np.zeros(body.shape, bool)
    count = 0
    steps = ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1))
    while count < k:
        if not frontier:
            left = np.argwhere(inside & ~taken)
            frontier.append(tuple(int(v) for v in left[rng.integers(len(left))]))
            in_frontier[frontier[0]] = True
        i = int(rng.integers(len(frontier)))
        frontier[i], frontier[-1] = frontier[-1], frontier[i]
        cell = frontier.pop()
        taken[cell] = True
        count += 1
        for d in steps:
            n = (cell[0] + d[0], cell[1] + d[1], cell[2] + d[2])
            if all(0 <= a < s for a, s in zip(n, body.shape)) and inside[n] and not in_frontier[n]:
                in_frontier[n] = True
                frontier.append(n)
    return taken


def sphere_for_fraction(body, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, float]:
    """A sphere at a random voxel of the body whose radius removes about ``fraction`` of it.

    Voxels at the same distance from the centre go together, so a ball removes one of a few
    counts: the radius is the one whose count of body voxels is closest to
    ``round(fraction * voxels)`` (the smaller on a tie). Returns (mask, radius).
    """
    filled = _body_voxels(body)
    if not len(filled):
        raise DamageError("the body has no voxels to damage")
    centre = np.array(_random_voxel(body, rng))
    k = max(1, int(round(fraction * len(filled))))
    d2 = ((filled - centre) ** 2).sum(1)
    r2s, counts = np.unique(d2, return_counts=True)
    r2 = int(r2s[np.argmin(np.abs(np.cumsum(counts) - k))])  # the first of the closest, on a tie
    z, y, x = np.ogrid[tuple(slice(0, int(s)) for s in np.shape(body))]
    mask = (z - centre[0]) ** 2 + (y - centre[1]) ** 2 + (x - centre[2]) ** 2 <= r2  # exact, in integers
    return mask, float(np.sqrt(r2))


def parse(spec: str) -> Damage:
    """A damage from its name: one of the grammar above, or a bare paper name."""
    if not isinstance(spec, str) or not spec.strip():
        raise DamageError("damage must be a non-empty name such as left, sphere:2, random:0.3")
    spec = spec.strip()
    if spec in _CUT_AXIS:
        return Cut(spec, 3, bare=True)
    if spec == "sphere":
        return Sphere(3.0, bare=True)
    head, _, rest = spec.partition(":")
    if head == "repeat":
        k, _, inner = rest.partition(":")
        rounds = _number(k, "the number of rounds", spec, int)
        if rounds < 1:
            raise DamageError(f"damage {spec!r}: the number of rounds must be >= 1, got {rounds}")
        if not inner:
            raise DamageError(f"damage {spec!r}: repeat needs a kind to repeat (repeat:K:KIND)")
        each = parse(inner)
        if each.rounds > 1:
            raise DamageError(f"damage {spec!r}: repeat cannot nest")
        return Repeat(rounds, each)
    if head == "sphere" and rest:
        r, at, where = rest.partition("@")
        radius = _number(r, "the radius", spec)
        if radius < 1:
            raise DamageError(f"damage {spec!r}: the radius must be >= 1 voxel, got {radius:g}")
        if not at:
            return Sphere(radius)
        parts = where.split(",")
        if len(parts) != 3:
            raise DamageError(f"damage {spec!r}: the centre must be z,y,x, got {where!r}")
        return Sphere(radius, tuple(_number(p, "a centre coordinate", spec, int) for p in parts))
    if head in ("random", "chunk", "ball") and rest:
        return {"random": RandomFraction, "chunk": Chunk, "ball": SphereShare}[head](_fraction(rest, spec))
    if head == "cut" and rest:
        side, _, w = rest.partition(":")
        if side not in _CUT_AXIS:
            raise DamageError(f"damage {spec!r}: unknown side {side!r}; sides are {', '.join(CUTS)}")
        width = _number(w, "the width", spec, int) if w else 3
        if width < 1:
            raise DamageError(f"damage {spec!r}: the width must be >= 1, got {width}")
        return Cut(side, width)
    raise DamageError(f"unknown damage {spec!r}; name one of {', '.join(CUTS)}, sphere, sphere:R, "
                      f"sphere:R@z,y,x, random:F, chunk:F, ball:F, cut:SIDE:W, repeat:K:KIND")


def removes_everything(body, mask) -> bool:
    """Whether a mask leaves none of the body's voxels (a body with none is left with none)."""
    body = np.asarray(body)
    return not (body.astype(bool) & ~np.asarray(mask, bool)).any()


def apply_batch(states, masks):
    """Damage a batch of NCA states (B, Z, Y, X, C), each with its own (B, Z, Y, X) mask."""
    import torch

    masks = torch.as_tensor(np.asarray(masks, dtype=bool))
    if tuple(masks.shape) != tuple(states.shape[:-1]):
        raise ValueError(f"masks {tuple(masks.shape)} do not match the states' grids {tuple(states.shape[:-1])}")
    out = states.clone()
    out[masks] = 0.0
    out[..., 0][masks] = 1.0
    return out
