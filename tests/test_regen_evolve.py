import json

import numpy as np
import pandas as pd
import pytest

from softregen import damage, growth, morphology, regen_evolve
from softregen.materials import SOFT

from conftest import reference_robots


@pytest.fixture(scope="module")
def body():
    r = reference_robots("3d")[10]
    return morphology.largest_component(morphology.from_layers(r["layers"], r["shape_zyx"]))


def test_an_explicit_seed_start_grows_exactly_like_the_default_seed():
    cfg = growth.GrowthConfig.paper(3, "ff")
    g = growth.random_genomes(5, cfg, np.random.default_rng(0))
    types = np.zeros(cfg.body_shape, np.uint8)
    alpha = np.zeros(cfg.body_shape, np.float32)
    types[3, 3, 3], alpha[3, 3, 3] = SOFT, 1.0
    a = growth.grow(g, cfg, history=True)
    b = growth.grow(g, cfg, history=True, start=(types, alpha))
    assert np.array_equal(a.morphology, b.morphology) and np.array_equal(a.alpha, b.alpha)


def test_bad_start_states_are_rejected():
    cfg = growth.GrowthConfig.paper(3, "ff")
    g = growth.random_genomes(1, cfg, np.random.default_rng(0))
    with pytest.raises(ValueError, match="body shape"):
        growth.grow(g, cfg, start=(np.zeros((9, 9, 9), np.uint8), np.zeros((9, 9, 9))))
    with pytest.raises(ValueError, match="cell type ids"):
        growth.grow(g, cfg, start=(np.full((7, 7, 7), 6), np.zeros((7, 7, 7))))


def test_damaged_start_and_fitness_count_the_whole_grid(body):
    task = regen_evolve.start_from_body(body, "left")
    assert task.grid_cells == 729
    assert not task.start_types[:, :, :3].any() and not task.start_alpha[:, :, :3].any()
    assert np.array_equal(task.start_types[:, :, 3:], body[:, :, 3:])
    # The original body scores the maximum, the damaged one loses exactly the removed voxels.
    assert regen_evolve.matches(body[None], task)[0] == 729
    lost = np.count_nonzero(body[damage.cut_mask(body.shape, "left")])
    assert regen_evolve.matches(task.start_types[None], task)[0] == 729 - lost


def test_start_from_growth_keeps_growth_alphas_outside_the_cut():
    gcfg = growth.GrowthConfig.paper(3, "ff")
    genome = growth.random_genomes(1, gcfg, np.random.default_rng(3))[0]
    task = regen_evolve.start_from_growth(genome, gcfg, "top")
    dev = growth.grow_one(genome, gcfg)
    keep = ~damage.cut_mask(task.target.shape, "top")
    assert np.allclose(task.start_alpha[keep], dev.alpha[0, -1][keep])
    assert not task.start_alpha[~keep].any()


@pytest.mark.parametrize("network", ["ff", "lstm"])
def test_regeneration_run_is_seeded_and_resumes_to_the_same_result(body, tmp_path, network):
    cfg = regen_evolve.RegenEvolutionConfig.tiny(network)
    task = regen_evolve.start_from_body(body, "left")
    a = regen_evolve.run(cfg, task, 7, tmp_path / "a", progress=False)
    b = tmp_path / "b"
    regen_evolve.run(cfg, task, 7, b, progress=False, stop_after=3)  # "killed" after 3 generations
    assert not (b / "result.npz").exists()
    regen_evolve.run(cfg, task, 7, b, progress=False)
    ra, rb = regen_evolve.load_result(a), regen_evolve.load_result(b)
    assert np.array_equal(ra["genome"], rb["genome"]) and np.array_equal(ra["regrown"], rb["regrown"])
    pd.testing.assert_frame_equal(ra["generations"], rb["generations"])
    assert not (b / "checkpoint.npz").exists()
    gens = ra["generations"]
    assert len(gens) == cfg.generations and (gens["best"] >= gens["mean"]).all()
    # Elitism: the best never gets worse.
    assert (np.diff(gens["best"].to_numpy()) >= 0).all()
    assert ra["best_matches"] == regen_evolve.matches(ra["regrown"][None], task)[0]


