"""Damage sweeps (issue 28): batched regrowth trials for both methods, the sweep, its table, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
import torch

from softregen import cli, damage, damage_sweep, growth, regen_evolve
from softregen.nca import NCA, NCAConfig, save_model

NO_SIM = dict(locomotion_trials=0)


@pytest.fixture(scope="module")
def grown():
    """A growth genome that grows a body of some size, and that body (the target of both methods)."""
    gcfg = growth.GrowthConfig.paper_3d()
    for seed in range(50):
        g = growth.random_genomes(1, gcfg, np.random.default_rng(seed), scale=0.5)[0]
        body = growth.grow_one(g, gcfg, history=False).morphology[0]
        if 40 <= (body > 0).sum() <= 300:
            return g, gcfg, body
    raise AssertionError("no random genome grew a body of 40-300 voxels")


@pytest.fixture(scope="module")
def methods(grown):
    g, gcfg, body = grown
    rcfg = regen_evolve.RegenEvolutionConfig.tiny()
    regen = growth.random_genomes(1, rcfg.growth_config(), np.random.default_rng(7), scale=0.3)[0]
    model = NCA(NCAConfig(), seed=0)
    diff = damage_sweep.Differentiable(model, {"target": body, "seed_cell": (3, 3, 3)}, grow_steps=4, regrow_steps=3)
    evo = damage_sweep.Evolved(regen, rcfg, body, grown_by=(g, gcfg))
    return diff, evo, regen, rcfg


def test_evolved_left_cut_trial_is_the_regen_evolve_task(grown, methods):
    g, gcfg, body = grown
    _, evo, regen, rcfg = methods
    res = damage_sweep.regrow_trials(evo, damage.parse("left"), 3, seed=0)
    task = regen_evolve.start_from_growth(g, gcfg, "left")
    ref = regen_evolve.regrow(regen[None], rcfg, task)[0]
    assert all(np.array_equal(r, ref) for r in res["regrown"])  # deterministic: every trial the same
    assert np.array_equal(res["damaged"][0], task.start_types)
    assert res["similarity"][0, 0] == pytest.approx(np.mean(ref == body))


def intact_state(m, n: int):
    """The differentiable method's state holding the target itself (an untrained NCA grows little)."""
    x = torch.zeros(n, *m.target.shape, m.model.config.channels)
    x[..., :5] = torch.nn.functional.one_hot(torch.from_numpy(m.target.astype(np.int64)), 5).float()
    x[..., m.model.config.alive] = torch.from_numpy((m.target > 0).astype(np.float32))
    return x


@pytest.mark.parametrize("spec", ["random:0.4", "chunk:0.4", "ball:0.4", "sphere:2"])
def test_trials_record_what_the_damage_removed(methods, spec):
    for m in methods[:2]:
        intact = intact_state(m, 4) if m.name == "differentiable" else None
        res = damage_sweep.regrow_trials(m, damage.parse(spec), 4, seed=3, intact=intact)
        if intact is not None:
            assert np.array_equal(res["grown"][0], m.target)
        grown, damaged = res["grown"], res["damaged"]
        hit = ((grown > 0) & (damaged == 0)).reshape(4, -1).sum(1)
        np.testing.assert_allclose(res["removed"][0], hit / (grown > 0).reshape(4, -1).sum(1))
        np.testing.assert_allclose(res["similarity_damaged"][0], damage_sweep.similarities(damaged, m.target))
        assert not ((damaged > 0) & (grown == 0)).any()  # damage only removes
        if spec != "sphere:2":
            assert abs(res["removed"][0].mean() - 0.4) < 0.1


def test_trials_are_seeded_and_repeat_rounds_follow_each_other(methods):
    diff = methods[0]
    x = intact_state(diff, 4)
    a, b, c = (damage_sweep.regrow_trials(diff, damage.parse("repeat:3:ball:0.2"), 4, seed=s, intact=x)
               for s in (5, 5, 6))
    assert a["similarity"].shape == (3, 4) and np.array_equal(a["similarity"], b["similarity"])
    assert np.array_equal(a["regrown"], b["regrown"]) and np.array_equal(a["damaged"], b["damaged"])
    assert not np.array_equal(a["removed"], c["removed"])
    one = damage_sweep.regrow_trials(diff, damage.parse("ball:0.2"), 4, seed=5, intact=x)
    np.testing.assert_array_equal(one["similarity"][0], a["similarity"][0])  # round 1 is the single damage
    # later rounds damage what the last regrowth left: the removed share is of that body
    assert (a["removed"] > 0).all() and a["removed"].shape == (3, 4)


def test_a_damage_that_removes_everything_is_flagged(methods):
    res = damage_sweep.regrow_trials(methods[1], damage.parse("sphere:20@3,3,3"), 2)
    assert res["removed_all"].all() and (res["removed"] == 1).all()
    assert (res["damaged"] == 0).all()


def test_largest_fraction_stops_at_the_first_failure():
    rows = []
    for f, sims in [(0.1, [1, 1, 0.5]), (0.2, [1, 0.995, 0.9]), (0.3, [0.9, 0.98, 1]), (0.4, [1, 1, 1])]:
        for t, s in enumerate(sims):
            rows.append({"method": "m", "kind": "random", "fraction": f, "trial": t, "similarity": s,
                         "locomotion": 1.0 if f < 0.2 or t else np.nan})
    tab = damage_sweep.table(pd.DataFrame(rows)).iloc[0]
    assert tab["largest_regrown"] == 0.2  # 0.4 passes again, but 0.3 failed first
    assert tab["largest_regrown_and_walking"] == 0.2
    assert tab["share_regrown_0.3"] == pytest.approx(1 / 3) and tab["median_similarity_0.3"] == 0.98
    rows[3]["locomotion"] = rows[4]["locomotion"] = rows[5]["locomotion"] = 0.5
    assert damage_sweep.table(pd.DataFrame(rows)).iloc[0]["largest_regrown_and_walking"] == 0.1


