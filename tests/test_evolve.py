"""Evolution runs: outputs, resuming after a kill, elite reuse, and the evolve/grow commands."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from softregen import backends, cli, evolve, growth, morphology
from softregen.evolve import EvolutionConfig

ROOT = Path(__file__).resolve().parents[1]


def _config(**kw):
    base = dict(population=12, generations=6, fitness="stand-in")
    base.update(kw)
    return EvolutionConfig.paper(base.pop("dim", 2), base.pop("network", "ff"), **base)


def _results(path: Path) -> dict:
    """Everything a run produces that must not depend on interruptions (timings excluded)."""
    table = pd.read_csv(path / "generations.csv").drop(columns=list(evolve.TIMING_COLUMNS))
    with np.load(path / "best.npz") as z:
        best = {k: z[k] for k in z.files}
    with np.load(path / "final_population.npz") as z:
        final = {k: z[k] for k in z.files}
    return {"table": table, "best": best, "final": final}


def _assert_same(a: dict, b: dict):
    pd.testing.assert_frame_equal(a["table"], b["table"])
    for part in ("best", "final"):
        assert a[part].keys() == b[part].keys()
        for k in a[part]:
            np.testing.assert_array_equal(a[part][k], b[part][k], err_msg=f"{part}[{k}]")


def test_run_writes_the_run_folder(tmp_path):
    config = _config()
    out = evolve.run(config, 3, tmp_path / "run", progress=False)
    for name in ("config.json", "provenance.json", "generations.csv", "best.npz", "best_genome.npz",
                 "final_population.npz"):
        assert (out / name).exists(), name
    assert not (out / "checkpoint.npz").exists()
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["status"] == "complete" and prov["seed"] == 3 and prov["code_version"]
    assert prov["wall_s"] > 0 and prov["machine"]["cpus"]
    run = evolve.load_run(out)
    assert run.config == config and run.seed == 3
    t = run.generations
    assert list(t["generation"]) == list(range(6))
    assert (np.diff(t["best_so_far"]) >= 0).all()
    assert (t["best"] >= t["q90"]).all() and (t["q90"] >= t["median"]).all() and (t["median"] >= t["min"]).all()
    # With elitism and a deterministic fitness the best never gets worse.
    assert (np.diff(t["best"]) >= 0).all()
    # The stored best genome regrows the stored best body.
    g = int(run.best["best_generation"])
    genome, body = run.best_of(g)
    np.testing.assert_array_equal(growth.grow_one(genome, config.growth_config()).morphology[0], body)
    assert run.best["history_types"].shape == (11, 1, 7, 7)


def test_resumed_run_ends_identical_to_an_uninterrupted_one(tmp_path):
    config = _config(dim=3, population=10, generations=5)
    full = evolve.run(config, 7, tmp_path / "full", progress=False)
    part = tmp_path / "part"
    evolve.run(config, 7, part, progress=False, stop_after=2)
    assert json.loads((part / "provenance.json").read_text())["status"] == "stopped"
    assert len(pd.read_csv(part / "generations.csv")) == 2
    evolve.run(config, 7, part, progress=False, stop_after=1)
    evolve.run(config, 7, part, progress=False)
    _assert_same(_results(full), _results(part))
    prov = json.loads((part / "provenance.json").read_text())
    assert [s["generations"] for s in prov["sessions"]] == [[0, 2], [2, 3], [3, 5]]
    # Running a finished run again changes nothing.
    evolve.run(config, 7, part, progress=False)
    _assert_same(_results(full), _results(part))


_KILLABLE = """
import sys, time
from softregen import backends, evolve

class Slow(backends.LocalBackend):
    def evaluate(self, bodies):
        time.sleep(0.15)
        return super().evaluate(bodies)