def test_the_checkpoint_is_the_fitness_history_not_the_population(body, tmp_path):
    cfg = regen_evolve.RegenEvolutionConfig.tiny("lstm")
    task = regen_evolve.start_from_body(body, "left")
    out = tmp_path / "part"
    regen_evolve.run(cfg, task, 3, out, progress=False, stop_after=cfg.checkpoint_every)
    with np.load(out / "checkpoint.npz") as z:
        assert "population" not in z.files
        assert z["fitness_history"].shape == (cfg.checkpoint_every, cfg.population)
    # The old layout (a whole population) is refused with a one-line reason, not misread.
    np.savez(out / "checkpoint.npz", generation=np.int64(2), population=np.zeros((cfg.population, 3)),
             seed=np.int64(3), rows=np.array("[]"), best=np.zeros(3), elapsed=np.float64(0))
    with pytest.raises(ValueError, match="holds a whole population"):
        regen_evolve.run(cfg, task, 3, out, progress=False)


def test_a_folder_holding_another_run_is_refused(body, tmp_path):
    cfg = regen_evolve.RegenEvolutionConfig.tiny()
    task = regen_evolve.start_from_body(body, "left")
    regen_evolve.run(cfg, task, 1, tmp_path, progress=False, stop_after=1)
    with pytest.raises(ValueError, match="different regeneration run"):
        regen_evolve.run(cfg, task, 2, tmp_path, progress=False)


def test_a_start_rounded_differently_in_the_last_place_is_the_same_run(body, tmp_path):
    """Another machine's float32 growth moves a few start alphas by ~1e-6: the run resumes
    (config.json keeps the first machine's start); a start that really differs is refused."""
    import dataclasses

    cfg = regen_evolve.RegenEvolutionConfig.tiny(generations=3)
    task = regen_evolve.start_from_body(body, "left")
    alpha = task.start_alpha.astype(np.float64)
    alpha[task.start_types > 0] = 0.7
    task = dataclasses.replace(task, start_alpha=alpha.astype(np.float32))
    regen_evolve.run(cfg, task, 1, tmp_path, progress=False, stop_after=1)
    stored = json.loads((tmp_path / "config.json").read_text())["start_alpha"]
    moved = dataclasses.replace(task, start_alpha=(alpha - 0.1 * (task.start_types > 0)).astype(np.float32))
    with pytest.raises(ValueError, match="different regeneration run"):
        regen_evolve.run(cfg, moved, 1, tmp_path, progress=False)
    nudged = dataclasses.replace(task, start_alpha=(alpha + 2e-6 * (task.start_types > 0)).astype(np.float32))
    regen_evolve.run(cfg, nudged, 1, tmp_path, progress=False)
    assert json.loads((tmp_path / "config.json").read_text())["start_alpha"] == stored
    assert len(regen_evolve.load_result(tmp_path)["generations"]) == 3


def test_a_session_records_the_code_it_started_with(body, tmp_path, monkeypatch):
    """A run's session names the code it ran, read when it began: the tree may change (a
    commit) before the session ends. Here the 'version' changes once a checkpoint exists."""
    from softregen import provenance

    monkeypatch.setattr(provenance, "code_version",
                        lambda: "later" if (tmp_path / "checkpoint.npz").exists() else "started")
    regen_evolve.run(regen_evolve.RegenEvolutionConfig.tiny(generations=4), regen_evolve.start_from_body(body, "left"),
                     1, tmp_path, progress=False, stop_after=2)
    assert (tmp_path / "checkpoint.npz").exists()
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert [s["code_version"] for s in prov["sessions"]] == ["started"]


