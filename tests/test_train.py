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
    # the authors' N(0, 0.1) last layer: every state of the batch changes in the first step
    cfg = train.TrainConfig.tiny(steps=1, last_layer_init="normal")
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


# --- issue 11: training that does not collapse, a guard for what remains -----------------------

def test_seed_cell_is_the_centre_or_the_nearest_filled_cell():
    from softregen.nca import seed_cell, seed_state

    m = np.zeros((5, 5, 5), np.uint8)
    m[2, 2, 2] = 1
    assert seed_cell(m) == (2, 2, 2)
    m[2, 2, 2] = 0
    m[0, 0, 0] = m[2, 2, 4] = m[2, 4, 2] = 3   # two cells at distance 2: the first in z, y, x order
    assert seed_cell(m) == (2, 2, 4)
    s = seed_state(m.shape, cell=seed_cell(m))
    assert s[2, 2, 4, 5] == 1.0 and s[2, 2, 2, 0] == 1.0
    with pytest.raises(ValueError, match="outside"):
        seed_state(m.shape, cell=(5, 0, 0))


def test_zero_last_layer_keeps_the_seed_alive_through_the_first_rollout(body):
    from softregen.nca import grow, types

    for seed in range(4):
        tr = train.Trainer(body, train.TrainConfig.tiny(), seed=seed)
        assert tr.model.weights[-1].abs().sum() == 0
        grown = types(grow(tr.model, body.shape, 64, seed=seed, cell=tr.seed_cell), tr.model.config)
        assert grown[tr.seed_cell] == 1 and grown.sum() == 1   # the seed, unchanged, and alive
    normal = train.Trainer(body, train.TrainConfig.tiny(last_layer_init="normal"), seed=0)
    assert normal.model.weights[-1].abs().sum() > 0


def test_training_seeds_the_pool_on_the_body_when_the_centre_is_empty(body, tmp_path):
    off = np.zeros((5, 5, 5), np.uint8)
    off[0:2, 0, 0:3] = [[1, 3, 4], [2, 2, 1]]
    s = train.train(off, tmp_path / "r", train.TrainConfig.tiny(steps=2), seed=0)
    assert s["seed_cell"] == [1, 0, 2]      # the filled cell nearest the centre (2, 2, 2)
    model, payload = load_model(tmp_path / "r" / "model.pt")
    assert payload["seed_cell"] == (1, 0, 2)
    rec = json.loads((tmp_path / "r" / "config.json").read_text())
    assert rec["seed_cell"] == [1, 0, 2] and rec["config"]["seed_placement"] == "nearest"
    c = train.train(off, tmp_path / "c", train.TrainConfig.tiny(steps=2, seed_placement="centre"), seed=0)
    assert c["seed_cell"] == [2, 2, 2]


def _killer(monkeypatch, attempts):
    """Make the first ``attempts`` initialisations of every Trainer kill every cell at once."""
    original = train.Trainer._initialise

    def init(self, attempt):
        original(self, attempt)
        if attempt < attempts:
            with torch.no_grad():
                self.model.biases[0].fill_(1.0)
                self.model.weights[-1].zero_()
                self.model.weights[-1][self.config.nca.alive] = -50.0   # alive falls far below 0.1
    monkeypatch.setattr(train.Trainer, "_initialise", init)


def test_a_dead_pool_restarts_from_a_fresh_deterministic_initialisation(body, tmp_path, monkeypatch):
    _killer(monkeypatch, attempts=1)
    cfg = train.TrainConfig.tiny(steps=60, dead_patience=3, nca=train.NCAConfig(update_widths=(16, 16), fire_rate=1.0))
    s = train.train(body, tmp_path / "a", cfg, seed=5)
    assert s["ok"] and s["attempt"] == 1 and len(s["restarts"]) == 1
    r = s["restarts"][0]
    assert r["attempt"] == 1 and r["seed"] == train.attempt_seed(5, 1) != 5 and 3 <= r["at_step"] < 60
    log = pd.read_csv(tmp_path / "a" / "loss.csv")
    assert log["step"].tolist() == list(range(1, 61))
    assert set(log["attempt"]) == {0, 1} and (log.loc[log["attempt"] == 0, "alive_states"].iloc[-3:] == 0).all()
    assert (log.loc[log["attempt"] == 1, "alive_states"] > 0).all()
    assert (tmp_path / "a" / "model.pt").exists()
    # the same run, interrupted after step 8 and resumed, is the same run
    train.train(body, tmp_path / "b", train.TrainConfig(**{**cfg.__dict__, "steps": 8, "checkpoint_every": 4}), seed=5)
    s2 = train.train(body, tmp_path / "b", train.TrainConfig(**{**cfg.__dict__, "checkpoint_every": 4}), seed=5)
    assert s2["restarts"] == s["restarts"]
    assert np.array_equal(pd.read_csv(tmp_path / "b" / "loss.csv")["loss"].to_numpy(), log["loss"].to_numpy())
    assert train.attempt_seed(5, 2) == train.attempt_seed(5, 2) != train.attempt_seed(6, 2)