def test_sweep_writes_resumes_and_refuses_other_settings(methods, tmp_path, monkeypatch):
    diff, evo = methods[:2]
    cfg = damage_sweep.SweepConfig.tiny(fractions=(0.3, 0.8), trials=2, **NO_SIM)
    out = tmp_path / "sweep"
    s = damage_sweep.run([diff, evo], cfg, out, progress=False)
    got = damage_sweep.load(out)
    t = got["trials"]
    assert len(t) == 2 * 3 * 2 * 2 and set(t["kind"]) == set(damage_sweep.SWEEP_KINDS)
    assert len(got["repeat"]) == 2 * 2 * 2 and set(got["repeat"]["round"]) == {1, 2}
    assert {r["method"] for r in s["table"]} == {"differentiable", "evolved"}
    assert s["provenance"]["seed"] == 0 and s["regrowth_speed"]["evolved"]["trials"] == 3 * 2 * 2 + 2 * 2
    # resuming: every part is read back, nothing is regrown, the tables are the same
    monkeypatch.setattr(damage_sweep, "regrow_trials", lambda *a, **k: pytest.fail("regrew a finished part"))
    (out / "trials.csv").unlink()
    damage_sweep.run([diff, evo], cfg, out, progress=False)
    pd.testing.assert_frame_equal(damage_sweep.load(out)["trials"], t)
    with pytest.raises(ValueError, match="other settings"):
        damage_sweep.run([diff, evo], damage_sweep.SweepConfig.tiny(trials=3, **NO_SIM), out, progress=False)


def test_sweep_config_rejects_impossible_settings():
    for kw in (dict(fractions=(0.0, 0.5)), dict(kinds=("square",)), dict(trials=0),
               dict(trials=2, locomotion_trials=3), dict(repeat="repeat:0:sphere:3")):
        with pytest.raises(ValueError):
            damage_sweep.SweepConfig(**kw)


def test_sweep_with_locomotion_simulates_the_first_trials(methods, tmp_path):
    diff, evo = methods[:2]
    cfg = damage_sweep.SweepConfig.tiny(fractions=(0.5,), trials=2, kinds=("chunk",), locomotion_trials=1)
    s = damage_sweep.run([evo], cfg, tmp_path / "loc", progress=False)
    t = damage_sweep.load(tmp_path / "loc")["trials"]
    assert s["original_distance"] > 0
    assert t["locomotion"].notna().tolist() == [True, False]
    assert t["locomotion"][0] == pytest.approx(t["distance"][0] / s["original_distance"])


@pytest.fixture
def model_file(grown, tmp_path):
    """An NCA whose update is zero: the seed stays one soft voxel at the grid centre."""
    model = NCA(NCAConfig(fire_rate=1.0), seed=0)
    with torch.no_grad():
        for w in (*model.weights, *model.biases):
            w.zero_()
    path = tmp_path / "model.pt"
    save_model(model, path, target=grown[2], seed=0, steps=0, seed_cell=(3, 3, 3))
    return path


def test_cli_regrow_takes_any_damage_and_trials(model_file, capsys):
    base = ["regrow", str(model_file), "--steps", "2", "--grow-steps", "3", "--json"]
    assert cli.main(base + ["--damage", "cut:top:1", "--trials", "4"]) == 0  # misses the one voxel
    row = json.loads(capsys.readouterr().out)
    assert row["trials"] == 4 and len(row["similarity_per_trial"]) == 4 and row["damage"] == "cut:top:1"
    assert row["removed"] == 0 and row["similarity"] == row["similarity_grown"] and not row["grows_nothing"]
    assert cli.main(base + ["--damage", "repeat:2:cut:front:1", "--trials", "2"]) == 0
    assert len(json.loads(capsys.readouterr().out)["similarity_per_round"]) == 2
    for bad, words in [("random:1.5", "fraction must be in (0, 1)"), ("cut:up:3", "unknown side"),
                       ("sphere:0", "radius must be >= 1"), ("sphere:2@3,9,3", "outside the 7x7x7 grid")]:
        assert cli.main(base + ["--damage", bad]) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1 and "Traceback" not in err
    # a damage that takes the whole (one-voxel) body is measured, and said so, not a crash or a NaN
    for spec in ("ball:0.5", "sphere:1@3,3,3"):
        assert cli.main(base + ["--damage", spec, "--trials", "3"]) == 0
        out = capsys.readouterr()
        row = json.loads(out.out)
        assert row["trials_removing_everything"] == 3 and row["removed"] == 1.0 and np.isfinite(row["similarity"])
        assert "removes every voxel of the body in 3 of 3 trials" in out.err


def test_cli_sweep_damage_tiny_and_bad_settings(model_file, tmp_path, capsys):
    out = tmp_path / "s"
    argv = ["sweep-damage", str(model_file), "--tiny", "--no-locomotion", "--trials", "2", "--quiet", "--out", str(out)]
    assert cli.main(argv) == 0
    assert "differentiable" in capsys.readouterr().out and (out / "summary.json").exists()
    for extra, words in [(["--fractions", "0.5,1.2"], "fractions must be in (0, 1)"),
                         (["--repeat", "left"], "must be a repeat:K:KIND"),
                         (["--grown-by", "x.npz"], "--grown-by needs --evolved")]:
        assert cli.main(argv[:-1] + [str(tmp_path / "t")] + extra) == 2
        err = capsys.readouterr().err
        assert words in err and err.count("\n") == 1
