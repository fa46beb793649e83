"""Evolvable growth NCAs: the development of a soft robot from one cell (paper section 3).

Each cell of the growth grid holds a cell type (0-4) and an alpha ("maturation") value. At
every development step a cell looks at its Moore neighbourhood (3x3 in 2D, 3x3x3 in 3D) of
(type, alpha) pairs, divided by 3, and a small network maps those 18 or 54 numbers to six
outputs: the new type is the argmax of the first five, the new alpha the sigmoid of the last.
A cell is alive only if some alpha in its neighbourhood exceeds 0.1; dead cells become empty
(alpha 0, and for the recurrent network a zero memory). Updates are synchronous and
deterministic. Development starts from one soft passive cell (type 1, alpha 1) in the centre
and runs 10 steps; the 11 states are kept for the paper's development strips (Figs. 3a, 4a).

Two update networks, as in the paper and the authors' code:

* feed-forward ``ff``: Linear(in, 64)-tanh-Linear(64, 64)-tanh-Linear(64, 6);
* recurrent ``lstm``: Linear(in, 32)-tanh-LSTM(32 -> 64)-Linear(64, 6), where every cell
  keeps its own LSTM memory (h, c) across steps. As in the authors' code the memory starts
  at ones and is reset to zero in dead cells.

A genome is the flat vector of the network's weights, laid out exactly as
``torch.nn.utils.parameters_to_vector`` lays out the equivalent torch modules (weight
(out, in), then bias, layer by layer; LSTM gates in torch's i, f, g, o order).

The whole population grows at once: every step is a handful of batched matrix products
(``torch.bmm``) over per-individual weights, with no Python loop over individuals or cells.
Cells dead in every individual are skipped, which saves the first steps most of their work.

Grids: 2D robots grow on a 7x7 sheet (zero padding outside), 3D robots on a 9x9x9 grid
whose one-cell border is never updated, as in the authors' code; the body is the updated
region, 1x7x7 or 7x7x7 in ``m[z, y, x]`` order. In 3D the authors' code also emptied, after
growth, every voxel without a face neighbour (single voxels and voxels touching the rest
only along an edge or corner); ``prune_unattached`` does the same.
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import asdict, dataclass, replace

import numpy as np
import torch

from .materials import NUM_CELL_TYPES, SOFT

NETWORKS = ("ff", "lstm")


@dataclass(frozen=True)
class GrowthConfig:
    """How a growth NCA develops a body; presets ``paper_2d`` and ``paper_3d``."""

    dim: int = 3  # 2 (flat sheet) or 3
    network: str = "ff"  # "ff" (feed-forward) or "lstm" (recurrent, per-cell memory)
    grid: int = 9  # cells per side of the growth grid
    margin: int = 1  # border cells never updated (3D: 1, so 7x7x7 of 9x9x9 grow)
    steps: int = 10  # development steps (the history holds steps + 1 states)
    hidden: int = 64  # hidden width (ff: both layers; lstm: the LSTM's memory)
    lstm_input: int = 32  # lstm only: width of the tanh layer feeding the LSTM
    lstm_init: float = 1.0  # lstm only: initial h and c of every cell (authors' code: ones)
    input_scale: float = 1.0 / 3.0  # the network sees (type, alpha) * input_scale
    alive_threshold: float = 0.1  # a cell lives if some neighbourhood alpha exceeds this
    prune_unattached: bool = True  # empty voxels with no face neighbour after growth

    def __post_init__(self):
        if self.dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {self.dim!r}")
        if self.network not in NETWORKS:
            raise ValueError(f"network must be one of {NETWORKS}, got {self.network!r}")
        if self.grid < 1 or self.margin < 0 or self.grid - 2 * self.margin < 1:
            raise ValueError(f"grid {self.grid} with margin {self.margin} leaves no cell to grow")
        if (self.grid - 2 * self.margin) % 2 == 0:
            raise ValueError(f"the grown region ({self.grid - 2 * self.margin} cells a side) "
                             "must be odd so that the seed sits in its centre")
        if self.steps < 0:
            raise ValueError(f"steps must be >= 0, got {self.steps}")

    @classmethod
    def paper_2d(cls, network: str = "ff") -> "GrowthConfig":
        """7x7 sheet, 3x3 neighbourhood (18 inputs), 10 steps."""
        return cls(dim=2, network=network, grid=7, margin=0, prune_unattached=False)

    @classmethod
    def paper_3d(cls, network: str = "ff") -> "GrowthConfig":
        """9x9x9 grid of which the inner 7x7x7 grows, 3x3x3 neighbourhood (54 inputs), 10 steps."""
        return cls(dim=3, network=network, grid=9, margin=1, prune_unattached=True)

    @classmethod
    def paper(cls, dim: int, network: str = "ff") -> "GrowthConfig":
        if dim not in (2, 3):
            raise ValueError(f"dim must be 2 or 3, got {dim!r}")
        return cls.paper_2d(network) if dim == 2 else cls.paper_3d(network)

    def replace(self, **changes) -> "GrowthConfig":
        return replace(self, **changes)

    def to_dict(self) -> dict:
        return asdict(self)

    @property
    def side(self) -> int:
        """Cells per side of the body (the updated region)."""
        return self.grid - 2 * self.margin

    @property
    def body_shape(self) -> tuple[int, int, int]:
        """Shape ``(z, y, x)`` of a grown morphology: (1, 7, 7) in 2D, (7, 7, 7) in 3D."""
        s = self.side
        return (1, s, s) if self.dim == 2 else (s, s, s)

    @property
    def num_inputs(self) -> int:
        return 2 * 3 ** self.dim

    @property
    def num_outputs(self) -> int:
        return NUM_CELL_TYPES + 1

    @property
    def num_params(self) -> int:
        return sum(math.prod(shape) for _, shape in param_layout(self))


def param_layout(config: GrowthConfig) -> list[tuple[str, tuple[int, ...]]]:
    """Names and shapes of the weights, in genome order (torch's parameters_to_vector order)."""
    n_in, n_out, h = config.num_inputs, config.num_outputs, config.hidden
    if config.network == "ff":
        return [("l1.weight", (h, n_in)), ("l1.bias", (h,)),
                ("l2.weight", (h, h)), ("l2.bias", (h,)),
                ("l3.weight", (n_out, h)), ("l3.bias", (n_out,))]
    k = config.lstm_input
    return [("l1.weight", (k, n_in)), ("l1.bias", (k,)),
            ("lstm.weight_ih", (4 * h, k)), ("lstm.weight_hh", (4 * h, h)),
            ("lstm.bias_ih", (4 * h,)), ("lstm.bias_hh", (4 * h,)),
            ("l2.weight", (n_out, h)), ("l2.bias", (n_out,))]


def unflatten(genomes: torch.Tensor, config: GrowthConfig) -> dict[str, torch.Tensor]:
    """Views of a (P, num_params) genome batch as per-individual weights (P, *shape)."""
    out, i = {}, 0
    for name, shape in param_layout(config):
        n = math.prod(shape)
        out[name] = genomes[:, i:i + n].reshape(genomes.shape[0], *shape)
        i += n
    return out


@dataclass(frozen=True)
class Development:
    """Result of growing a population: final bodies and, if asked for, the whole history."""

    morphology: np.ndarray  # (P, Z, Y, X) uint8: the grown bodies (after pruning, if any)
    types: np.ndarray | None = None  # (P, steps + 1, Z, Y, X) uint8 cell types per step
    alpha: np.ndarray | None = None  # (P, steps + 1, Z, Y, X) float32 alpha per step

    def __len__(self) -> int:
        return len(self.morphology)


def _as_genome_batch(genomes, config: GrowthConfig) -> torch.Tensor:
    g = torch.as_tensor(np.asarray(genomes, dtype=np.float32) if not torch.is_tensor(genomes) else genomes)
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[1] != config.num_params:
        raise ValueError(
            f"genomes must have shape (population, {config.num_params}) for a {config.dim}D "
            f"{config.network} growth NCA, got {tuple(g.shape)}")
    if not torch.isfinite(g).all():
        raise ValueError("genomes hold non-finite weights (nan or inf)")
    return g.to(torch.float32).contiguous()


@functools.lru_cache(maxsize=None)
def _layout(config: GrowthConfig):
    """Flat indices for gathering neighbourhoods from a (P, 2 * cells) padded state.

    The state of a population is one (P, 2 * Gp**dim) tensor: all types, then all alphas, on
    the growth grid padded by one empty cell a side (Gp = grid + 2). Returns the padded flat
    positions of the N updated cells (raster order z, y, x), the (N, 2 * 3**dim) indices of
    their neighbourhoods (27 types then 27 alphas in 3D, each in raster order of the 3x3x3
    offsets, as the authors flattened them, then the constant 1), the seed's position and
    the number of padded cells.
    """
    d, m, s, gp = config.dim, config.margin, config.side, config.grid + 2
    strides = np.array([gp ** (d - 1 - k) for k in range(d)])
    cells = np.stack(np.meshgrid(*[np.arange(s)] * d, indexing="ij"), -1).reshape(-1, d) + m + 1
    offsets = np.stack(np.meshgrid(*[np.arange(-1, 2)] * d, indexing="ij"), -1).reshape(-1, d)
    region = cells @ strides
    hood = (cells[:, None, :] + offsets[None]) @ strides  # (N, 3**d) padded positions
    # A last column indexes a constant 1 kept at the end of the state, so that the first
    # layer's bias rides along in its matrix product.
    one = np.full((len(cells), 1), 2 * gp ** d)
    idx = np.concatenate([hood, hood + gp ** d, one], axis=1)
    centre = int((np.full(d, config.grid // 2 + 1)) @ strides)
    return torch.as_tensor(region), torch.as_tensor(idx), centre, gp ** d


def _linear(x: torch.Tensor, w: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Per-individual affine map: x (P, N, in), w (P, out, in), b (P, out) -> (P, N, out)."""
    return torch.baddbmm(b[:, None, :], x, w.transpose(1, 2))


# Biases ride inside the matrix products: every layer's input ends in a constant 1, and a
# layer feeding another tanh layer gets one extra unit whose pre-activation is this value, so
# that its tanh is exactly 1.0 in float32 and carries the 1 on to the next layer.
_ONE_UNIT = 20.0


def _augment(w: torch.Tensor, b: torch.Tensor, carry_one: bool) -> torch.Tensor:
    """(P, out, in) weights and (P, out) bias -> (P, in + 1, out [+ 1]), ready for x @ w."""
    w = torch.cat([w, b[:, :, None]], dim=2)
    if carry_one:
        one = torch.zeros((w.shape[0], 1, w.shape[2]), dtype=w.dtype)
        one[:, 0, -1] = _ONE_UNIT
        w = torch.cat([w, one], dim=1)
    return w.transpose(1, 2).contiguous()


def _prepare(params: dict, config: GrowthConfig) -> dict:
    """The per-chunk weights in the form the step uses (inputs scaled once, biases folded)."""
    w1 = _augment(params["l1.weight"] * config.input_scale, params["l1.bias"], carry_one=True)
    if config.network == "ff":
        return {"w1": w1, "w2": _augment(params["l2.weight"], params["l2.bias"], carry_one=True),
                "w3": _augment(params["l3.weight"], params["l3.bias"], carry_one=False)}
    w_ih = _augment(params["lstm.weight_ih"], params["lstm.bias_ih"] + params["lstm.bias_hh"], carry_one=False)
    return {"w1": w1, "w_ih": w_ih, "w_hh": params["lstm.weight_hh"].transpose(1, 2).contiguous(),
            "w2": params["l2.weight"], "b2": params["l2.bias"]}


def _ff(w, x):
    h = torch.tanh(torch.bmm(x, w["w1"]))
    h = torch.tanh(torch.bmm(h, w["w2"]))
    return torch.bmm(h, w["w3"])


def _lstm(w, x, h, c):
    """One LSTM step per cell (torch's equations, gate order i, f, g, o)."""
    x = torch.tanh(torch.bmm(x, w["w1"]))
    gates = torch.baddbmm(torch.bmm(x, w["w_ih"]), h, w["w_hh"])
    i, f, g, o = gates.chunk(4, dim=2)
    c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
    h = torch.sigmoid(o) * torch.tanh(c)
    return _linear(h, w["w2"], w["b2"]), h, c


def prune_unattached(bodies: np.ndarray) -> np.ndarray:
    """Empty every voxel of (P, Z, Y, X) bodies that has no non-empty face neighbour."""
    filled = np.pad(bodies > 0, [(0, 0), (1, 1), (1, 1), (1, 1)])
    c = filled[:, 1:-1, 1:-1, 1:-1]
    touching = np.zeros_like(c)
    for axis in (1, 2, 3):
        for shift in (-1, 1):
            touching |= np.roll(filled, shift, axis=axis)[:, 1:-1, 1:-1, 1:-1]
    return np.where(c & touching, bodies, 0).astype(np.uint8)


# Individuals grown together in one batch of tensor ops. The whole population is split into
# chunks only so that each chunk's activations stay in the CPU cache (1.5-5x faster than one
# population-wide batch on the 2-core development machine). The widest activation is the
# LSTM's gates, (chunk, cells, 4 x hidden): on a 7x7x7 body 8 individuals keep them near 3 MB,
# 1.1-1.3x faster than 64 (bench/growth_speed.py --chunk 64 8 --regrow BODY, from the seed and
# after a cut); the results do not depend on the chunk (every product is per individual).
CHUNK = 64
CHUNK_LSTM_3D = 8


def default_chunk(config: GrowthConfig) -> int:
    """Individuals per batch of tensor ops for ``config`` (see CHUNK)."""
    return CHUNK_LSTM_3D if config.network == "lstm" and config.dim == 3 else CHUNK


@contextlib.contextmanager
def _torch_threads(n: int | None):
    """Run torch ops with ``n`` intra-op threads, restoring the previous setting after."""
    before = torch.get_num_threads()
    if n is not None and n != before:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


@torch.no_grad()
def grow(genomes, config: GrowthConfig, *, history: bool = False, chunk: int | None = None,
         threads: int | None = None, start=None) -> Development:
    """Grow every genome of a (P, num_params) batch for ``config.steps`` steps.

    Returns the final bodies as (P, Z, Y, X) uint8 morphologies; with ``history=True`` also
    the cell types and alphas of the body region at every step (step 0 is the seed). The
    history is the raw development: ``prune_unattached`` applies to the final bodies only.

    ``threads`` sets torch's thread count for the call (default: torch's setting, but one
    thread for a batch smaller than CHUNK, whose ops are too small to share: on a busy
    machine, waiting for a second thread costs far more than it saves). ``chunk``: individuals
    per batch of tensor ops (default ``default_chunk(config)``); it changes the speed only.

    ``start`` replaces the single-cell seed by a given body, ``(types, alpha)`` of the body
    region's shape, for every genome: regrowth of a damaged body (paper section 4.1). An LSTM's
    memory then starts at ``lstm_init`` in the cells with alpha > 0 and at zero elsewhere.
    ``start`` arrays of shape (P, *body shape) give each genome its own start (many damaged
    bodies regrown by one genome repeated: the damage sweeps).
    """
    g = _as_genome_batch(genomes, config)
    if start is not None:
        start = _as_start(start, config, len(g))
    if chunk is None:
        chunk = default_chunk(config)
    elif isinstance(chunk, bool) or not isinstance(chunk, int) or chunk < 1:
        raise ValueError(f"chunk must be a positive number of individuals, got {chunk!r}")
    if threads is None and len(g) < CHUNK:
        threads = 1
    with _torch_threads(threads):
        parts = [_grow_batch(g[i:i + chunk], config, history, _start_slice(start, i, chunk))
                 for i in range(0, max(len(g), 1), chunk)]
    body = np.concatenate([q[0] for q in parts])
    if config.prune_unattached:
        body = prune_unattached(body)
    if not history:
        return Development(morphology=body)
    return Development(morphology=body, types=np.concatenate([q[1] for q in parts]),
                       alpha=np.concatenate([q[2] for q in parts]))


def _alive(state: torch.Tensor, config: GrowthConfig, cells_padded: int) -> torch.Tensor:
    """(P, N): does some alpha in each updated cell's neighbourhood exceed the threshold?

    A separable 3-wide max over each axis of the padded alpha grid, cheaper than reducing
    the gathered neighbourhoods.
    """
    d, gp, m, s = config.dim, config.grid + 2, config.margin, config.side
    a = state[:, cells_padded:2 * cells_padded].view(state.shape[0], *(gp,) * d)
    for axis in range(1, d + 1):
        n = a.shape[axis] - 2
        a = torch.maximum(torch.maximum(a.narrow(axis, 0, n), a.narrow(axis, 1, n)), a.narrow(axis, 2, n))
    # Index i of the result is the window centred on grid cell i.
    return a[(slice(None),) + (slice(m, m + s),) * d].reshape(state.shape[0], -1) > config.alive_threshold


def _start_slice(start, i: int, n: int):
    """The starts of genomes i..i+n: a shared start (1D per part) is everyone's."""
    if start is None or start[0].ndim == 1:
        return start
    return start[0][i:i + n], start[1][i:i + n]


def _as_start(start, config: GrowthConfig, population: int | None = None) -> tuple[torch.Tensor, torch.Tensor]:
    """Validate a ``(types, alpha)`` start state and flatten it in the body region's order:
    (cells,) for one start shared by all, (population, cells) for one start per genome."""
    try:
        types, alpha = start
    except (TypeError, ValueError):
        raise ValueError("start must be a (types, alpha) pair of arrays") from None
    types, alpha = np.asarray(types), np.asarray(alpha, dtype=np.float32)
    shape = config.body_shape
    per = types.ndim == len(shape) + 1
    want = ((population,) if per else ()) + shape
    if types.shape != want or alpha.shape != want:
        raise ValueError(f"start types and alpha must both have the body shape {shape} (or one per genome, "
                         f"{(population,) + shape}), got {types.shape} and {alpha.shape}")
    if not np.issubdtype(types.dtype, np.integer) or types.min() < 0 or types.max() >= NUM_CELL_TYPES:
        raise ValueError(f"start types must be integer cell type ids 0-{NUM_CELL_TYPES - 1}")
    if not np.isfinite(alpha).all():
        raise ValueError("start alpha holds non-finite values")
    flat = (len(types), -1) if per else (-1,)
    return (torch.as_tensor(types.reshape(flat).astype(np.float32)), torch.as_tensor(alpha.reshape(flat)))


def _grow_batch(g: torch.Tensor, config: GrowthConfig, history: bool, start=None):
    """Develop one batch of genomes: every step is a gather and a few batched matrix products."""
    params = _prepare(unflatten(g, config), config)
    p, k = g.shape[0], 3 ** config.dim
    region, idx, centre, cells_padded = _layout(config)
    n = len(region)
    shape = config.body_shape

    state = torch.zeros((p, 2 * cells_padded + 1), dtype=torch.float32)  # types, alphas, 1
    state[:, -1] = 1.0
    if start is None:
        state[:, centre] = float(SOFT)
        state[:, cells_padded + centre] = 1.0
    else:
        state[:, region] = start[0]
        state[:, cells_padded + region] = start[1]
    if config.network == "lstm":
        h = torch.full((p, n, config.hidden), config.lstm_init)
        c = torch.full((p, n, config.hidden), config.lstm_init)
        if start is not None:  # memory reset to zero where the body was removed
            gone = (start[1] <= 0).expand(p, -1)
            h[gone] = 0.0
            c[gone] = 0.0
    full_idx = idx.reshape(1, -1).expand(p, -1)
    hist_t, hist_a = [], []

    def record():
        if history:
            hist_t.append(state[:, region].to(torch.uint8))
            hist_a.append(state[:, cells_padded + region])

    record()
    for _ in range(config.steps):
        x = torch.gather(state, 1, full_idx).view(p, n, 2 * k + 1)  # (P, N, 2 * 3**d + 1)
        alive = _alive(state, config, cells_padded)  # (P, N)
        # Only cells alive in some individual need the network (dead cells become empty);
        # early in development that is a small box around the seed.
        anyone = alive.any(dim=0)
        every = bool(anyone.all())
        if not every:
            cells = anyone.nonzero().squeeze(1)
            x, live = x[:, cells], alive[:, cells]
        else:
            live = alive
        if config.network == "ff":
            out = _ff(params, x)
        else:
            out, h_new, c_new = _lstm(params, x, h if every else h[:, cells], c if every else c[:, cells])
            keep = live[..., None]
            if every:
                h, c = torch.where(keep, h_new, 0.0), torch.where(keep, c_new, 0.0)
            else:
                h, c = torch.zeros_like(h), torch.zeros_like(c)
                h[:, cells] = torch.where(keep, h_new, 0.0)
                c[:, cells] = torch.where(keep, c_new, 0.0)
        new_t = torch.where(live, out[..., :NUM_CELL_TYPES].argmax(dim=2).to(torch.float32), 0.0)
        new_a = torch.where(live, torch.sigmoid(out[..., NUM_CELL_TYPES]), 0.0)
        if not every:
            new_t = torch.zeros((p, n)).index_copy_(1, cells, new_t)
            new_a = torch.zeros((p, n)).index_copy_(1, cells, new_a)
        state = state.clone()
        state.index_copy_(1, region, new_t)
        state.index_copy_(1, cells_padded + region, new_a)
        record()

    body = state[:, region].to(torch.uint8).reshape(p, *shape).numpy()
    if not history:
        return body, None, None
    return (body, torch.stack(hist_t, dim=1).reshape(p, -1, *shape).numpy(),
            torch.stack(hist_a, dim=1).reshape(p, -1, *shape).numpy())


def grow_one(genome, config: GrowthConfig, *, history: bool = True) -> Development:
    """Grow one genome; the result's arrays keep a leading population axis of length 1."""
    g = np.asarray(genome, dtype=np.float32)
    if g.ndim != 1:
        raise ValueError(f"a genome is a flat weight vector, got shape {g.shape}")
    return grow(g[None], config, history=history)


def random_genomes(n: int, config: GrowthConfig, rng: np.random.Generator, scale: float = 0.1) -> np.ndarray:
    """``n`` genomes with weights N(0, 1) * scale, the paper's initial population."""
    return (rng.standard_normal((n, config.num_params)) * scale).astype(np.float32)