def test_a_pool_that_dies_in_every_attempt_fails_without_a_model(body, tmp_path, monkeypatch):
    _killer(monkeypatch, attempts=99)
    out = tmp_path / "r"
    out.mkdir()
    (out / "model.pt").write_bytes(b"stale")
    cfg = train.TrainConfig.tiny(steps=200, dead_patience=2, max_restarts=2,
                                 nca=train.NCAConfig(update_widths=(16, 16), fire_rate=1.0))
    with pytest.raises(train.TrainingFailed, match="dead for 2 steps in each of 3 initialisations") as e:
        train.train(body, out, cfg, seed=0)
    assert e.value.summary["stop"] == "pool_died" and not e.value.summary["ok"]
    assert not (out / "model.pt").exists()
    saved = json.loads((out / "summary.json").read_text())
    assert saved["stop"] == "pool_died" and len(saved["restarts"]) == 2 and saved["steps"] < 20
    # the CLI says so in one line and exits with status 1
    np.save(tmp_path / "body.npy", body)
    argv = ["train-regen", str(tmp_path / "body.npy"), "--out", str(tmp_path / "cli"), "--tiny", "--quiet",
            "--dead-patience", "2", "--max-restarts", "1"]
    assert cli.main(argv) == 1


def test_cli_closing_line_names_the_rule(body, tmp_path, capsys):
    np.save(tmp_path / "body.npy", body)
    assert cli.main(["train-regen", str(tmp_path / "body.npy"), "--out", str(tmp_path / "a"), "--tiny",
                     "--quiet", "--steps", "3"]) == 0
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("softregen train-regen: stopped by the step budget (3 steps)")
    assert cli.main(["train-regen", str(tmp_path / "body.npy"), "--out", str(tmp_path / "b"), "--tiny",
                     "--quiet", "--steps", "50", "--stop-similarity", "0.01", "--window", "2"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["stop"] == "similarity_threshold" and json.loads(out.out)["steps"] == 2
    assert "stopped by the similarity rule at step 2" in out.err


def test_old_configs_load_with_the_settings_they_ran_with():
    old = train.TrainConfig().to_dict()
    for k in ("last_layer_init", "seed_placement", "dead_patience", "max_restarts"):
        old.pop(k)
    old.pop("similarity_threshold"), old.pop("threshold_window")
    cfg = train.TrainConfig.from_dict(old)
    assert (cfg.last_layer_init, cfg.seed_placement, cfg.max_restarts) == ("normal", "centre", 0)
    assert train.TrainConfig().similarity_threshold == 0.999 and train.TrainConfig().threshold_window == 200


def test_regrow_warns_when_a_model_grows_nothing(body, tmp_path, capsys):
    from softregen.nca import save_model

    model = NCA(train.NCAConfig(fire_rate=1.0), seed=0)
    with torch.no_grad():
        model.biases[0].fill_(1.0)
        model.weights[-1].zero_()
        model.weights[-1][5] = -50.0
    save_model(model, tmp_path / "dead.pt", target=body, seed=0, steps=0)
    assert cli.main(["regrow", str(tmp_path / "dead.pt"), "--damage", "left", "--steps", "3", "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["grows_nothing"] is True and "grows nothing from its seed" in out.err
    assert cli.main(["regrow", str(tmp_path / "dead.pt"), "--damage", "all", "--trials", "2", "--steps", "2",
                     "--grow-steps", "3", "--stability-steps", "4", "--json"]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["grows_nothing"] is True and "all 2 trials" in out.err
