"""The unrolled NCA steps of training (paper Algorithm 1) as compiled CPU loops (numba).

``softregen.nca`` trains through these kernels on the CPU. They compute exactly the step that
``nca.NCA.conv_step`` writes plainly (perception, update network, stochastic update, alive
masks), forward for all steps in one call and backward in another, but do only the work that
can matter:

- the perception and the update network run on the firing cells only (the others add
  nothing), so the 3x3x3 perception is computed at about half the cells;
- the backward runs on the cells that fired *and* stayed alive; every other cell's update is
  discarded by the alive mask or was never applied, so its gradient is exactly zero;
- the depthwise perception's input and weight gradients are one loop over those cells' 27
  neighbours, instead of a transposed convolution and a weight convolution over the grid.

On a 7x7x7 batch of 5 the per-operation cost of a tensor library (dispatch, allocation,
autograd) was as large as the arithmetic; here a training iteration is two calls. The dense
update layers are BLAS matrix products (``np.dot``). The cells are rows of a (cells, C)
matrix, row ``((b Z + z) Y + y) X + x``; a row ``M`` (one past the last cell) stands for the
zero-padded outside of the grid.

Layouts (``pack``, ``unpack_grads``): update layers are ``(in, out)`` matrices, the transposes
of the (out, in) parameters. The depthwise perception ``wp[k, o]`` (27, 3C) is Conv3d weight
``[o, 0, kz, ky, kx]`` with ``k = 9 kz + 3 ky + kx``; its output ``o`` reads input channel
``o // 3``, so the loops read a "wide" copy of the state with each channel repeated 3 times.
The full perception ``wp[k C + c, o]`` (27 C, 3C) is ``[o, c, kz, ky, kx]``.
"""

from __future__ import annotations

import functools
import threading

import numpy as np
import scipy.linalg.cython_blas  # noqa: F401  (the BLAS that numba's np.dot calls; loaded before threadpoolctl looks)
import threadpoolctl
from numba import njit
from numba.typed import List


@functools.lru_cache(maxsize=16)
def neighbours(grid) -> np.ndarray:
    """(M, 27) int32 rows of each cell's 3x3x3 neighbours in a (B, Z, Y, X) batch, in the
    Conv3d kernel order; a neighbour outside the grid is row M."""
    B, Z, Y, X = grid
    N = Z * Y * X
    z, y, x = np.meshgrid(np.arange(Z), np.arange(Y), np.arange(X), indexing="ij")
    z, y, x = z.ravel(), y.ravel(), x.ravel()
    cols = []
    for dz in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for dx in (-1, 0, 1):
                zz, yy, xx = z + dz, y + dy, x + dx
                inside = (zz >= 0) & (zz < Z) & (yy >= 0) & (yy < Y) & (xx >= 0) & (xx < X)
                cols.append(np.where(inside, (zz * Y + yy) * X + xx, -1))
    local = np.stack(cols, 1)                                   # (N, 27), -1 outside
    rows = local[None] + (np.arange(B) * N)[:, None, None]
    rows = np.where(local[None] < 0, B * N, rows).reshape(B * N, 27)
    rows = rows.astype(np.int32)
    rows.flags.writeable = False
    return rows


def pack(perception: np.ndarray, weights, biases, depthwise: bool, channels: int):
    """The kernels' layouts of an NCA's parameters (numpy float32 arrays in Conv3d layout)."""
    P = perception.shape[0]
    if depthwise:
        wp = np.ascontiguousarray(perception.reshape(P, 27).T)
    else:
        wp = np.ascontiguousarray(perception.reshape(P, channels, 27).transpose(2, 1, 0).reshape(27 * channels, P))
    return wp, List([np.ascontiguousarray(w.T) for w in weights]), List([np.ascontiguousarray(b) for b in biases])


def unpack_grads(gwp: np.ndarray, gw, depthwise: bool, channels: int):
    """The gradients of ``pack``'s perception and (in, out) weights back in the parameters'
    layouts: (Conv3d perception, [(out, in) weights])."""
    P = gwp.shape[1]
    if depthwise:
        gp = np.ascontiguousarray(gwp.T).reshape(P, 1, 3, 3, 3)
    else:
        gp = np.ascontiguousarray(gwp.reshape(27, channels, P).transpose(2, 1, 0)).reshape(P, channels, 3, 3, 3)
    return gp, [np.ascontiguousarray(np.asarray(w).T) for w in gw]


@njit(cache=True)
def _any_alive(live, nb, out):
    """out[i] = whether any 3x3x3 neighbour j of cell i has live[j] (live[M] is False)."""
    for i in range(nb.shape[0]):
        v = False
        for k in range(27):
            if live[nb[i, k]]:
                v = True
                break
        out[i] = v


@njit(cache=True)
def _widen(s, m, wide):
    """wide[i, c m + q] = s[i, c] for the real cells (row M of ``wide`` stays zero)."""
    M, C = s.shape[0] - 1, s.shape[1]
    w = wide[:M].reshape((M, C, m))
    for i in range(M):
        for c in range(C):
            for q in range(m):
                w[i, c, q] = s[i, c]