config = evolve.EvolutionConfig.from_dict({config!r})
evolve.run(config, 11, sys.argv[1], backend=Slow(config.make_fitness()), progress=False)
"""


@pytest.mark.slow
def test_a_killed_process_resumes_to_the_same_result(tmp_path):
    config = _config(generations=8)
    full = evolve.run(config, 11, tmp_path / "full", progress=False)
    out = tmp_path / "killed"
    script = _KILLABLE.format(config=config.to_dict())
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    for delay in (0.3, 0.45):  # kill twice, at arbitrary moments (mid-generation, mid-write)
        proc = subprocess.Popen([sys.executable, "-c", script, str(out)], env=env)
        deadline = time.time() + 60
        while not (out / "checkpoint.npz").exists() and time.time() < deadline and proc.poll() is None:
            time.sleep(0.02)
        time.sleep(delay)
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert not (out / "final_population.npz").exists(), "the run finished before it was killed"
    evolve.run(config, 11, out, progress=False)
    _assert_same(_results(full), _results(out))


def test_a_sigterm_stops_after_the_generation_and_the_cli_says_so(tmp_path, monkeypatch, capsys):
    argv = ["evolve", "--dim", "2", "--seed", "3", "--generations", "5", "--population", "8",
            "--fitness", "stand-in", "--quiet"]
    assert cli.main(argv + ["--out", str(tmp_path / "full")]) == 0
    calls, grow = [], growth.grow

    def grow_then_term(*a, **k):  # a SIGTERM arrives while a body grows in the first generation
        calls.append(1)
        if len(calls) == 2:
            os.kill(os.getpid(), signal.SIGTERM)
        return grow(*a, **k)

    monkeypatch.setattr(evolve.growth, "grow", grow_then_term)
    capsys.readouterr()
    assert cli.main(argv + ["--out", str(tmp_path / "part")]) == 1
    err = capsys.readouterr().err.strip()
    assert err == "softregen evolve: interrupted after generation 1 of 5: rerun the same command to resume"
    prov = json.loads((tmp_path / "part" / "provenance.json").read_text())
    assert prov["status"] == "stopped" and prov["sessions"][-1]["stopped_by"] == "SIGTERM"
    assert len(pd.read_csv(tmp_path / "part" / "generations.csv")) == 1  # the generation finished, checkpointed
    assert (tmp_path / "part" / "checkpoint.npz").exists()
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL  # the handler is gone after the run
    monkeypatch.setattr(evolve.growth, "grow", grow)
    assert cli.main(argv + ["--out", str(tmp_path / "part")]) == 0
    _assert_same(_results(tmp_path / "full"), _results(tmp_path / "part"))


def test_a_session_that_never_ends_cleanly_keeps_its_record(tmp_path, monkeypatch):
    config = _config(generations=6)
    out = tmp_path / "run"
    saved, save, grow = [], evolve._save_checkpoint, growth.grow

    def count_saves(*a, **k):
        saved.append(1)
        return save(*a, **k)

    def grow_then_die(*a, **k):  # the process dies inside generation 3, as on a machine shutdown
        if len(saved) == 3:
            raise KeyboardInterrupt
        return grow(*a, **k)

    monkeypatch.setattr(evolve, "_save_checkpoint", count_saves)
    monkeypatch.setattr(evolve.growth, "grow", grow_then_die)
    with pytest.raises(KeyboardInterrupt):
        evolve.run(config, 5, out, progress=False)
    prov = json.loads((out / "provenance.json").read_text())
    assert prov["status"] == "running" and prov["sessions"][-1]["generations"] == [0, 3]
    assert prov["sessions"][-1]["wall_s"] > 0  # kept after every generation, not only at the end
    monkeypatch.setattr(evolve.growth, "grow", grow)
    evolve.run(config, 5, out, progress=False, stop_after=1)
    prov = json.loads((out / "provenance.json").read_text())
    assert [s["generations"] for s in prov["sessions"]] == [[0, 3], [3, 4]]
    assert "no clean stop" in prov["sessions"][0]["stopped_by"] and "stopped_by" not in prov["sessions"][1]
    # a record from before sessions were kept per generation: the killed session has no generations
    del prov["sessions"][1]["generations"], prov["sessions"][1]["wall_s"]
    prov["status"] = "running"
    (out / "provenance.json").write_text(json.dumps(prov))
    evolve.run(config, 5, out, progress=False)
    prov = json.loads((out / "provenance.json").read_text())
    table = pd.read_csv(out / "generations.csv")
    assert [s["generations"] for s in prov["sessions"]] == [[0, 3], [3, 4], [4, 6]]
    assert prov["sessions"][1]["wall_s"] == pytest.approx(table["wall_s"][3], abs=1e-3)
    assert prov["status"] == "complete"
    assert prov["wall_s"] == pytest.approx(sum(s["wall_s"] for s in prov["sessions"]), abs=1e-2)


def test_elites_are_not_re_evaluated_and_reuse_changes_nothing(tmp_path):
    config = _config(population=10, generations=4)
    a = evolve.run(config, 2, tmp_path / "a", progress=False)
    b = evolve.run(config.replace(reevaluate_elites=True), 2, tmp_path / "b", progress=False)
    ta, tb = pd.read_csv(a / "generations.csv"), pd.read_csv(b / "generations.csv")
    assert (ta["simulated"].iloc[1:] <= config.population - config.elitism).all()
    cols = ["best", "mean", "median", "best_so_far", "best_distance", "diverged"]
    pd.testing.assert_frame_equal(ta[cols], tb[cols])
    # In 2D the fitness is the distance, also for an elite that was not re-simulated.
    np.testing.assert_array_equal(ta["best_distance"], ta["best"])


class _Counting(backends.LocalBackend):
    def __init__(self, fitness):
        super().__init__(fitness)
        self.seen = []

    def evaluate(self, bodies):
        self.seen.append(len(bodies))
        return super().evaluate(bodies)


def test_evaluate_population_runs_each_distinct_body_once():
    rng = np.random.default_rng(0)
    distinct = rng.integers(0, 5, size=(3, 1, 7, 7)).astype(np.uint8)
    bodies = distinct[[0, 1, 0, 2, 1, 0]]
    known = np.array([np.nan, 9.0, np.nan, np.nan, np.nan, np.nan])
    backend = _Counting(backends.StandInFitness(2))
    ev, n_eval, n_unique = evolve.evaluate_population(bodies, known, backend)
    direct = backends.StandInFitness(2)(bodies)
    assert backend.seen == [3] and n_eval == 3 and n_unique == 3
    np.testing.assert_array_equal(ev.fitness[[0, 2, 3, 4, 5]], direct.fitness[[0, 2, 3, 4, 5]])
    assert ev.fitness[1] == 9.0  # a known (elite) fitness is kept


def test_a_folder_holding_another_run_is_refused(tmp_path):
    out = evolve.run(_config(generations=1), 0, tmp_path / "run", progress=False)
    with pytest.raises(evolve.RunFolderError, match="different config or seed"):
        evolve.run(_config(generations=1), 1, out, progress=False)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("x")
    with pytest.raises(evolve.RunFolderError, match="not empty"):
        evolve.run(_config(generations=1), 0, tmp_path / "other", progress=False)


def test_paper_presets():
    c2, c3 = EvolutionConfig.paper_2d(), EvolutionConfig.paper_3d("lstm")
    assert (c2.population, c2.generations, c2.sigma, c2.truncation, c2.elitism) == (300, 500, 0.03, 60, 1)
    assert (c3.population, c3.generations, c3.sigma, c3.truncation, c3.elitism) == (100, 300, 0.1, 20, 20)
    assert c3.growth_config().num_inputs == 54 and c2.growth_config().num_inputs == 18
    small = EvolutionConfig.paper(3, population=50)
    assert (small.truncation, small.elitism) == (10, 10)
    assert EvolutionConfig.from_dict(c3.to_dict()) == c3


def test_stand_in_fitness_scores_empty_bodies_zero_and_charges_voxels_in_3d():
    empty = np.zeros((1, 7, 7, 7), np.uint8)
    soft = np.ones((1, 7, 7, 7), np.uint8)
    ev = backends.StandInFitness(3)(np.concatenate([empty, soft]))
    assert ev.fitness[0] == 0.0
    assert ev.fitness[1] == pytest.approx(-backends.VOXEL_COST_3D * 343)


def test_cli_evolve_then_grow(tmp_path, capsys):
    out = tmp_path / "run"
    rc = cli.main(["evolve", "--dim", "2", "--network", "lstm", "--seed", "4", "--generations", "3",
                   "--population", "8", "--fitness", "stand-in", "--out", str(out), "--quiet"])
    assert rc == 0
    run = evolve.load_run(out)
    assert run.config.population == 8 and run.config.network == "lstm"
    robot = tmp_path / "robot.vxa"
    assert cli.main(["grow", str(out), "--out", str(robot)]) == 0
    np.testing.assert_array_equal(morphology.load(robot), run.best_of(int(run.best["best_generation"]))[1])
    assert cli.main(["grow", str(out / "best_genome.npz"), "--out", str(tmp_path / "r.npy"),
                     "--strip", str(tmp_path / "strip.png")]) == 0
    assert (tmp_path / "strip.png").stat().st_size > 0
    np.testing.assert_array_equal(np.load(tmp_path / "r.npy"), morphology.load(robot))
    raw = tmp_path / "g.npy"
    np.save(raw, run.best_genome)
    assert cli.main(["grow", str(raw), "--dim", "2", "--network", "lstm", "--out", str(tmp_path / "r2.npy")]) == 0
    np.testing.assert_array_equal(np.load(tmp_path / "r2.npy"), morphology.load(robot))
    assert cli.main(["grow", str(out), "--generation", "1", "--out", str(tmp_path / "g1.npy")]) == 0


@pytest.mark.parametrize("argv,message", [
    (["grow", "missing_dir", "--out", "x.vxa"], "no such genome"),
    (["grow", "{raw}", "--out", "x.vxa"], "needs --dim and --network"),
    (["grow", "{raw}", "--dim", "3", "--network", "ff", "--out", "x.vxa"], "weights"),
    (["evolve", "--dim", "2", "--seed", "-1", "--out", "x"], "--seed"),
    (["evolve", "--dim", "2", "--seed", "0", "--address", "a:1", "--out", "x"], "--backend ray"),
    (["evolve", "--dim", "3", "--seed", "0", "--fitness-ensemble", "0", "--out", "x"], "--fitness-ensemble: must be >= 1"),
    (["evolve", "--dim", "3", "--seed", "0", "--fitness", "stand-in", "--fitness-ensemble", "3", "--out", "x"],
     "simulator fitness only"),
    (["evolve", "--dim", "3", "--seed", "0", "--fitness", "stand-in", "--fitness-rescore", "0.2", "--out", "x"],
     "simulator fitness only"),
    (["evolve", "--dim", "3", "--seed", "0", "--fitness-rescore", "2", "--out", "x"], "--fitness-rescore: must be in [0, 1]"),
])
def test_cli_errors_are_one_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save(tmp_path / "raw.npy", np.zeros(10, np.float32))
    argv = [a.replace("{raw}", str(tmp_path / "raw.npy")) for a in argv]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err


def test_missing_ray_says_how_to_install_it(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *a, **kw):
        if name == "ray" or name.startswith("ray."):
            raise ImportError("No module named 'ray'")
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(backends.RayUnavailable, match=r"pip install 'softregen\[ray\]'"):
        backends.make_backend("ray", backends.StandInFitness(2))


def test_empty_fitness_replaces_the_score_of_empty_bodies():
    bodies = np.zeros((3, 1, 7, 7), np.uint8)
    bodies[1, 0, 3, 2:5] = [3, 4, 3]
    ev, _, _ = evolve.evaluate_population(bodies, np.full(3, np.nan), backends.LocalBackend(backends.StandInFitness(2)),
                                          empty_fitness=-20.0)
    assert ev.fitness[0] == ev.fitness[2] == -20.0 and ev.fitness[1] > 0


def test_fitness_curve_is_the_mean_over_runs_with_a_ci_around_it():
    a = pd.DataFrame({"best_so_far": [0.0, 1.0, 2.0, 3.0]})
    b = pd.DataFrame({"best_so_far": [1.0, 2.0, 4.0]})
    c = evolve.fitness_curve([a, b, b])
    assert list(c["generation"]) == [0, 1, 2] and (c["runs"] == 3).all()
    np.testing.assert_allclose(c["mean"], [2 / 3, 5 / 3, 10 / 3])
    assert (c["low"] <= c["mean"]).all() and (c["mean"] <= c["high"]).all()
    same = evolve.fitness_curve([a, a])
    np.testing.assert_array_equal(same["low"], same["high"])


def _sim_or_skip():
    try:
        import softregen.sim  # noqa: F401
    except ImportError as e:  # the simulator needs taichi
        pytest.skip(f"softregen.sim is not importable: {e}")


@pytest.mark.slow
def test_a_toy_run_with_the_simulator_and_its_best_robots_trajectory(tmp_path):
    _sim_or_skip()
    config = EvolutionConfig.paper(2, "ff", population=5, generations=2, sim_time=0.02, settle_time=0.01)
    out = evolve.run(config, 0, tmp_path / "run", progress=False)
    run = evolve.load_run(out)
    t = run.generations
    assert len(t) == 2 and np.isfinite(t[["best", "mean"]].to_numpy()).all()
    g = int(run.best["best_generation"])
    body = run.best["morphology"][g]
    # The run's fitness of its best body is what the simulator gives that body alone.
    direct = backends.SimulatorFitness(2, {"sim_time": 0.02, "settle_time": 0.01, "settle_early": True})(body[None])
    assert direct.fitness[0] == pytest.approx(run.best["fitness"][g], abs=1e-12)
    if body.any():
        info = evolve.save_trajectory(tmp_path / "traj.npz", body, 2, record_every=20, sim_time=0.02,
                                      settle_time=0.01)
        with np.load(tmp_path / "traj.npz") as z:
            assert z["pos"].shape == (info["frames"], int((body > 0).sum()), 3)
            np.testing.assert_array_equal(z["material"], body[body > 0])


def test_fitness_ensemble_reduces_runs_at_slightly_smaller_time_steps():
    _sim_or_skip()
    from softregen.sim import simulate

    rng = np.random.default_rng(3)
    bodies = rng.integers(0, 5, size=(3, 3, 4, 4)).astype(np.uint8)
    bodies[1] = 0  # an empty body is not simulated and scores 0
    overrides = {"sim_time": 0.06, "settle_time": 0.02, "settle_early": False}
    single = backends.SimulatorFitness(3, overrides)
    for reduce, fn in (("median", np.median), ("min", np.min)):
        fit = backends.SimulatorFitness(3, overrides, ensemble=3, reduce=reduce)
        assert [fit.sim_config(k).dt_frac for k in range(3)] == [0.9, 0.895, 0.89]
        assert fit.sim_config(2).sim_time == 0.06  # the overrides hold for every member
        runs = [simulate([bodies[0], bodies[2]], fit.sim_config(k)) for k in range(3)]
        ev = fit(bodies)
        np.testing.assert_allclose(ev.distance[[0, 2]], fn([r.distance for r in runs], axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(ev.fitness[[0, 2]], fn([r.fitness for r in runs], axis=0), rtol=0, atol=1e-12)
        assert ev.fitness[1] == 0 and ev.distance[1] == 0
        assert fit.describe()["ensemble"] == 3 and fit.describe()["reduce"] == reduce
    np.testing.assert_array_equal(single(bodies).distance[[0, 2]],
                                  simulate([bodies[0], bodies[2]], single.sim_config()).distance)


def test_fitness_ensemble_settings_are_checked():
    with pytest.raises(ValueError, match="ensemble"):
        EvolutionConfig.paper(3, fitness_ensemble=0)
    with pytest.raises(ValueError, match="reduce"):
        EvolutionConfig.paper(3, fitness_ensemble=3, fitness_reduce="max")
    with pytest.raises(ValueError, match="simulator fitness only"):
        EvolutionConfig.paper(3, fitness="stand-in", fitness_ensemble=3)
    cfg = EvolutionConfig.paper(3, fitness_ensemble=5, fitness_reduce="min")
    assert EvolutionConfig.from_dict(cfg.to_dict()) == cfg
    assert cfg.make_fitness().ensemble == 5
    # a run folder written before these fields existed still reads as the same config
    old = {k: v for k, v in EvolutionConfig.paper(3).to_dict().items() if not k.startswith("fitness_")}
    assert EvolutionConfig.from_dict(old) == EvolutionConfig.paper(3)


class _ByVoxels:
    """A fake rescoring run: the fitness is looked up by the body's voxel count."""

    def __init__(self, table):
        self.table = table

    def __call__(self, bodies):
        v = (bodies.reshape(len(bodies), -1) > 0).sum(1)
        f = np.array([self.table[int(k)] for k in v], dtype=np.float64)
        return backends.Evaluation(f, f + 1.0, np.zeros(len(bodies), dtype=bool))


