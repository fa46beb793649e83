"""Pool training (Algorithm 1): loss terms, determinism, checkpoint resume, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from softregen import cli, damage, train
from softregen.nca import NCA, load_model


@pytest.fixture
def body():
    m = np.zeros((5, 5, 5), np.uint8)
    m[1:4, 2, 2] = [1, 3, 4]
    m[2, 1:4, 2] = [2, 3, 2]
    return m


def one_hot_state(m, scale=20.0):
    x = torch.zeros(1, *m.shape, 16)
    x[..., :5] = torch.nn.functional.one_hot(torch.from_numpy(m.astype(np.int64)), 5).float() * scale
    return x


def test_loss_terms_vanish_for_a_perfect_state_and_iou_counts_misses(body):
    t = torch.from_numpy(body.astype(np.int64))
    for iou in ("argmax", "soft"):
        terms = train.per_sample_loss(one_hot_state(body), t, iou=iou)
        assert float(terms["loss"]) < 1e-6
    wrong = body.copy()
    wrong[2, 2, 2] = 0          # one of 5 filled cells missing
    wrong[0, 0, 0] = 1          # one extra
    terms = train.per_sample_loss(one_hot_state(wrong), t)
    assert float(terms["iou"]) == pytest.approx(1 - 4 / 6)
    dead = train.per_sample_loss(one_hot_state(np.zeros_like(body), scale=1.0), t)
    assert float(dead["iou"]) == 1.0
    assert float(dead["ce_filled"]) == pytest.approx(np.log(np.e + 4), rel=1e-5)  # logit 1 on empty


def test_only_soft_iou_carries_gradient(body):
    t = torch.from_numpy(body.astype(np.int64))
    x = torch.randn(1, *body.shape, 16, requires_grad=True)
    g = torch.autograd.grad(train.per_sample_loss(x, t, iou="soft")["iou"].sum(), x)[0]
    assert g.abs().sum() > 0
    assert not train.per_sample_loss(x, t, iou="argmax")["iou"].requires_grad


def test_pool_step_follows_algorithm_1(body):
    cfg = train.TrainConfig.tiny(steps=1)
    tr = train.Trainer(body, cfg, seed=0)
    before = tr.pool.clone()
    row = tr.train_step()
    changed = [i for i in range(cfg.pool_size) if not torch.equal(before[i], tr.pool[i])]
    assert len(changed) == cfg.batch_size
    assert cfg.min_steps <= row["nca_steps"] <= cfg.max_steps
    assert tr.sched.get_last_lr()[0] == pytest.approx(cfg.lr * cfg.lr_decay)


def test_training_is_seeded_and_resume_reproduces_the_run(body, tmp_path):
    cfg = train.TrainConfig.tiny(steps=12, checkpoint_every=4)
    train.train(body, tmp_path / "full", cfg, seed=3)
    # An interrupted run: stop after 8 steps (as if killed after the checkpoint at step 8) ...
    train.train(body, tmp_path / "part", train.TrainConfig.tiny(steps=8, checkpoint_every=4), seed=3)
    s = train.train(body, tmp_path / "part", cfg, seed=3)   # ... then resume to 12
    assert s["steps"] == 12
    a, _ = load_model(tmp_path / "full" / "model.pt")
    b, _ = load_model(tmp_path / "part" / "model.pt")
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    la = pd.read_csv(tmp_path / "full" / "loss.csv")
    lb = pd.read_csv(tmp_path / "part" / "loss.csv")
    assert la["step"].tolist() == list(range(1, 13))
    assert np.array_equal(la["loss"].to_numpy(), lb["loss"].to_numpy())
    other = train.train(body, tmp_path / "other", cfg, seed=4)
    assert other["final_loss"] != s["final_loss"]
    rec = json.loads((tmp_path / "full" / "config.json").read_text())
    assert rec["seed"] == 3 and "code_version" in rec and rec["config"]["steps"] == 12


def test_resume_rejects_a_different_run(body, tmp_path):
    train.train(body, tmp_path / "r", train.TrainConfig.tiny(steps=4), seed=0)
    with pytest.raises(ValueError, match="different run"):
        train.train(body, tmp_path / "r", train.TrainConfig.tiny(steps=8, lr=1e-2), seed=0)


def test_loss_threshold_stops_early(body, tmp_path):
    cfg = train.TrainConfig.tiny(steps=50, loss_threshold=100.0, threshold_window=3)
    s = train.train(body, tmp_path / "t", cfg, seed=0)
    assert s["steps"] == 3 and s["stop"] == "loss_threshold"


def test_bad_targets_and_configs_are_rejected(body):
    from softregen.morphology import MorphologyError

    with pytest.raises(MorphologyError, match="larger than 9x9x9"):
        train.Trainer(np.ones((10, 3, 3), np.uint8))
    with pytest.raises(MorphologyError, match="empty"):
        train.Trainer(np.zeros((3, 3, 3), np.uint8))
    with pytest.raises(ValueError, match="iou"):
        train.TrainConfig(iou="dice")
    with pytest.raises(ValueError, match="num_damaged"):
        train.TrainConfig(batch_size=2, num_damaged=2)


def test_evaluate_reports_growth_cuts_and_stability(body):
    model = NCA(seed=0)
    r = train.evaluate(model, body, trials=2, grow_steps=4, regrow_steps=3, stability_steps=6)
    assert set(r["damage"]) == set(damage.CUTS)
    assert len(r["growth"]["similarity"]) == 5 and len(r["growth"]["final"]) == 2
    for v in r["damage"].values():
        assert len(v["final"]) == 2 and all(0 <= s <= 1 for s in v["final"])
    assert len(r["stability"]["final"]) == 2


def test_cli_train_regen_and_regrow(body, tmp_path, capsys):
    np.save(tmp_path / "body.npy", body)
    out = tmp_path / "run"
    assert cli.main(["train-regen", str(tmp_path / "body.npy"), "--out", str(out), "--tiny", "--steps", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["steps"] == 3
    assert cli.main(["regrow", str(out / "model.pt"), "--damage", "left", "--steps", "5", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert 0 <= row["similarity"] <= 1 and row["damage"] == "left"
    assert cli.main(["regrow", str(tmp_path / "nope.pt"), "--damage", "top"]) == 2
    np.save(tmp_path / "big.npy", np.ones((10, 10, 10), np.uint8))
    assert cli.main(["train-regen", str(tmp_path / "big.npy"), "--out", str(tmp_path / "b"), "--tiny"]) == 2
    assert "9x9x9" in capsys.readouterr().err


def test_cli_regrow_all_writes_the_evaluation(body, tmp_path, capsys):
    np.save(tmp_path / "body.npy", body)
    out = tmp_path / "run"
    cli.main(["train-regen", str(tmp_path / "body.npy"), "--out", str(out), "--tiny", "--steps", "2"])
    capsys.readouterr()
    ev = tmp_path / "eval.json"
    assert cli.main(["regrow", str(out / "model.pt"), "--damage", "all", "--trials", "2", "--steps", "3",
                     "--grow-steps", "4", "--stability-steps", "6", "--out", str(ev), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert set(damage.CUTS) <= set(summary)
    saved = json.loads(ev.read_text())
    assert saved["summary"] == summary and saved["provenance"]["seed"] == 0


def test_sigterm_stops_cleanly_and_the_run_resumes(body, tmp_path):
    import os
    import signal
    import threading

    cfg = train.TrainConfig.tiny(steps=100000, checkpoint_every=1000)
    threading.Timer(3.0, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
    s = train.train(body, tmp_path / "r", cfg, seed=0)
    assert s["stop"] == "interrupted" and 0 < s["steps"] < 100000
    assert (tmp_path / "r" / "model.pt").exists()
    more = train.train(body, tmp_path / "r", train.TrainConfig.tiny(steps=s["steps"] + 2, checkpoint_every=1000), seed=0)
    assert more["steps"] == s["steps"] + 2
    assert len(pd.read_csv(tmp_path / "r" / "loss.csv")) == s["steps"] + 2


def test_grad_norm_option_trains_and_differs(body, tmp_path):
    a = train.train(body, tmp_path / "a", train.TrainConfig.tiny(steps=3, grad_norm=False), seed=0)
    b = train.train(body, tmp_path / "b", train.TrainConfig.tiny(steps=3, grad_norm=True), seed=0)
    assert a["steps"] == b["steps"] == 3 and a["final_loss"] != b["final_loss"]


def test_alive_weight_adds_a_gradient_on_the_alive_channel(body):
    t = torch.from_numpy(body.astype(np.int64))
    x = torch.rand(1, *body.shape, 16, requires_grad=True)
    g0 = torch.autograd.grad(train.per_sample_loss(x, t)["loss"].sum(), x)[0]
    g1 = torch.autograd.grad(train.per_sample_loss(x, t, alive_weight=1.0)["loss"].sum(), x)[0]
    assert (g0[..., 5] == 0).all() and (g1[..., 5] != 0).any()
    perfect = one_hot_state(body)
    perfect[..., 5] = torch.from_numpy((body != 0).astype(np.float32))
    assert float(train.per_sample_loss(perfect, t, alive_weight=1.0)["loss"]) < 1e-6


def test_overflow_penalty_is_zero_inside_the_bound_and_pulls_values_back(body):
    x = torch.zeros(2, 3, 3, 3, 16)
    x[0, 1, 1, 1, 7] = 4.9
    assert float(train.overflow_penalty(x, 5.0)) == 0.0
    x[0, 1, 1, 1, 7] = 8.0
    x[1, 0, 0, 0, 2] = -6.0
    x.requires_grad_(True)
    p = train.overflow_penalty(x, 5.0)
    assert float(p.detach()) == pytest.approx((3.0 + 1.0) / (2 * 27))
    (g,) = torch.autograd.grad(p, x)
    assert g[0, 1, 1, 1, 7] > 0 and g[1, 0, 0, 0, 2] < 0  # descent moves both towards the bound
    assert int((g != 0).sum()) == 2


def test_overflow_weight_changes_training(body, tmp_path):
    train.train(body, tmp_path / "a", train.TrainConfig.tiny(steps=3), seed=0)
    train.train(body, tmp_path / "b", train.TrainConfig.tiny(steps=3, overflow_weight=1.0, overflow_bound=0.05), seed=0)
    wa = [p.detach() for p in load_model(tmp_path / "a" / "model.pt")[0].parameters()]
    wb = [p.detach() for p in load_model(tmp_path / "b" / "model.pt")[0].parameters()]
    assert any(not torch.equal(x, y) for x, y in zip(wa, wb))
