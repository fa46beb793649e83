"""The regeneration NCA: the fast step equals a plain conv3d step, alive masks, seeds."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from softregen.nca import NCA, NCAConfig, _any_alive, grow, load_model, save_model, seed_state, types

CONFIGS = [NCAConfig.released(), NCAConfig.paper_text(), NCAConfig(update_widths=(8,))]


def random_state(shape, config, batch=2, seed=0, alive_frac=0.6):
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, *shape, config.channels, generator=g)
    alive = torch.rand(batch, *shape, generator=g) < alive_frac
    x[..., config.alive] = torch.where(alive, torch.rand(batch, *shape, generator=g) + 0.2, torch.zeros(()))
    return x


@pytest.mark.parametrize("config", CONFIGS, ids=["released", "paper_text", "one_layer"])
@pytest.mark.parametrize("shape", [(7, 7, 7), (3, 4, 5), (1, 6, 6)])
def test_fast_step_matches_conv3d_step(config, shape):
    model = NCA(config, seed=3)
    x = random_state(shape, config)
    fire = torch.rand(1, 2, *shape, generator=torch.Generator().manual_seed(1)) < 0.5
    fast = model(x, 1, fire_masks=fire)
    ref = model.conv_step(x, fire[0])
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("compiled", [False, True], ids=["tensor_ops", "compiled_cpu"])
@pytest.mark.parametrize("config", CONFIGS, ids=["released", "paper_text", "one_layer"])
def test_hand_written_backward_matches_autograd_through_conv3d_steps(config, compiled):
    shape = (4, 4, 4)
    model = NCA(config, seed=5)
    x = random_state(shape, config, seed=2).requires_grad_()
    fire = torch.rand(3, 2, *shape, generator=torch.Generator().manual_seed(4)) < 0.5

    def grads(run):
        model.zero_grad()
        x.grad = None
        run()[..., :6].square().sum().backward()
        return [p.grad.clone() for p in model.parameters()] + [x.grad.clone()]

    def reference():
        h = x
        for t in range(3):
            h = model.conv_step(h, fire[t])
        return h

    for a, b in zip(grads(lambda: model(x, 3, fire_masks=fire, compiled_cpu=compiled)), grads(reference)):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-5)


def test_training_and_inference_paths_give_the_same_states():
    model = NCA(seed=1)
    x = random_state((5, 5, 5), model.config)
    fire = torch.rand(4, 2, 5, 5, 5, generator=torch.Generator().manual_seed(0)) < 0.5
    with torch.no_grad():
        plain = model(x, 4, fire_masks=fire)
    assert torch.equal(model(x, 4, fire_masks=fire, compiled_cpu=False), plain)
    # the compiled loops sum in another order: equal to float rounding
    torch.testing.assert_close(model(x, 4, fire_masks=fire, compiled_cpu=True), plain, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("config", CONFIGS[:2], ids=["released", "paper_text"])
def test_compiled_and_tensor_op_training_agree_over_a_long_unroll(config):
    """56 steps of a 7x7x7 batch, as in training: the compiled loops and the tensor-op
    backward give the same state and gradients (to float rounding), and a rerun of the
    compiled loops gives bit-identical ones.

    The last layer is scaled by 0.3 so that the state stays bounded, as a training's does: at
    full scale a random paper_text network's state grows 10^4-fold over the 56 steps, which
    amplifies the rounding of the two summation orders past any fixed tolerance (x.grad off
    by 1.3e-3 of its largest value on an AMD EPYC, under 1e-4 on the Intel machines before);
    scaled, the largest state is about 70 and both paths agree to about 1e-6."""
    model = NCA(config, seed=0)
    with torch.no_grad():
        model.weights[-1].mul_(0.3)
    gen = torch.Generator().manual_seed(0)
    x0 = random_state((7, 7, 7), config, batch=3, seed=4)
    fire = torch.rand(56, 3, 7, 7, 7, generator=gen) < 0.5
    weight = torch.randn(3, 7, 7, 7, config.channels, generator=gen)

    def run(compiled):
        model.zero_grad()
        x = x0.clone().requires_grad_()
        out = model(x, 56, fire_masks=fire, compiled_cpu=compiled)
        (out * weight).sum().backward()
        return [out.detach(), x.grad] + [p.grad.clone() for p in model.parameters()]

    tensor_ops, compiled, again = run(False), run(True), run(True)
    assert compiled[0][..., config.alive].gt(0.1).sum() > 30  # live cells remain, not an empty grid
    for a, b, c in zip(tensor_ops, compiled, again):
        assert torch.equal(b, c)
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4 * float(a.abs().max()))


def test_chained_and_long_compiled_unrolls_share_no_workspace():
    """Two unrolls in one graph (the first's saved steps are still needed when the second
    runs) give the gradients of one unroll over both, and an unroll longer than a workspace's
    capacity (64 steps) gets its own; both checked against the tensor-op path."""
    model = NCA(seed=6)
    x = random_state((3, 4, 5), model.config, seed=5)
    fire = torch.rand(70, 2, 3, 4, 5, generator=torch.Generator().manual_seed(5)) < 0.5

    def grads(run):
        model.zero_grad()
        run().square().sum().backward()
        return [p.grad.clone() for p in model.parameters()]

    one = grads(lambda: model(x, 6, fire_masks=fire[:6], compiled_cpu=False))
    chained = grads(lambda: model(model(x, 3, fire_masks=fire[:3]), 3, fire_masks=fire[3:6]))
    for a, b in zip(one, chained):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5)
    for a, b in zip(grads(lambda: model(x, 70, fire_masks=fire, compiled_cpu=False)),
                    grads(lambda: model(x, 70, fire_masks=fire))):
        torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-4 * float(a.abs().max()))


def test_training_runs_the_compiled_loops_on_cpu_unless_switched_off(monkeypatch):
    from softregen import nca, nca_cpu

    calls = []
    real = nca_cpu.forward
    monkeypatch.setattr(nca_cpu, "forward", lambda *a: calls.append(1) or real(*a))
    model = NCA(seed=0)
    x = seed_state((3, 3, 3), model.config, batch=1)
    model(x, 2).sum().backward()
    assert calls == [1]
    monkeypatch.setattr(nca, "COMPILED_CPU", False)
    model(x, 2).sum().backward()
    with torch.no_grad():
        model(x, 2)
    assert calls == [1]
    model.double()(x.double(), 2).sum().backward()   # float64 runs on tensor ops
    assert calls == [1]


def test_training_falls_back_to_tensor_ops_with_a_warning_when_numba_is_missing(monkeypatch):
    import sys

    from softregen import nca

    import softregen

    monkeypatch.setitem(sys.modules, "softregen.nca_cpu", None)   # import fails
    monkeypatch.delattr(softregen, "nca_cpu", raising=False)
    nca._compiled_cpu_available.cache_clear()
    try:
        model = NCA(seed=0)
        x = seed_state((3, 3, 3), model.config, batch=1)
        with pytest.warns(RuntimeWarning, match="numba"):
            model(x, 2).sum().backward()
        assert all(p.grad is not None for p in model.parameters())
    finally:
        nca._compiled_cpu_available.cache_clear()


@pytest.mark.parametrize("compiled", [False, True], ids=["tensor_ops", "compiled_cpu"])
def test_no_firing_cell_changes_only_the_dead_and_has_gradients(compiled):
    model = NCA(seed=2)
    x = random_state((4, 4, 4), model.config)
    none = torch.zeros(2, 2, 4, 4, 4, dtype=torch.bool)
    out = model(x, 2, fire_masks=none, compiled_cpu=compiled)
    ref = model.conv_step(model.conv_step(x, none[0]), none[1])
    torch.testing.assert_close(out, ref, rtol=0, atol=0)
    out.sum().backward()  # no cell fired: zero gradients, and no error on the empty selections
    assert all(torch.count_nonzero(p.grad) == 0 for p in model.parameters())


def test_dead_cells_are_empty_and_zero():
    config = NCAConfig()
    model = NCA(config, seed=0)
    x = random_state((5, 5, 5), config, alive_frac=0.2)
    out = model(x, 1, generator=torch.Generator().manual_seed(0))
    # A cell with no live neighbourhood before the update dies: empty channel 1, all else 0.
    pool = torch.nn.functional.max_pool3d(x[:, None, ..., config.alive], 3, 1, 1)[:, 0] > config.alive_threshold
    dead = ~pool
    assert dead.any()
    expected = torch.zeros(config.channels)
    expected[0] = 1.0
    assert torch.equal(out[dead], expected.expand(int(dead.sum()), -1))
    # Live cells keep a live neighbourhood after the step.
    post = torch.nn.functional.max_pool3d(out[:, None, ..., config.alive], 3, 1, 1)[:, 0] > config.alive_threshold
    live = out[..., config.alive] > config.alive_threshold
    assert (post[live]).all()


def test_fire_rate_one_updates_every_live_cell_deterministically():
    config = NCAConfig(fire_rate=1.0)
    model = NCA(config, seed=1)
    x = random_state((4, 4, 4), config)
    a = model(x, 2, generator=torch.Generator().manual_seed(0))
    b = model(x, 2, generator=torch.Generator().manual_seed(99))
    assert torch.equal(a, b)


def test_same_generator_seed_same_run_and_different_seed_differs():
    model = NCA(seed=0)
    x = random_state((5, 5, 5), model.config)
    run = lambda s: model(x, 5, generator=torch.Generator().manual_seed(s))  # noqa: E731
    assert torch.equal(run(7), run(7))
    assert not torch.equal(run(7), run(8))


def test_seed_state_has_one_soft_live_cell_at_the_centre():
    cfg = NCAConfig()
    s = seed_state((7, 6, 5), cfg, generator=torch.Generator().manual_seed(0))
    assert s.shape == (7, 6, 5, cfg.channels)
    live = torch.nonzero(s[..., cfg.alive])
    assert live.tolist() == [[3, 3, 2]]
    c = s[3, 3, 2]
    assert c[1] == 1 and c[0] == 0 and c[cfg.alive] == 1
    hidden = c[cfg.alive + 1:]
    assert ((hidden >= 0) & (hidden < 1)).all() and hidden.std() > 0
    m = types(s, cfg)
    assert m.sum() == 1 and m[3, 3, 2] == 1
    b = seed_state((3, 3, 3), cfg, batch=4, generator=torch.Generator().manual_seed(0))
    assert b.shape[0] == 4 and not torch.equal(b[0], b[1])


@pytest.mark.parametrize("shape", [(7, 7, 7), (3, 4, 5), (1, 6, 2)])
def test_alive_pool_equals_max_pool3d(shape):
    v = torch.randn(3, *shape, generator=torch.Generator().manual_seed(0)) * 0.3 - 0.45  # few above 0.1
    ref = torch.nn.functional.max_pool3d(v[:, None], 3, stride=1, padding=1)[:, 0] > 0.1
    got = _any_alive(v.reshape(-1), (3, *shape), 0.1).view(3, *shape)
    assert ref.any() and not ref.all()
    assert torch.equal(got, ref)


def test_weights_are_normal_with_paper_std_and_zero_biases():
    model = NCA(NCAConfig(update_widths=(64, 64)), seed=0)
    w = torch.cat([p.flatten() for n, p in model.named_parameters() if "bias" not in n])
    assert abs(float(w.detach().std()) - 0.1) < 0.01 and abs(float(w.detach().mean())) < 0.01
    assert all((b == 0).all() for b in model.biases)
    assert len(model.biases) == 2 and len(model.weights) == 3  # last layer has no bias


def test_bad_config_and_state_are_rejected():
    with pytest.raises(ValueError, match="perception"):
        NCAConfig(perception="sparse")
    with pytest.raises(ValueError, match="fire_rate"):
        NCAConfig(fire_rate=0.0)
    with pytest.raises(ValueError, match="state"):
        NCA()(torch.zeros(1, 3, 3, 3, 5))


def test_save_load_round_trip(tmp_path):
    model = NCA(NCAConfig.paper_text(), seed=4)
    save_model(model, tmp_path / "m.pt", target=np.ones((2, 2, 2), np.uint8))
    back, payload = load_model(tmp_path / "m.pt")
    assert back.config == model.config
    assert all(torch.equal(a, b) for a, b in zip(model.parameters(), back.parameters()))
    assert payload["target"].shape == (2, 2, 2)
    (tmp_path / "bad.pt").write_bytes(b"not a model")
    with pytest.raises(ValueError, match="not a softregen NCA"):
        load_model(tmp_path / "bad.pt")
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "missing.pt")


def test_grow_records_history():
    model = NCA(seed=0)
    final, hist = grow(model, (5, 5, 5), 3, seed=0, record=True)
    assert len(hist) == 4 and hist[0].sum() == 1 and final.shape == (5, 5, 5, 16)