def _bodies_with_voxel_counts(counts):
    bodies = np.zeros((len(counts), 1, 7, 7), np.uint8)
    for i, c in enumerate(counts):
        bodies[i].reshape(-1)[:c] = 1
    return bodies


def test_rescore_top_rescores_until_the_top_holds_only_rescored_fitness():
    # Bodies 1..5 voxels (body 5 is a copy of body 3); single-run fitness falls with the index.
    bodies = _bodies_with_voxel_counts([1, 2, 3, 4, 5, 3])
    single = np.array([10.0, 9.0, 8.0, 7.0, 6.0, 8.0])
    ev = backends.Evaluation(single.copy(), single + 1.0, np.zeros(6, dtype=bool))
    # Body 0 is a chaotic hopper (its other runs go 1 and 2), the others are steady.
    members = [_ByVoxels({1: 1.0, 2: 9.0, 3: 8.0, 4: 7.0, 5: 6.0}),
               _ByVoxels({1: 2.0, 2: 9.0, 3: 8.5, 4: 7.0, 5: 6.0})]
    backend = _Counting(backends.StandInFitness(2))
    backend.evaluate = lambda b, fitness=None: (backend.seen.append(len(b)), fitness(b))[1]
    out, done, n_sim, rounds = evolve.rescore_top(bodies, ev, single, np.zeros(6, bool), 2, members, backend)
    # Round 1 rescores bodies 0 and 1; the hopper drops to median(10, 1, 2) = 2, so body 2 (and
    # its copy, body 5) now rank in the top 2 on one run: round 2 rescores them.
    assert rounds == 2 and n_sim == 3 and backend.seen == [2, 2, 1, 1]
    np.testing.assert_array_equal(out.fitness, [2.0, 9.0, 8.0, 7.0, 6.0, 8.0])
    np.testing.assert_array_equal(done, [True, True, True, False, False, True])
    assert out.distance[0] == 3.0  # median of the runs' distances (11, 2, 3)
    top = evolve.ga.ranking(out.fitness)[:2]
    assert done[top].all()
    # A body already rescored (an elite) keeps its score and lends it to its copies.
    was = np.array([False, False, True, False, False, False])
    ev2 = backends.Evaluation(np.array([10.0, 9.0, 4.5, 7.0, 6.0, 8.0]), single + 1.0, np.zeros(6, dtype=bool))
    out2, done2, _, _ = evolve.rescore_top(bodies, ev2, single, was, 2, members, backend)
    assert out2.fitness[2] == out2.fitness[5] == 4.5 and done2[5]