@njit(cache=True)
def _im2col(s, nb, cells, X):
    """X[r, k C + c] = s[neighbour k of cells[r], c] (zero outside)."""
    C = s.shape[1]
    for r in range(cells.shape[0]):
        i = cells[r]
        for k in range(27):
            n = nb[i, k]
            for c in range(C):
                X[r, k * C + c] = s[n, c]


@njit(cache=True)
def _perceive(s, wide, nb, cells, wp, depthwise, out):
    """out[r] = perception of cells[r] from the state ``s`` ((M + 1, C), row M zero); the
    depthwise perception reads ``wide``, the state repeated m times along each row."""
    M, P = nb.shape[0], wp.shape[1]
    if depthwise:
        for r in range(cells.shape[0]):
            i = cells[r]
            row = out[r]
            for o in range(P):
                row[o] = 0.0
            for k in range(27):
                n = nb[i, k]
                if n == M:
                    continue
                w = wp[k]
                x = wide[n]
                for o in range(P):
                    row[o] += w[o] * x[o]
    else:
        X = np.empty((cells.shape[0], wp.shape[0]), np.float32)
        _im2col(s, nb, cells, X)
        np.dot(X, wp, out)


@functools.cache
def _blas() -> threadpoolctl.ThreadpoolController:
    return threadpoolctl.ThreadpoolController()


class Saved:
    """What the forward saves for the backward: ``states`` (T + 1, M + 1, C) (the input of each
    step, then the final state; row M zero), ``lives`` (T, M) (each step's alive mask), the
    firing cells of all steps ``fidx`` with step offsets ``foff`` (T + 1,), and ``acts``, per
    update layer its input at the firing cells (the perception for layer 0, then the ReLU
    outputs).

    The arrays are views into a workspace that is reused by later forwards once the backward
    has run (``release``): allocating and first touching some 30 MB per training step cost
    more than a third of the forward's time in page faults.
    """

    def __init__(self, key, steps: int, cells: int, width_in: int, widths):
        C, P = key[1], key[2]
        self.key, self.capacity = key, steps
        self._states = np.zeros((steps + 1, cells + 1, C), np.float32)
        self._lives = np.zeros((steps, cells), np.bool_)
        self._fidx = np.zeros(steps * cells, np.int32)
        self._foff = np.zeros(steps + 1, np.int64)
        self._acts = List([np.zeros((steps * cells, w), np.float32) for w in (P, *widths)])

    def views(self, steps: int):
        return self._states[:steps + 1], self._lives[:steps], self._fidx, self._foff[:steps + 1], self._acts

    @property
    def final(self) -> np.ndarray:
        """The (M, C) state after the last step (a view)."""
        return self.states[-1, :-1]


_free: dict = {}
_free_lock = threading.Lock()


def _workspace(steps: int, cells: int, channels: int, width_in: int, widths) -> Saved:
    key = (cells, channels, width_in, tuple(widths))
    with _free_lock:
        spare = _free.get(key, [])
        for i, ws in enumerate(spare):
            if ws.capacity >= steps:
                return spare.pop(i)
    return Saved(key, max(steps, 64), cells, width_in, widths)


def release(saved: Saved) -> None:
    """Hand a forward's workspace back for reuse, once its backward has run."""
    with _free_lock:
        spare = _free.setdefault(saved.key, [])
        if len(spare) < 4:
            spare.append(saved)


def forward(s0, fires, nb, wp, depthwise, weights, biases, thr, alive, empty) -> Saved:
    """Run ``fires.shape[0]`` steps from the (M, C) state ``s0``; ``fires`` (T, M) bools.
    BLAS runs on one thread: the products are too small to split (a second thread doubles the
    CPU time and gains nothing)."""
    T, M = fires.shape
    saved = _workspace(T, M, s0.shape[1], wp.shape[1], [w.shape[1] for w in weights[:-1]])
    saved.states, saved.lives, saved.fidx, saved.foff, saved.acts = saved.views(T)
    with _blas().limit(limits=1, user_api="blas"):
        _forward(s0, fires, nb, wp, depthwise, weights, biases, thr, alive, empty,
                 saved.states, saved.lives, saved.fidx, saved.foff, saved.acts)
    return saved


def backward(g, saved: Saved, nb, wp, depthwise, weights):
    """Gradients of a loss with d loss / d (final state) ``g`` (M, C) through the steps that
    ``forward`` saved: (d loss / d s0, d wp, [d weights (in, out)], [d biases])."""
    with _blas().limit(limits=1, user_api="blas"):
        return _backward(g, saved.states, saved.lives, saved.foff, saved.fidx, saved.acts, nb, wp,
                         depthwise, weights)