def test_a_session_that_never_ends_cleanly_keeps_its_record(body, tmp_path, monkeypatch):
    cfg = regen_evolve.RegenEvolutionConfig.tiny(generations=6)  # checkpoints every 2 generations
    task = regen_evolve.start_from_body(body, "left")
    calls, evaluate = [], regen_evolve.evaluate

    def evaluate_then_die(*a, **k):  # the process dies in generation 3, as on a machine shutdown
        calls.append(1)
        if len(calls) == 4:
            raise KeyboardInterrupt
        return evaluate(*a, **k)

    monkeypatch.setattr(regen_evolve, "evaluate", evaluate_then_die)
    with pytest.raises(KeyboardInterrupt):
        regen_evolve.run(cfg, task, 2, tmp_path, progress=False)
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert prov["status"] == "running" and prov["sessions"][-1]["generations"] == [0, 2]
    assert prov["sessions"][-1]["wall_s"] > 0
    monkeypatch.setattr(regen_evolve, "evaluate", evaluate)
    regen_evolve.run(cfg, task, 2, tmp_path, progress=False)
    prov = json.loads((tmp_path / "provenance.json").read_text())
    assert [s["generations"] for s in prov["sessions"]] == [[0, 2], [2, 6]]
    assert "no clean stop" in prov["sessions"][0]["stopped_by"] and "stopped_by" not in prov["sessions"][1]
    assert prov["status"] == "complete" and prov["sessions"][1]["generations_done"] == 4


def test_unknown_damage_is_rejected():
    with pytest.raises(ValueError, match="unknown damage"):
        regen_evolve.RegenEvolutionConfig(damage="middle")


def test_an_unfinished_run_can_be_cut_short_or_extended_to_the_same_result(body, tmp_path):
    task = regen_evolve.start_from_body(body, "left")
    short = regen_evolve.RegenEvolutionConfig.tiny(generations=4)
    long = regen_evolve.RegenEvolutionConfig.tiny(generations=8)
    ref = regen_evolve.load_result(regen_evolve.run(short, task, 3, tmp_path / "ref", progress=False))
    # Started as an 8-generation run, stopped after 2, finished as a 4-generation one.
    regen_evolve.run(long, task, 3, tmp_path / "cut", progress=False, stop_after=2)
    cut = regen_evolve.load_result(regen_evolve.run(short, task, 3, tmp_path / "cut", progress=False))
    assert np.array_equal(ref["genome"], cut["genome"])
    pd.testing.assert_frame_equal(ref["generations"], cut["generations"])
    # A finished run is not reopened with another length.
    with pytest.raises(ValueError, match="different regeneration run"):
        regen_evolve.run(long, task, 3, tmp_path / "cut", progress=False)


@pytest.mark.parametrize("network", ["ff", "lstm"])
def test_a_genome_regrows_the_same_body_whatever_is_grown_beside_it(body, network):
    # What lets a run skip its elites: regrowth is a per-individual computation.
    cfg = regen_evolve.RegenEvolutionConfig.tiny(network)
    task = regen_evolve.start_from_body(body, "left")
    g = growth.random_genomes(40, cfg.growth_config(), np.random.default_rng(5), scale=0.3)
    whole = regen_evolve.regrow(g, cfg, task)
    perm = np.random.default_rng(6).permutation(len(g))
    assert np.array_equal(regen_evolve.regrow(g[perm], cfg, task), whole[perm])
    assert np.array_equal(regen_evolve.regrow(g[7:19], cfg, task), whole[7:19])
    assert np.array_equal(regen_evolve.regrow(g[3:4], cfg, task), whole[3:4])


def test_evaluate_regrows_only_the_individuals_without_a_known_fitness(body):
    cfg = regen_evolve.RegenEvolutionConfig.tiny()
    task = regen_evolve.start_from_body(body, "left")
    g = growth.random_genomes(6, cfg.growth_config(), np.random.default_rng(1))
    full = regen_evolve.evaluate(g, cfg, task)
    assert np.array_equal(full, regen_evolve.matches(regen_evolve.regrow(g, cfg, task), task))
    known = np.array([-1.0, np.nan, -2.0, np.nan, np.nan, -3.0])
    part = regen_evolve.evaluate(g, cfg, task, known)
    assert list(part[[0, 2, 5]]) == [-1.0, -2.0, -3.0]  # kept, not regrown
    assert np.array_equal(part[[1, 3, 4]], full[[1, 3, 4]])
    with pytest.raises(ValueError, match="known fitness must have shape"):
        regen_evolve.evaluate(g, cfg, task, known[:3])