def test_rescore_settings_are_checked_and_recorded():
    with pytest.raises(ValueError, match="fitness_ensemble >= 2"):
        EvolutionConfig.paper(3, fitness_rescore=0.2)
    with pytest.raises(ValueError, match="fraction"):
        EvolutionConfig.paper(3, fitness_rescore=1.5, fitness_ensemble=3)
    with pytest.raises(ValueError, match="simulator fitness only"):
        EvolutionConfig.paper(3, fitness="stand-in", fitness_rescore=0.2, fitness_ensemble=3)
    cfg = EvolutionConfig.paper(3, fitness_rescore=0.2, fitness_ensemble=3)
    assert cfg.rescore_count() == 20 and cfg.make_fitness().ensemble == 1
    assert [m.sim_config().dt_frac for m in cfg.rescore_fitnesses()] == [0.895, 0.89]
    d = cfg.describe_fitness()["rescore"]
    assert d["dt_frac"] == [0.9, 0.895, 0.89] and d["top"] == 20 and "top" in d["rule"]
    assert EvolutionConfig.from_dict(cfg.to_dict()) == cfg


@pytest.mark.slow
def test_a_rescored_run_resumes_exactly_and_rescoring_everyone_is_the_ensemble(tmp_path):
    _sim_or_skip()
    toy = dict(population=6, generations=3, sim_time=0.03, settle_time=0.01, fitness_ensemble=3)
    config = EvolutionConfig.paper(3, "ff", fitness_rescore=0.34, **toy)
    full = evolve.run(config, 5, tmp_path / "full", progress=False)
    part = tmp_path / "part"
    evolve.run(config, 5, part, progress=False, stop_after=1)
    evolve.run(config, 5, part, progress=False)
    _assert_same(_results(full), _results(part))
    t = pd.read_csv(full / "generations.csv")
    assert {"best_single_run", "top_single_run", "rescored", "rescore_rounds"} <= set(t.columns)
    assert (t["top_single_run"] >= t["best_single_run"]).all()
    assert json.loads((full / "config.json").read_text())["fitness"]["rescore"]["top"] == 2
    # Rescoring the whole population is the ensemble fitness, body for body.
    every = evolve.run(EvolutionConfig.paper(3, "ff", fitness_rescore=1.0, **toy), 5, tmp_path / "every",
                       progress=False)
    ens = evolve.run(EvolutionConfig.paper(3, "ff", **toy), 5, tmp_path / "ens", progress=False)
    cols = ["best", "mean", "median", "best_so_far", "best_distance", "diverged"]
    pd.testing.assert_frame_equal(pd.read_csv(every / "generations.csv")[cols], pd.read_csv(ens / "generations.csv")[cols])


