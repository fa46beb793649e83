"""The differentiable 3D neural cellular automaton of the paper's section 4.2 (Fig. 5b).

Each cell of a (Z, Y, X) grid carries a 16-channel state: 5 cell-type logits (empty, soft,
bone, muscle, counter-phase muscle), one alive channel and 10 hidden channels. One update
step, applied to every cell at once:

1. perception: a learned 3x3x3 convolution from C to 3C channels without bias (depthwise,
   one group per channel, in the authors' released models; or a full convolution);
2. update network: 1x1x1 layers with ReLU (two of 32 in the released models, two of 64 in
   the paper's text) and a final linear layer without bias back to C: the state increment;
3. stochastic update: each cell adds its increment with probability ``fire_rate`` (0.5);
4. alive masks: a cell lives if the 3x3x3 max of the alive channel exceeds 0.1 both before
   and after the update; dead cells are all zero except the empty channel, which is 1.

The state is kept channels-last, ``(B, Z, Y, X, C)``, matching ``m[z, y, x]`` morphologies.
A 7x7x7 grid is tiny, so memory traffic and per-operation overhead, not arithmetic, set the
speed. The step works on the state as one (cells, C) matrix: its (B, C, Z, Y, X) view is
channels-last memory, which the oneDNN conv3d takes without a copy, the 1x1x1 layers are
plain matrix products on it, and the alive masks are average pools of the 0/1 alive
indicator. Training runs the unrolled steps as one autograd function: on the CPU the
compiled loops of ``softregen.nca_cpu`` (``_UnrolledCPU``), elsewhere tensor ops with a
hand-written backward (``_Unrolled``); bench/nca_train.py times them and the alternatives.
``conv_step`` is the same step written plainly with ``conv3d`` and ``max_pool3d``; the tests
check that all three agree, values and gradients.
Parameters are stored in Conv3d layout, so a model is also a plain convolutional NCA.
"""

from __future__ import annotations

import functools
import pickle
from dataclasses import asdict, dataclass

import numpy as np
import torch
import torch.nn.functional as F

from .materials import NUM_CELL_TYPES

EMPTY = 0  # index of the empty-type logit
SOFT = 1   # the seed cell's type


@dataclass(frozen=True)
class NCAConfig:
    num_types: int = NUM_CELL_TYPES  # cell-type logits at the front of the state
    num_hidden: int = 10             # hidden channels after the alive channel
    perception: str = "depthwise"    # 3x3x3 perception conv: "depthwise" (released) or "full"
    update_widths: tuple = (32, 32)  # widths of the 1x1x1 ReLU layers (paper text: 64, 64)
    fire_rate: float = 0.5           # probability that a cell applies its update in a step
    alive_threshold: float = 0.1     # alive if the 3x3x3 max of the alive channel exceeds this
    init_std: float = 0.1            # weights ~ N(0, init_std); biases start at zero

    def __post_init__(self):
        if self.perception not in ("depthwise", "full"):
            raise ValueError(f"perception must be 'depthwise' or 'full', got {self.perception!r}")
        if len(self.update_widths) < 1 or any(int(w) < 1 for w in self.update_widths):
            raise ValueError(f"update_widths must be one or more positive ints, got {self.update_widths}")
        if not 0.0 < self.fire_rate <= 1.0:
            raise ValueError(f"fire_rate must be in (0, 1], got {self.fire_rate}")
        object.__setattr__(self, "update_widths", tuple(int(w) for w in self.update_widths))

    @property
    def channels(self) -> int:
        return self.num_types + 1 + self.num_hidden

    @property
    def alive(self) -> int:
        """Index of the alive channel."""
        return self.num_types

    @classmethod
    def released(cls) -> "NCAConfig":
        """The authors' released models: depthwise perception, update widths 32-32."""
        return cls()

    @classmethod
    def paper_text(cls) -> "NCAConfig":
        """The architecture the paper's text describes: full perception, widths 64-64."""
        return cls(perception="full", update_widths=(64, 64))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["update_widths"] = list(self.update_widths)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> "NCAConfig":
        return cls(**{**d, "update_widths": tuple(d["update_widths"])})


