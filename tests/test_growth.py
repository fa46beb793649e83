"""The batched growth NCA against a cell-by-cell reference, and its invariants."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from torch.nn.utils import vector_to_parameters

from softregen import growth
from softregen.growth import GrowthConfig


def _modules(config: GrowthConfig):
    """The update network as ordinary torch modules, in genome parameter order."""
    if config.network == "ff":
        return torch.nn.ModuleDict({
            "l1": torch.nn.Linear(config.num_inputs, config.hidden),
            "l2": torch.nn.Linear(config.hidden, config.hidden),
            "l3": torch.nn.Linear(config.hidden, config.num_outputs)})
    return torch.nn.ModuleDict({
        "l1": torch.nn.Linear(config.num_inputs, config.lstm_input),
        "lstm": torch.nn.LSTMCell(config.lstm_input, config.hidden),
        "l2": torch.nn.Linear(config.hidden, config.num_outputs)})


@torch.no_grad()
def reference_grow(genome, config: GrowthConfig):
    """The paper's rule written out cell by cell, with torch's own Linear and LSTM."""
    net = _modules(config)
    vector_to_parameters(torch.as_tensor(genome, dtype=torch.float32), net.parameters())
    d, g, m = config.dim, config.grid, config.margin
    types = np.zeros((g,) * d)
    alpha = np.zeros((g,) * d)
    centre = (g // 2,) * d
    types[centre], alpha[centre] = 1, 1.0
    memory = {}
    history = []
    cells = list(itertools.product(range(m, g - m), repeat=d))

    def body_of(t):
        sl = tuple(slice(m, g - m) for _ in range(d))
        return t[sl].reshape(config.body_shape).astype(np.uint8)

    history.append(body_of(types))
    for _ in range(config.steps):
        new_t, new_a = np.zeros_like(types), np.zeros_like(alpha)
        new_memory = {}
        pt, pa = np.pad(types, 1), np.pad(alpha, 1)
        for cell in cells:
            window = tuple(slice(i, i + 3) for i in cell)  # padded index i + 1 is the centre
            x = np.concatenate([pt[window].ravel(), pa[window].ravel()]) / 3.0
            if pa[window].max() <= config.alive_threshold:
                continue  # dead: empty, alpha 0, memory 0
            x = torch.as_tensor(x, dtype=torch.float32)[None]
            if config.network == "ff":
                out = net["l3"](torch.tanh(net["l2"](torch.tanh(net["l1"](x)))))
            else:
                h, c = memory.get(cell, (torch.full((1, config.hidden), config.lstm_init),) * 2)
                h, c = net["lstm"](torch.tanh(net["l1"](x)), (h, c))
                new_memory[cell] = (h, c)
                out = net["l2"](h)
            new_t[cell] = int(out[0, :5].argmax())
            new_a[cell] = float(torch.sigmoid(out[0, 5]))
        # From the first step on, every dead cell's memory is zero.
        memory = {cell: new_memory.get(cell, (torch.zeros(1, config.hidden),) * 2) for cell in cells}
        types, alpha = new_t, new_a
        history.append(body_of(types))
    return np.stack(history)


def _small(config: GrowthConfig) -> GrowthConfig:
    """A 3D config small enough for the cell-by-cell reference."""
    return config.replace(grid=7, margin=1, steps=4) if config.dim == 3 else config


@pytest.mark.parametrize("dim,network", [(2, "ff"), (2, "lstm"), (3, "ff"), (3, "lstm")])
def test_batched_growth_matches_cell_by_cell_reference(dim, network):
    config = _small(GrowthConfig.paper(dim, network)).replace(prune_unattached=False)
    rng = np.random.default_rng(dim * 10 + len(network))
    # Weights of scale 1 make cells die as well as grow, exercising the alive rule.
    genomes = growth.random_genomes(3, config, rng, scale=1.0)
    dev = growth.grow(genomes, config, history=True)
    for i, genome in enumerate(genomes):
        np.testing.assert_array_equal(dev.types[i], reference_grow(genome, config))
    np.testing.assert_array_equal(dev.types[:, -1], dev.morphology)


@pytest.mark.parametrize("dim,network", [(2, "ff"), (3, "lstm")])
def test_parameter_layout_is_torchs(dim, network):
    config = GrowthConfig.paper(dim, network)
    assert config.num_params == sum(p.numel() for p in _modules(config).parameters())
    assert config.num_inputs == (18 if dim == 2 else 54)


def test_paper_sizes():
    c2, c3 = GrowthConfig.paper_2d(), GrowthConfig.paper_3d()
    assert c2.body_shape == (1, 7, 7) and c3.body_shape == (7, 7, 7)
    assert c3.grid == 9 and c2.steps == c3.steps == 10


@pytest.mark.parametrize("dim,network", [(2, "ff"), (2, "lstm"), (3, "ff"), (3, "lstm")])
def test_development_starts_from_one_soft_cell_and_spreads_one_cell_per_step(dim, network):
    config = GrowthConfig.paper(dim, network)
    genomes = growth.random_genomes(8, config, np.random.default_rng(1), scale=0.5)
    dev = growth.grow(genomes, config, history=True)
    assert dev.types.shape == (8, config.steps + 1, *config.body_shape)
    seed = np.zeros(config.body_shape, np.uint8)
    c = config.side // 2
    seed[(0, c, c) if dim == 2 else (c, c, c)] = 1
    assert (dev.types[:, 0] == seed).all()
    assert dev.alpha[:, 0].sum() == 8 and dev.alpha[:, 0].max() == 1.0
    # A cell can only come alive next to a living one: after k steps nothing lies farther
    # than k cells (Chebyshev) from the seed.
    coords = np.indices(config.body_shape).reshape(3, -1).T
    centre = np.array(seed.nonzero()).ravel()
    dist = np.abs(coords - centre).max(1).reshape(config.body_shape)
    for k in range(config.steps + 1):
        assert (dev.alpha[:, k][:, dist > k] == 0).all()
        assert (dev.types[:, k][:, dist > k] == 0).all()
    assert ((dev.alpha >= 0) & (dev.alpha <= 1)).all()


def _constant_genome(config: GrowthConfig, type_bias: int | None, alpha_bias: float) -> np.ndarray:
    """Zero weights; the output biases pick one cell type and a fixed alpha everywhere."""
    g = np.zeros(config.num_params, np.float32)
    name = "l3.bias" if config.network == "ff" else "l2.bias"
    i = 0
    for n, shape in growth.param_layout(config):
        size = int(np.prod(shape))
        if n == name:
            if type_bias is not None:
                g[i + type_bias] = 5.0
            g[i + 5] = alpha_bias
        i += size
    return g


@pytest.mark.parametrize("network", ["ff", "lstm"])
def test_constant_rule_fills_the_reachable_region(network):
    config = GrowthConfig.paper_2d(network)
    muscle = _constant_genome(config, 3, 0.0)  # type 3 everywhere alive, alpha 0.5
    dev = growth.grow(muscle[None], config, history=True)
    assert (dev.morphology == 3).all()  # 10 steps reach the whole 7x7 sheet
    assert np.allclose(dev.alpha[0, -1], 0.5)


def test_low_alpha_kills_the_body_after_one_step():
    config = GrowthConfig.paper_3d()
    dying = _constant_genome(config, 2, -20.0)  # bone, alpha ~ 2e-9 < 0.1
    dev = growth.grow(dying[None], config, history=True)
    assert (dev.types[0, 1] == 2).sum() == 27  # the seed's 3x3x3 neighbourhood, alive once
    assert (dev.types[0, 2:] == 0).all() and (dev.morphology == 0).all()


def test_zero_genome_grows_an_empty_body():
    config = GrowthConfig.paper_3d("lstm")
    dev = growth.grow(np.zeros((1, config.num_params), np.float32), config)
    assert (dev.morphology == 0).all()  # argmax of equal outputs is type 0, empty


def test_growth_is_deterministic_and_independent_of_batch():
    config = GrowthConfig.paper_3d()
    genomes = growth.random_genomes(70, config, np.random.default_rng(3), scale=0.3)
    a = growth.grow(genomes, config).morphology
    b = growth.grow(genomes, config).morphology
    np.testing.assert_array_equal(a, b)
    for i in (0, 33, 69):
        np.testing.assert_array_equal(growth.grow_one(genomes[i], config, history=False).morphology[0], a[i])
    np.testing.assert_array_equal(growth.grow(genomes, config, chunk=7).morphology, a)
    np.testing.assert_array_equal(growth.grow(genomes, config, threads=2).morphology, a)


def test_lstm_regrowth_does_not_depend_on_the_chunk():
    """3D LSTMs grow 8 individuals per batch by default (growth.default_chunk); every chunk
    size gives the same development, from the seed and from a damaged start."""
    config = GrowthConfig.paper_3d("lstm")
    assert growth.default_chunk(config) == growth.CHUNK_LSTM_3D < growth.CHUNK
    genomes = growth.random_genomes(19, config, np.random.default_rng(5), scale=0.3)
    types = np.zeros(config.body_shape, np.uint8)
    types[:, :, 4:] = 1
    alpha = (types > 0).astype(np.float32)
    for start in (None, (types, alpha)):
        a = growth.grow(genomes, config, history=True, start=start)
        for chunk in (1, 5, 64):
            b = growth.grow(genomes, config, history=True, start=start, chunk=chunk)
            for k in ("morphology", "types", "alpha"):
                np.testing.assert_array_equal(getattr(b, k), getattr(a, k))


@pytest.mark.parametrize("network", ["ff", "lstm"])
def test_one_start_per_genome_regrows_as_each_start_alone(network):
    """Per-genome starts (the damage sweeps: one genome, many damaged bodies) give what each
    start gives when it is the shared start, whatever the chunk."""
    config = GrowthConfig.paper_3d(network)
    genome = growth.random_genomes(1, config, np.random.default_rng(2), scale=0.3)[0]
    rng = np.random.default_rng(8)
    types = rng.integers(0, 5, (6,) + config.body_shape).astype(np.uint8)
    alpha = np.where(types > 0, rng.random(types.shape), 0.0).astype(np.float32)
    many = np.repeat(genome[None], 6, axis=0)
    for chunk in (None, 4):
        both = growth.grow(many, config, history=True, start=(types, alpha), chunk=chunk)
        for i in range(6):
            one = growth.grow(genome[None], config, history=True, start=(types[i], alpha[i]))
            np.testing.assert_array_equal(both.morphology[i], one.morphology[0])
            np.testing.assert_array_equal(both.alpha[i], one.alpha[0])
    with pytest.raises(ValueError, match="one per genome"):
        growth.grow(many[:5], config, start=(types, alpha))


@pytest.mark.parametrize("chunk", [0, -3, 2.5, True])
def test_grow_rejects_a_bad_chunk(chunk):
    config = GrowthConfig.paper_2d()
    with pytest.raises(ValueError, match="chunk must be a positive number"):
        growth.grow(np.zeros((2, config.num_params), np.float32), config, chunk=chunk)


def test_prune_unattached_keeps_face_connected_voxels_only():
    b = np.zeros((1, 4, 4, 4), np.uint8)
    b[0, 0, 0, 0] = 3  # alone
    b[0, 1, 1, 1] = 2  # touches (0,0,0) only at a corner
    b[0, 2, 2, 2] = b[0, 2, 2, 3] = 1  # a face-connected pair
    out = growth.prune_unattached(b)
    assert out[0, 2, 2, 2] == 1 and out[0, 2, 2, 3] == 1
    assert out.sum() == 2


def test_pruning_applies_to_3d_final_bodies():
    config = GrowthConfig.paper_3d()
    genomes = growth.random_genomes(20, config, np.random.default_rng(5), scale=1.0)
    pruned = growth.grow(genomes, config).morphology
    raw = growth.grow(genomes, config.replace(prune_unattached=False)).morphology
    np.testing.assert_array_equal(pruned, growth.prune_unattached(raw))


@pytest.mark.parametrize("bad,match", [
    (np.zeros((2, 5)), "shape"), (np.zeros((2, 3, 4)), "shape"),
    (np.full((1, GrowthConfig.paper_2d().num_params), np.nan), "non-finite")])
def test_bad_genomes_are_rejected(bad, match):
    with pytest.raises(ValueError, match=match):
        growth.grow(bad, GrowthConfig.paper_2d())


@pytest.mark.parametrize("kwargs,match", [
    ({"dim": 4}, "dim"), ({"network": "rnn"}, "network"),
    ({"grid": 8, "margin": 0}, "odd"), ({"steps": -1}, "steps")])
def test_bad_configs_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        GrowthConfig(**kwargs)