def test_an_f32_run_scores_with_the_f32_engine_and_old_configs_stay_f64(tmp_path, capsys):
    from softregen.sim import SimConfig, simulate

    out = tmp_path / "f32"
    assert cli.main(["evolve", "--dim", "2", "--seed", "0", "--population", "4", "--generations", "2",
                     "--sim-time", "0.03", "--settle-time", "0.01", "--sim-precision", "f32", "--quiet",
                     "--out", str(out)]) == 0
    run = evolve.load_run(out)
    assert run.config.sim_precision == "f32"
    assert json.loads((out / "config.json").read_text())["config"]["sim_precision"] == "f32"
    g = int(run.best["best_generation"])
    body = run.best_of(g)[1]
    cfg = SimConfig.paper_2d(sim_time=0.03, settle_time=0.01, settle_early=True)
    f32, f64 = (float(simulate([body], replace(cfg, precision=p)).fitness[0]) for p in ("f32", "f64"))
    assert run.best["fitness"][g] == f32 and (f32 != f64 or not body.any())
    old = EvolutionConfig.paper(2).to_dict()
    del old["sim_precision"]  # a config.json written before the field: the reference engine
    assert EvolutionConfig.from_dict(old).sim_precision == "f64"
    with pytest.raises(ValueError, match="sim_precision must be"):
        EvolutionConfig.paper(2, sim_precision="f16")
    with pytest.raises(ValueError, match="simulator fitness only"):
        EvolutionConfig.paper(2, fitness="stand-in", sim_precision="f32")