@njit(cache=True)
def _forward(s0, fires, nb, wp, depthwise, weights, biases, thr, alive, empty,
             states, lives, fidx, foff, acts):
    """The steps, written into a ``Saved`` workspace's arrays (see there)."""
    T, M = fires.shape
    C = s0.shape[1]
    P = wp.shape[1]
    L = len(weights)
    foff[0] = 0
    for t in range(T):
        r = foff[t]
        for i in range(M):
            if fires[t, i]:
                fidx[r] = i
                r += 1
        foff[t + 1] = r
    for i in range(M):
        for c in range(C):
            states[0, i, c] = s0[i, c]
    for t in range(T + 1):
        for c in range(C):
            states[t, M, c] = 0.0
    flag = np.zeros(M + 1, np.bool_)
    pre = np.empty(M, np.bool_)
    post = np.empty(M, np.bool_)
    wide = np.zeros((M + 1, P), np.float32)
    for t in range(T):
        s, nxt = states[t], states[t + 1]
        lo, hi = foff[t], foff[t + 1]
        cells = fidx[lo:hi]
        for i in range(M):
            flag[i] = s[i, alive] > thr
        _any_alive(flag, nb, pre)
        if depthwise:
            _widen(s, P // C, wide)
        h = acts[0][lo:hi]
        _perceive(s, wide, nb, cells, wp, depthwise, h)
        for layer in range(L - 1):
            out = acts[layer + 1][lo:hi]
            np.dot(h, weights[layer], out)
            b = biases[layer]
            for r in range(out.shape[0]):
                for o in range(out.shape[1]):
                    v = out[r, o] + b[o]
                    out[r, o] = v if v > 0.0 else 0.0
            h = out
        u = np.dot(h, weights[L - 1])
        for i in range(M):
            for c in range(C):
                nxt[i, c] = s[i, c]
        for r in range(cells.shape[0]):
            i = cells[r]
            for c in range(C):
                nxt[i, c] += u[r, c]
        for i in range(M):
            flag[i] = nxt[i, alive] > thr
        _any_alive(flag, nb, post)
        for i in range(M):
            lv = pre[i] and post[i]
            lives[t, i] = lv
            if not lv:
                for c in range(C):
                    nxt[i, c] = 0.0
                nxt[i, empty] = 1.0


@njit(cache=True)
def _backward(g, states, lives, foff, fidx, acts, nb, wp, depthwise, weights):
    """See ``backward``."""
    T, M = lives.shape
    C = g.shape[1]
    P = wp.shape[1]
    m = P // C
    L = len(weights)
    G = g.copy()
    gwp = np.zeros_like(wp)
    gw = List()
    for layer in range(L):
        gw.append(np.zeros_like(weights[layer]))
    gb = List()
    for layer in range(L - 1):
        gb.append(np.zeros(weights[layer].shape[1], np.float32))
    wide = np.zeros((M + 1, P), np.float32)
    dwide = np.zeros((M + 1, P), np.float32)
    for t in range(T - 1, -1, -1):
        live = lives[t]
        for i in range(M):
            if not live[i]:
                for c in range(C):
                    G[i, c] = 0.0               # dead cells are constant
        lo, hi = foff[t], foff[t + 1]
        na = 0
        for r in range(lo, hi):
            if live[fidx[r]]:
                na += 1
        rows = np.empty(na, np.int64)           # rows of acts: fired and stayed alive
        cells = np.empty(na, np.int32)
        j = 0
        for r in range(lo, hi):
            if live[fidx[r]]:
                rows[j] = r
                cells[j] = fidx[r]
                j += 1
        d = np.empty((na, C), np.float32)
        for j in range(na):
            for c in range(C):
                d[j, c] = G[cells[j], c]
        for layer in range(L - 1, -1, -1):
            a = acts[layer]
            h = np.empty((na, a.shape[1]), np.float32)
            for j in range(na):
                for o in range(a.shape[1]):
                    h[j, o] = a[rows[j], o]
            gw[layer] += np.dot(h.T, d)
            if layer < L - 1:
                gb[layer] += np.sum(d, axis=0)
            d = np.dot(d, weights[layer].T)
            if layer > 0:                       # through the ReLU that made h
                for j in range(na):
                    for o in range(h.shape[1]):
                        if h[j, o] <= 0.0:
                            d[j, o] = 0.0
        s = states[t]
        if depthwise:
            _widen(s, m, wide)
            dwide[:] = 0.0
            for j in range(na):
                i = cells[j]
                dp = d[j]
                for k in range(27):
                    n = nb[i, k]
                    if n == M:
                        continue
                    w = wp[k]
                    x = wide[n]
                    gk = gwp[k]
                    dx = dwide[n]
                    for o in range(P):
                        gk[o] += dp[o] * x[o]
                    for o in range(P):
                        dx[o] += w[o] * dp[o]
            dw = dwide[:M].reshape((M, C, m))
            for n in range(M):                  # each state channel's m perception channels
                for c in range(C):
                    acc = np.float32(0.0)
                    for q in range(m):
                        acc += dw[n, c, q]
                    G[n, c] += acc
        else:
            X = np.empty((na, wp.shape[0]), np.float32)
            _im2col(s, nb, cells, X)
            gwp += np.dot(X.T, d)
            dX = np.dot(d, wp.T)
            for j in range(na):
                i = cells[j]
                for k in range(27):
                    n = nb[i, k]
                    if n == M:
                        continue
                    for c in range(C):
                        G[n, c] += dX[j, k * C + c]
    return G, gwp, gw, gb