@pytest.mark.parametrize("network", ["ff", "lstm"])
def test_skipping_the_elites_gives_exactly_the_run_that_regrows_them(body, tmp_path, network):
    cfg = regen_evolve.RegenEvolutionConfig.tiny(network, generations=6, truncation=6, elitism=6)
    task = regen_evolve.start_from_body(body, "left")
    old = regen_evolve.load_result(regen_evolve.run(cfg, task, 4, tmp_path / "old", progress=False,
                                                    reevaluate_elites=True))
    new = regen_evolve.load_result(regen_evolve.run(cfg, task, 4, tmp_path / "new", progress=False))
    assert np.array_equal(old["genome"], new["genome"]) and np.array_equal(old["regrown"], new["regrown"])
    pd.testing.assert_frame_equal(old["generations"], new["generations"])


def test_the_cli_starts_from_the_growth_that_made_the_target(tmp_path, capsys, body):
    from softregen import cli, evolve

    gcfg = growth.GrowthConfig.paper(3, "ff")
    genome = growth.random_genomes(1, gcfg, np.random.default_rng(3))[0]
    grown = growth.grow_one(genome, gcfg, history=False).morphology[0]
    assert grown.any()
    evolve.save_genome(tmp_path / "g.npz", genome, gcfg)
    np.save(tmp_path / "t.npy", grown)
    np.save(tmp_path / "other.npy", body)
    argv = ["regen-evolve", str(tmp_path / "t.npy"), "--tiny", "--quiet", "--grown-by", str(tmp_path / "g.npz")]
    assert cli.main(argv + ["--out", str(tmp_path / "run")]) == 0
    capsys.readouterr()
    start = regen_evolve.load_result(tmp_path / "run")["start_alpha"]
    want = regen_evolve.start_from_growth(genome, gcfg, "left").start_alpha
    assert np.allclose(start, want) and not np.all(np.isin(start, (0.0, 1.0)))  # growth's alphas, not 1
    assert cli.main(["regen-evolve", str(tmp_path / "other.npy"), "--tiny", "--quiet", "--grown-by",
                     str(tmp_path / "g.npz"), "--out", str(tmp_path / "run2")]) == 2
    err = capsys.readouterr().err.strip()
    assert "grows a body other than" in err and len(err.splitlines()) == 1
    assert cli.main(argv[:-1] + [str(tmp_path / "missing.npz"), "--out", str(tmp_path / "run3")]) == 2
    assert "no such genome file" in capsys.readouterr().err


def test_a_sigterm_stops_regen_evolve_checkpointed_and_it_resumes_to_the_same_result(body, tmp_path, monkeypatch,
                                                                                      capsys):
    import os
    import signal

    from softregen import cli

    np.save(tmp_path / "t.npy", body)
    argv = ["regen-evolve", str(tmp_path / "t.npy"), "--tiny", "--quiet"]
    assert cli.main(argv + ["--out", str(tmp_path / "full")]) == 0
    calls, evaluate = [], regen_evolve.evaluate  # the tiny run checkpoints every 2 generations: the
    # SIGTERM comes in generation 0 and the stop writes the checkpoint after it itself

    def evaluate_then_term(*a, **k):
        calls.append(1)
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)
        return evaluate(*a, **k)

    monkeypatch.setattr(regen_evolve, "evaluate", evaluate_then_term)
    capsys.readouterr()
    assert cli.main(argv + ["--out", str(tmp_path / "part")]) == 1
    total = regen_evolve.RegenEvolutionConfig.tiny("ff").generations
    assert capsys.readouterr().err.strip() == (f"softregen regen-evolve: interrupted after generation 1 of {total}: "
                                               "rerun the same command to resume")
    assert regen_evolve.checkpointed_generation(tmp_path / "part") == 1
    prov = json.loads((tmp_path / "part" / "provenance.json").read_text())
    assert prov["status"] == "stopped" and prov["sessions"][-1]["stopped_by"] == "SIGTERM"
    monkeypatch.setattr(regen_evolve, "evaluate", evaluate)
    assert cli.main(argv + ["--out", str(tmp_path / "part")]) == 0
    a, b = regen_evolve.load_result(tmp_path / "full"), regen_evolve.load_result(tmp_path / "part")
    assert np.array_equal(a["genome"], b["genome"]) and np.array_equal(a["regrown"], b["regrown"])
    cols = ["best", "mean", "median"]
    pd.testing.assert_frame_equal(a["generations"][cols], b["generations"][cols])