def test_the_checkpoint_holds_the_fitness_history_and_older_whole_state_checkpoints_still_resume(tmp_path):
    config = _config(network="lstm", population=10, generations=5)
    full = evolve.run(config, 4, tmp_path / "full", progress=False)
    evolve.run(config, 4, tmp_path / "new", progress=False, stop_after=2)
    with np.load(tmp_path / "new" / "checkpoint.npz") as z:
        assert "fitness_history" in z.files and "population" not in z.files
        assert z["fitness_history"].shape == (2, 10)
        arrays = {k: z[k] for k in z.files}
    state = evolve.checkpoint_state(arrays, config)  # the replayed state is the run's own
    assert state.generation == 2 and state.population.shape == (10, config.growth_config().num_params)
    # the same stop written in the format of runs begun before the fitness history
    evolve.run(config, 4, tmp_path / "old", progress=False, stop_after=2)
    old = {k: v for k, v in arrays.items() if k != "fitness_history"}
    old.update(population=state.population, fitness=state.fitness, parents=state.parents, elite=state.elite)
    np.savez_compressed(tmp_path / "old" / "checkpoint.npz", **old)
    for name in ("new", "old"):
        evolve.run(config, 4, tmp_path / name, progress=False, stop_after=1)
        if name == "old":  # a run of the older format keeps it
            with np.load(tmp_path / name / "checkpoint.npz") as z:
                assert "population" in z.files and "fitness_history" not in z.files
        evolve.run(config, 4, tmp_path / name, progress=False)
        _assert_same(_results(full), _results(tmp_path / name))
    del arrays["fitness_history"]
    np.savez_compressed(tmp_path / "new" / "checkpoint.npz", **arrays)
    with pytest.raises(ValueError, match="neither the GA's fitness history nor its state"):
        evolve.load_checkpoint_arrays(tmp_path / "new")