def _any_alive(alive: torch.Tensor, grid, threshold: float) -> torch.Tensor:
    """(cells,) bools: whether any cell of each 3x3x3 neighbourhood (cells outside the grid
    count as dead) has an alive value above ``threshold``, for an alive column of a (cells, C)
    state. This is ``max_pool3d(alive) > threshold``, computed as an average pool of the 0/1
    indicator (positive exactly when one neighbour is set): one pooling op instead of the
    separable maxima."""
    B, Z, Y, X = grid
    live = (alive > threshold).to(alive.dtype).view(B, 1, Z, Y, X)
    if min(Z, Y, X) >= 3:
        return F.avg_pool3d(live, 3, stride=1, padding=1).view(-1) > 0
    return F.avg_pool3d(F.pad(live, (1, 1, 1, 1, 1, 1)), 3, stride=1).view(-1) > 0  # (pooling needs >= 3 cells)


class _Net:
    """The parameters of one NCA in the layouts the hand-written step uses, for a batch grid.

    The depthwise perception (output channel ``m c + k`` from input channel ``c``) runs as a
    one-to-one depthwise convolution of the state with each channel repeated ``m`` times:
    oneDNN's depthwise kernel is fast only with one output per input channel (its grouped
    forward and, more so, its backward are several times slower on a 7x7x7 batch). Its input
    gradient is the same one-to-one convolution with the flipped kernels, followed by a 0/1
    matrix that sums each channel's ``m`` outputs.
    """

    def __init__(self, perception, weights, biases, depthwise: bool, grid):
        self.grid = grid
        self.depthwise = depthwise
        self.perception = perception
        self.weights = list(weights)                      # (out, in)
        self.weights_t = [w.t() for w in self.weights]    # (in, out), for addmm
        self.biases = list(biases)
        out_c, in_c = perception.shape[0], perception.shape[1]
        self.channels = out_c // 3 if depthwise else in_c

    @functools.cached_property
    def flipped(self) -> torch.Tensor:
        """The perception kernels for the input gradient (a convolution with flipped kernels)."""
        if self.depthwise:
            return self.perception.flip(2, 3, 4)
        return self.perception.transpose(0, 1).flip(2, 3, 4).contiguous()

    @functools.cached_property
    def fold(self) -> torch.Tensor:
        """(3C, C) 0/1 matrix summing the outputs of each input channel (depthwise)."""
        out_c, C = self.perception.shape[0], self.channels
        fold = torch.zeros(out_c, C, dtype=self.perception.dtype, device=self.perception.device)
        fold[torch.arange(out_c), torch.arange(out_c) // (out_c // C)] = 1.0
        return fold

    def grid5(self, v: torch.Tensor) -> torch.Tensor:
        """The (B, n, Z, Y, X) channels-last view of a (cells, n) matrix."""
        B, Z, Y, X = self.grid
        return v.view(B, Z, Y, X, v.shape[1]).permute(0, 4, 1, 2, 3)

    @staticmethod
    def cells(v5: torch.Tensor) -> torch.Tensor:
        """The (cells, n) matrix of a (B, n, Z, Y, X) tensor (a view when channels-last)."""
        return v5.permute(0, 2, 3, 4, 1).reshape(-1, v5.shape[1])

    def perceive(self, s: torch.Tensor) -> torch.Tensor:
        """(cells, 3C) perception of a (cells, C) state (zero padding outside the grid)."""
        if not self.depthwise:
            return self.cells(F.conv3d(self.grid5(s), self.perception, padding=1))
        M, C = s.shape
        m = self.perception.shape[0] // C
        wide = s[:, :, None].expand(M, C, m).reshape(M, m * C)
        return self.cells(F.conv3d(self.grid5(wide), self.perception, padding=1, groups=m * C))

    def perception_input_grad(self, dp: torch.Tensor, base: torch.Tensor) -> torch.Tensor:
        """``base`` plus the gradient with respect to the state, given dp = d loss / d perception."""
        if not self.depthwise:
            return base + self.cells(F.conv3d(self.grid5(dp), self.flipped, padding=1))
        spread = F.conv3d(self.grid5(dp), self.flipped, padding=1, groups=dp.shape[1])
        return torch.addmm(base, self.cells(spread), self.fold)

    def perception_weight_grad(self, dp: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
        groups = self.channels if self.depthwise else 1
        return torch.ops.aten.convolution_backward(
            self.grid5(dp), self.grid5(s), self.perception, None, [1, 1, 1], [1, 1, 1], [1, 1, 1],
            False, [0, 0, 0], groups, [False, True, False])[1]


def _step(s: torch.Tensor, fire: torch.Tensor, net: _Net, dead: torch.Tensor, config: "NCAConfig",
          saved: list | None = None) -> torch.Tensor:
    """One NCA update of a (cells, C) state; ``fire`` (cells, 1) is the stochastic-update mask.

    The update network runs on the firing cells only (about half; the others add nothing).
    With ``saved``, appends what the backward needs: (state, firing cells, layer inputs, last
    hidden layer, live mask)."""
    thr, a = config.alive_threshold, config.alive
    pre = _any_alive(s[:, a], net.grid, thr)
    firing = fire.view(-1).nonzero().view(-1)
    h = net.perceive(s).index_select(0, firing)
    inputs = [h]
    for i, (w, b) in enumerate(zip(net.weights_t[:-1], net.biases)):
        h = torch.relu(torch.addmm(b, h, w))
        if i < len(net.biases) - 1:
            inputs.append(h)
    s_new = s.index_add(0, firing, h @ net.weights_t[-1])
    live = pre & _any_alive(s_new[:, a], net.grid, thr)
    if saved is not None:
        saved.append((s, firing, inputs, h, live))
    return torch.where(live[:, None], s_new, dead)


def _step_backward(g: torch.Tensor, saved, net: _Net, grads: list, need_state_grad: bool):
    """Backpropagate d loss / d (new state) ``g`` through one step saved by ``_step``: adds the
    parameter gradients to ``grads`` (perception, weights..., biases...) and returns
    d loss / d (old state), or None without ``need_state_grad``."""
    s, firing, inputs, h, live = saved
    g = torch.where(live[:, None], g, 0.0)           # dead cells are constant
    n = len(net.weights)
    g_w, g_b = grads[1:1 + n], grads[1 + n:]
    g_fire = g.index_select(0, firing)
    g_w[-1].addmm_(g_fire.t(), h)
    d = torch.ops.aten.threshold_backward(g_fire @ net.weights[-1], h, 0)
    for i in range(n - 2, -1, -1):
        g_w[i].addmm_(d.t(), inputs[i])
        g_b[i].add_(d.sum(0))
        d = d @ net.weights[i]
        if i > 0:
            d = torch.ops.aten.threshold_backward(d, inputs[i], 0)
    dp = d.new_zeros(s.shape[0], d.shape[1]).index_copy_(0, firing, d)
    grads[0].add_(net.perception_weight_grad(dp, s))
    return net.perception_input_grad(dp, g) if need_state_grad else None


class _Unrolled(torch.autograd.Function):
    """Several NCA steps with a hand-written backward (no autograd graph per operation: on a
    7x7x7 batch the per-operation bookkeeping of autograd costs as much as the arithmetic)."""

    @staticmethod
    def forward(ctx, x, fires, config, grid, *params):
        n = len(config.update_widths) + 1
        net = _Net(params[0], params[1:1 + n], params[1 + n:], config.perception == "depthwise", grid)
        dead = torch.zeros(x.shape[1], dtype=x.dtype, device=x.device)
        dead[EMPTY] = 1.0
        saved = []
        s = x
        for t in range(fires.shape[0]):
            s = _step(s, fires[t], net, dead, config, saved)
        ctx.net, ctx.saved = net, saved
        return s

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        net, saved = ctx.net, ctx.saved
        params = [net.perception, *net.weights, *net.biases]
        grads = [torch.zeros_like(p) for p in params]
        need_x = ctx.needs_input_grad[0]
        g = g.contiguous()
        for t in range(len(saved) - 1, -1, -1):
            g = _step_backward(g, saved[t], net, grads, need_state_grad=t > 0 or need_x)
        del ctx.saved
        return (g if need_x else None, None, None, None, *grads)


COMPILED_CPU = True  # train through softregen.nca_cpu on the CPU (see NCA.forward)


def _cpu_float32(*tensors) -> bool:
    return all(t.device.type == "cpu" and t.dtype == torch.float32 for t in tensors)


@functools.cache
def _compiled_cpu_available() -> bool:
    """Whether softregen.nca_cpu (numba) imports; warns once, and training falls back to the
    tensor-op path, when it does not."""
    try:
        from . import nca_cpu  # noqa: F401
    except ImportError as e:
        import warnings

        warnings.warn(f"softregen.nca_cpu is not importable ({e}); NCA training runs on the slower "
                      "tensor-op path. Install the pinned numba and threadpoolctl (pip install -e .) "
                      "for the compiled CPU loops.", RuntimeWarning, stacklevel=3)
        return False
    return True


class _UnrolledCPU(torch.autograd.Function):
    """The same steps as ``_Unrolled``, run by the compiled loops of ``softregen.nca_cpu``
    (float32 tensors on the CPU): one call forward, one backward."""

    @staticmethod
    def forward(ctx, x, fires, config, grid, *params):
        from . import nca_cpu

        n = len(config.update_widths) + 1
        depthwise = config.perception == "depthwise"
        arrays = [p.detach().numpy() for p in params]
        wp, weights, biases = nca_cpu.pack(arrays[0], arrays[1:1 + n], arrays[1 + n:], depthwise, config.channels)
        nb = nca_cpu.neighbours(tuple(grid))
        fire = (fires.reshape(fires.shape[0], -1) > 0).numpy()
        saved = nca_cpu.forward(x.detach().numpy(), fire, nb, wp, depthwise, weights, biases,
                                np.float32(config.alive_threshold), config.alive, EMPTY)
        ctx.kernel_args = (saved, nb, wp, depthwise, weights, config.channels)
        return torch.from_numpy(saved.final.copy())

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, g):
        from . import nca_cpu

        saved, nb, wp, depthwise, weights, C = ctx.kernel_args
        del ctx.kernel_args
        gx, gwp, gw, gb = nca_cpu.backward(g.contiguous().numpy(), saved, nb, wp, depthwise, weights)
        nca_cpu.release(saved)
        gp, gw = nca_cpu.unpack_grads(gwp, gw, depthwise, C)
        grads = [torch.from_numpy(g) for g in (gp, *gw, *gb)]
        return (torch.from_numpy(gx) if ctx.needs_input_grad[0] else None, None, None, None, *grads)


class NCA(torch.nn.Module):
    """The regeneration NCA. Parameters are in Conv3d layout:

    ``perception`` (3C, 1 or C, 3, 3, 3), then per update layer ``w{i}`` (out, in) and, for the
    ReLU layers, ``b{i}``; the last layer has no bias.
    """

    def __init__(self, config: NCAConfig = NCAConfig(), *, seed: int | None = None):
        super().__init__()
        self.config = config
        C = config.channels
        gen = torch.Generator().manual_seed(0 if seed is None else int(seed))
        std = config.init_std
        groups_in = 1 if config.perception == "depthwise" else C
        self.perception = torch.nn.Parameter(torch.randn(3 * C, groups_in, 3, 3, 3, generator=gen) * std)
        widths = (3 * C, *config.update_widths, C)
        self.weights = torch.nn.ParameterList(
            torch.nn.Parameter(torch.randn(o, i, generator=gen) * std) for i, o in zip(widths[:-1], widths[1:])
        )
        self.biases = torch.nn.ParameterList(
            torch.nn.Parameter(torch.zeros(o)) for o in widths[1:-1]
        )

    # -- stepping ----------------------------------------------------------------------

    def dead_state(self, dtype=torch.float32, device=None) -> torch.Tensor:
        d = torch.zeros(self.config.channels, dtype=dtype, device=device)
        d[EMPTY] = 1.0
        return d

    def forward(self, x: torch.Tensor, steps: int = 1, *, generator: torch.Generator | None = None,
                fire_masks: torch.Tensor | None = None, compiled_cpu: bool | None = None) -> torch.Tensor:
        """Run ``steps`` updates on a (B, Z, Y, X, C) state and return the new state.

        ``generator`` draws the stochastic-update masks; ``fire_masks`` (steps, B, Z, Y, X) of
        bools replaces them (used by the tests to compare against ``conv_step``).

        With gradients, the steps run as one autograd function: on float32 CPU tensors the
        compiled loops of ``softregen.nca_cpu`` (unless ``compiled_cpu`` is False, or
        ``COMPILED_CPU`` is off), otherwise the tensor-op ``_Unrolled``. The two agree to float
        rounding. Without gradients (growth, regrowth, evaluation) the tensor-op step runs.
        """
        cfg = self.config
        if x.ndim != 5 or x.shape[-1] != cfg.channels:
            raise ValueError(f"NCA state must be (B, Z, Y, X, {cfg.channels}), got {tuple(x.shape)}")
        B, Z, Y, X, C = x.shape
        M = B * Z * Y * X
        if fire_masks is not None:
            fires = fire_masks.reshape(steps, M, 1).to(x.dtype)
        else:
            fires = (torch.rand(steps, 1, M, generator=generator, device=x.device) < cfg.fire_rate).to(x.dtype)
            fires = fires.view(steps, M, 1)
        grid = (B, Z, Y, X)
        params = [self.perception, *self.weights, *self.biases]
        s = x.contiguous().view(M, C)
        if torch.is_grad_enabled() and (x.requires_grad or any(p.requires_grad for p in params)):
            compiled = ((compiled_cpu if compiled_cpu is not None else COMPILED_CPU) and _cpu_float32(s, *params)
                        and _compiled_cpu_available())
            s = (_UnrolledCPU if compiled else _Unrolled).apply(s, fires, cfg, grid, *params)
        else:
            net = _Net(self.perception, self.weights, self.biases, cfg.perception == "depthwise", grid)
            dead = self.dead_state(x.dtype, x.device)
            for t in range(steps):
                s = _step(s, fires[t], net, dead, cfg)
        return s.view(B, Z, Y, X, C)

    def conv_step(self, x: torch.Tensor, fire: torch.Tensor) -> torch.Tensor:
        """One update written plainly with conv3d / max_pool3d (reference for the tests)."""
        cfg = self.config
        C = cfg.channels
        h = x.permute(0, 4, 1, 2, 3)                       # (B, C, Z, Y, X)

        def alive(v):
            return F.max_pool3d(v[:, cfg.alive:cfg.alive + 1], 3, stride=1, padding=1) > cfg.alive_threshold

        pre = alive(h)
        groups = C if cfg.perception == "depthwise" else 1
        out = F.conv3d(h, self.perception, padding=1, groups=groups)
        for i, w in enumerate(self.weights):
            out = F.conv3d(out, w[:, :, None, None, None],
                           self.biases[i] if i < len(self.biases) else None)
            if i < len(self.weights) - 1:
                out = torch.relu(out)
        h = h + out * fire[:, None].to(h.dtype)
        life = (pre & alive(h)).to(h.dtype)
        h = h * life
        h[:, EMPTY:EMPTY + 1] = h[:, EMPTY:EMPTY + 1] + (1.0 - life)
        return h.permute(0, 2, 3, 4, 1)


# --- states and morphologies -----------------------------------------------------------------

def centre_cell(shape) -> tuple:
    """The grid centre (z, y, x): where the paper puts the seed."""
    return tuple(int(s) // 2 for s in shape)


def seed_cell(target) -> tuple:
    """Where a target's seed goes: the grid centre when the target fills it (the paper's
    seed), else the target's filled cell nearest to the centre (ties: the first in z, y, x
    order). A seed on an empty cell must grow a bridge of living cells that the loss wants
    empty; most random legged bodies do not fill their centre."""
    target = np.asarray(target)
    c = centre_cell(target.shape)
    if target[c] != EMPTY or not target.any():
        return c
    filled = np.argwhere(target != EMPTY)  # in z, y, x order
    d2 = ((filled - np.array(c)) ** 2).sum(1)
    return tuple(int(v) for v in filled[int(np.argmin(d2))])


def seed_state(shape, config: NCAConfig = NCAConfig(), *, generator: torch.Generator | None = None,
               batch: int | None = None, cell=None) -> torch.Tensor:
    """The single-cell seed: at ``cell`` (default the grid centre) a soft cell (soft logit 1,
    alive 1, hidden uniform in [0, 1)); every other cell dead (empty channel 1, all else 0).

    Returns (Z, Y, X, C), or (batch, Z, Y, X, C) with independent hidden draws.
    """
    Z, Y, X = (int(s) for s in shape)
    if min(Z, Y, X) < 1:
        raise ValueError(f"grid shape must be positive, got {shape}")
    cz, cy, cx = centre_cell(shape) if cell is None else (int(v) for v in cell)
    if not (0 <= cz < Z and 0 <= cy < Y and 0 <= cx < X):
        raise ValueError(f"seed cell {tuple(cell)} is outside the {Z}x{Y}x{X} grid")
    n = 1 if batch is None else int(batch)
    s = torch.zeros(n, Z, Y, X, config.channels)
    s[..., EMPTY] = 1.0
    c = (slice(None), cz, cy, cx)
    s[c + (EMPTY,)] = 0.0
    s[c + (SOFT,)] = 1.0
    s[c + (config.alive,)] = 1.0
    s[c + (slice(config.alive + 1, None),)] = torch.rand(n, config.num_hidden, generator=generator)
    return s[0] if batch is None else s


def types(state: torch.Tensor, config: NCAConfig = NCAConfig()) -> np.ndarray:
    """Morphology (cell-type ids, uint8) of a state: argmax of the type logits, per cell."""
    with torch.no_grad():
        return state[..., :config.num_types].argmax(-1).cpu().numpy().astype(np.uint8)


def grow(model: NCA, shape, steps: int, *, seed: int = 0, record: bool = False, start=None, cell=None):
    """Grow from the seed at ``cell`` (default the centre; a trained model's is its payload's
    ``seed_cell``), or from ``start``, a (Z, Y, X, C) state, for ``steps`` steps, without gradient.

    Returns the final state, or with ``record`` the list of morphologies after each step
    (index 0 is the start) as well.
    """
    gen = torch.Generator().manual_seed(int(seed))
    x = seed_state(shape, model.config, generator=gen, cell=cell) if start is None else start
    x = x[None]
    history = [types(x[0], model.config)]
    with torch.no_grad():
        for _ in range(steps):
            x = model(x, 1, generator=gen)
            if record:
                history.append(types(x[0], model.config))
    return (x[0], history) if record else x[0]


def save_model(model: NCA, path, **extra) -> None:
    """Save weights and config (plus any ``extra`` provenance) atomically."""
    from .provenance import atomic_torch_save

    atomic_torch_save({"config": model.config.to_dict(), "state_dict": model.state_dict(), **extra}, path)


def load_model(path) -> tuple[NCA, dict]:
    """Load a model saved by ``save_model`` (or a training checkpoint); returns (model, payload)."""
    from pathlib import Path

    from .files import load_torch

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no NCA model at {path}")
    payload = load_torch(path, what="a softregen NCA model (model.pt of softregen train-regen)",
                         keys=("config", "state_dict"))
    try:
        model = NCA(NCAConfig.from_dict(payload["config"]))
        model.load_state_dict(payload["state_dict"])
    except (KeyError, RuntimeError, TypeError, EOFError, ValueError, pickle.UnpicklingError) as e:
        raise ValueError(f"{path} is not a softregen NCA model ({e})") from None
    if "target" in payload and "seed_cell" not in payload:
        payload["seed_cell"] = centre_cell(np.shape(payload["target"]))  # models saved before seed_cell
    if "seed_cell" in payload:
        payload["seed_cell"] = tuple(int(v) for v in payload["seed_cell"])
    return model, payload
