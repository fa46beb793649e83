"""Choosing the regeneration targets: feet, the pick rule, the written files."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from softregen import morphology, targets
from softregen.materials import BONE, MUSCLE, SOFT
from softregen.targets import Candidate


def _legged(legs, height=2):
    """A 7x7x7 body: a torso three layers thick from z = height, on legs (y, x) standing on the
    floor (every cut of the 7x7x7 grid then removes part of it and leaves part)."""
    m = np.zeros((7, 7, 7), np.uint8)
    m[height:height + 3, 1:6, 1:6] = SOFT
    for y, x in legs:
        m[:height, y, x] = MUSCLE
    return m


BIPED = _legged([(3, 1), (3, 5)])
TRIPOD = _legged([(1, 1), (1, 5), (5, 3)])
MULTIPED = _legged([(1, 1), (1, 3), (1, 5), (5, 1), (5, 3), (5, 5)])
SLAB = np.zeros((7, 7, 7), np.uint8)
SLAB[0:5, 1:6, 1:6] = BONE


def test_hand_made_bodies_have_the_feet_they_were_made_with():
    assert targets.feet(BIPED) == 2 and targets.shape_class(2) == "biped"
    assert targets.feet(TRIPOD) == 3 and targets.shape_class(3) == "tripod"
    assert targets.feet(MULTIPED) == 6 and targets.shape_class(6) == "multiped"
    assert targets.feet(SLAB) == 1 and targets.shape_class(1) == "monoped"
    assert targets.feet(np.zeros((7, 7, 7), np.uint8)) == 0


def test_feet_are_counted_on_the_lowest_layer_with_face_contacts_only():
    lifted = np.zeros((7, 7, 7), np.uint8)
    lifted[2:] = BIPED[:5]  # the same biped two layers up: its lowest layer is still its feet
    assert targets.feet(lifted) == 2
    corner = np.zeros((7, 7, 7), np.uint8)
    corner[0, 0, 0] = corner[0, 1, 1] = SOFT  # touching along an edge only: two feet
    corner[1, 0:2, 0:2] = SOFT
    assert targets.feet(corner) == 2
    with pytest.raises(ValueError, match="0 or more feet"):
        targets.shape_class(-1)


def _cand(m, *dist, gen=0):
    return Candidate(m, tuple(float(d) for d in dist), run="r", generation=gen)


def test_pick_takes_the_best_walker_of_each_class():
    c = [_cand(BIPED, 30, 31, 29), _cand(TRIPOD, 25, 25, 26), _cand(MULTIPED, 40, 10, 41),
         _cand(_legged([(2, 1), (2, 5)]), 35, 34, 36, gen=7),  # a better biped
         _cand(_legged([(1, 1), (5, 5)]), 50, 1, 2, gen=9)]  # a lucky hopper: median 2
    picks = dict(targets.pick(c))
    assert list(picks) == ["biped", "tripod", "multiped"]
    assert picks["biped"].generation == 7 and picks["biped"].robust_distance == 35
    assert picks["tripod"].feet == 3 and picks["multiped"].feet == 6


def test_pick_drops_slow_bodies_and_duplicates_and_fills_a_missing_class():
    slow_tripod = _cand(TRIPOD, 12, 12, 12)  # below the 20-voxel-length bar
    two_pieces = TRIPOD.copy()
    two_pieces[6, 6, 6] = SOFT
    c = [_cand(BIPED, 30, 30, 30), _cand(BIPED, 30, 30, 30, gen=5), slow_tripod, _cand(two_pieces, 40, 40, 40),
         _cand(MULTIPED, 28, 27, 29), _cand(SLAB, 22, 22, 22)]
    picks = targets.pick(c)
    assert [cls for cls, _ in picks] == ["biped", "tripod", "multiped"]
    got = dict(picks)
    assert got["biped"].generation == 0  # the first of two identical bodies
    assert got["tripod"].feet == 1  # no tripod walks well: the monoped fills its place
    assert len({p.feet for _, p in picks}) == 3
    with pytest.raises(ValueError, match="three different numbers of feet"):
        targets.pick([_cand(BIPED, 30, 30, 30), _cand(MULTIPED, 28, 27, 29), slow_tripod])
    with pytest.raises(ValueError, match="none of 2 candidates is one piece travelling >= 20"):
        targets.pick([slow_tripod, _cand(two_pieces, 40, 40, 40)])
    partial = targets.pick([_cand(BIPED, 30, 30, 30), _cand(MULTIPED, 28, 27, 29), slow_tripod], partial=True)
    assert [cls for cls, _ in partial] == ["biped", "multiped"]


def test_a_body_a_cut_misses_or_removes_whole_is_not_a_target():
    wall = np.zeros((7, 7, 7), np.uint8)  # one voxel thick on the grid's right edge: the left cut misses it
    wall[:, :, 6] = SOFT
    low = np.zeros((7, 7, 7), np.uint8)  # three layers high: the bottom cut removes all of it
    low[0:3, 1:6, 1:6] = SOFT
    assert not targets.cuts_bite(wall) and not targets.cuts_bite(low)
    assert targets.cuts_bite(BIPED) and targets.cuts_bite(TRIPOD) and targets.cuts_bite(SLAB)
    picks = dict(targets.pick([_cand(wall, 60, 60, 60), _cand(low, 50, 50, 50), _cand(BIPED, 30, 30, 30),
                               _cand(TRIPOD, 25, 25, 25), _cand(MULTIPED, 22, 22, 22)]))
    assert np.array_equal(picks["biped"].morphology, BIPED)  # not the faster wall or the low slab
    t = targets.candidates_table([_cand(wall, 60, 60, 60), _cand(BIPED, 30, 30, 30)])
    assert list(t["walks_well"]) == [True, True] and list(t["cuts_bite"]) == [False, True]
    assert list(t["eligible"]) == [False, True]
    with pytest.raises(ValueError, match="every cut bites"):
        targets.pick([_cand(wall, 60, 60, 60)])


def test_candidates_table_says_which_walk_well():
    two_pieces = TRIPOD.copy()
    two_pieces[6, 6, 6] = SOFT
    c = [_cand(BIPED, 30, 31, 29), _cand(TRIPOD, 12, 12, 12), _cand(two_pieces, 40, 40, 40)]
    t = targets.candidates_table(c)
    assert list(t["walks_well"]) == [True, False, False] and list(t["one_piece"]) == [True, True, False]
    assert list(t["feet"]) == [2, 3, 3] and list(t["class"]) == ["biped", "tripod", "tripod"]
    assert t.loc[0, "robust_distance"] == 30 and (t.loc[0, "distance_min"], t.loc[0, "distance_max"]) == (29, 31)
    assert list(targets.candidates_table(c, min_distance=10)["walks_well"]) == [True, True, False]


def test_ties_go_to_the_steadier_body():
    a, b = _legged([(3, 1), (3, 5)]), _legged([(2, 1), (2, 5)])
    picks = dict(targets.pick([_cand(a, 20, 30, 40), _cand(b, 29, 30, 31), _cand(TRIPOD, 25, 25, 25),
                               _cand(MULTIPED, 25, 25, 25)]))
    assert np.array_equal(picks["biped"].morphology, b)


def test_write_targets_round_trips_the_bodies_and_records_where_they_came_from(tmp_path):
    picks = targets.pick([_cand(BIPED, 30, 31, 29), _cand(TRIPOD, 25, 25, 26), _cand(MULTIPED, 40, 10, 41)])
    targets.write_targets(picks, tmp_path, fractions=(0.9, 0.85, 0.8))
    for cls, c in picks:
        assert np.array_equal(morphology.load(tmp_path / f"{cls}.vxa"), c.morphology)
        info = json.loads((tmp_path / f"{cls}.json").read_text())
        assert info["run"] == "r" and info["class"] == cls and info["feet"] == c.feet
        assert info["robust_distance"] == c.robust_distance and info["dt_frac"] == [0.9, 0.85, 0.8]
        assert info["voxels"] == morphology.num_voxels(c.morphology) and "lowest layer" in info["rule"]


def test_pick_targets_errors_are_one_line(tmp_path, capsys):
    from softregen import cli

    assert cli.main(["pick-targets", str(tmp_path / "nowhere"), "--out", str(tmp_path / "t")]) == 2
    assert "not an evolution run folder" in capsys.readouterr().err
    assert cli.main(["pick-targets", str(tmp_path), "--per-run", "0", "--out", str(tmp_path / "t")]) == 2
    assert "--per-run" in capsys.readouterr().err
    assert cli.main(["pick-targets", str(tmp_path), "--final", "-2", "--out", str(tmp_path / "t")]) == 2
    assert "--final: must be >= 0" in capsys.readouterr().err


def _run_folder(path):
    """A folder that reads as a 3D evolution run (its config) for pick-targets' checks."""
    from softregen import evolve, provenance

    provenance.atomic_write_json(path / "config.json", {"config": evolve.EvolutionConfig.paper_3d().to_dict(),
                                                        "seed": 0})
    return path


def test_pick_targets_writes_the_classes_found_and_fails_for_the_rest(tmp_path, capsys, monkeypatch):
    from softregen import cli

    run, out = _run_folder(tmp_path / "run"), tmp_path / "t"
    out.mkdir()
    for suffix in (".json", ".vxa", "_genome.npz"):  # a biped an older rule picked
        (out / f"biped{suffix}").write_text("old")
    cands = [_cand(TRIPOD, 25, 25, 26), _cand(MULTIPED, 40, 10, 41)]
    monkeypatch.setattr(targets, "candidates_from_runs", lambda *a, **k: cands)
    # a partial pick (status 1, not a refusal): the classes found are written, and named
    assert cli.main(["pick-targets", str(run), "--out", str(out), "--candidates", str(out / "c.csv")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("softregen pick-targets: error: no biped:") and "[3, 6] feet" in err and "\n" not in err
    assert err.endswith("(written: tripod, multiped)")
    assert sorted(f.name for f in out.iterdir()) == ["c.csv", "multiped.json", "multiped.vxa", "tripod.json",
                                                     "tripod.vxa"]
    assert json.loads((out / "tripod.json").read_text())["feet"] == 3


def test_kept_targets_stay_and_their_feet_are_taken():
    better_tripod = _legged([(1, 1), (1, 4), (5, 2)])
    c = [_cand(BIPED, 30, 30, 30), _cand(better_tripod, 50, 50, 50), _cand(MULTIPED, 28, 27, 29)]
    assert dict(targets.pick(c))["tripod"].robust_distance == 50
    picks = targets.pick(c, kept={"tripod": 3, "multiped": 6})  # a better tripod comes too late
    assert [(cls, p.feet) for cls, p in picks] == [("biped", 2)]
    # a kept biped's two feet are taken: a faster two-footed body cannot fill the tripod's place
    picks = dict(targets.pick([_cand(_legged([(2, 1), (2, 5)]), 60, 60, 60), _cand(MULTIPED, 28, 27, 29)],
                              kept={"biped": 2}, partial=True))
    assert list(picks) == ["multiped"] and picks["multiped"].feet == 6
    with pytest.raises(ValueError, match="three different numbers of feet"):
        targets.pick([_cand(BIPED, 30, 30, 30)], kept={"tripod": 3})
    with pytest.raises(ValueError, match="not one of"):
        targets.pick(c, kept={"quadruped": 4})


def test_pick_targets_keep_leaves_existing_targets_and_fills_the_rest(tmp_path, capsys, monkeypatch):
    from softregen import cli

    run, out = _run_folder(tmp_path / "run"), tmp_path / "t"
    monkeypatch.setattr(targets, "candidates_from_runs", lambda *a, **k: [_cand(TRIPOD, 25, 25, 26),
                                                                          _cand(MULTIPED, 40, 10, 41)])
    assert cli.main(["pick-targets", str(run), "--out", str(out)]) == 1  # no biped yet
    kept = {f: (out / f).read_bytes() for f in ("tripod.json", "tripod.vxa", "multiped.json", "multiped.vxa")}
    better_tripod = _legged([(1, 1), (1, 4), (5, 2)])
    monkeypatch.setattr(targets, "candidates_from_runs", lambda *a, **k: [
        _cand(BIPED, 30, 30, 30, gen=4), _cand(better_tripod, 50, 50, 50), _cand(MULTIPED, 40, 10, 41)])
    capsys.readouterr()
    assert cli.main(["pick-targets", str(run), "--out", str(out), "--keep"]) == 0
    printed = capsys.readouterr().out
    assert "tripod.vxa: kept (3 feet)" in printed and "biped.vxa: r generation 4, 2 feet" in printed
    assert all((out / f).read_bytes() == b for f, b in kept.items())  # the tripod is not replaced
    record = json.loads((out / "biped.json").read_text())
    assert record["feet"] == 2 and (record["per_run"], record["final"]) == (10, 0)  # how wide the search was
    (out / "biped.json").write_text("{}")  # a damaged record is an error that names it
    assert cli.main(["pick-targets", str(run), "--out", str(out), "--keep"]) == 2
    assert "biped.json: not a target record" in capsys.readouterr().err


@pytest.mark.slow
def test_candidates_are_a_runs_distinct_best_bodies_with_their_distances(tmp_path):
    pytest.importorskip("taichi")
    from softregen import evolve, growth

    cfg = evolve.EvolutionConfig.paper(3, "ff", population=8, generations=4, fitness="stand-in", empty_fitness=-20.0)
    out = evolve.run(cfg, 1, tmp_path / "run", progress=False)
    found = targets.run_candidates(out, per_run=3)
    run = evolve.load_run(out)
    gcfg = cfg.growth_config()
    assert 1 <= len(found) <= 3 and len({c.morphology.tobytes() for c in found}) == len(found)
    for c in found:
        g = c.generation
        assert c.run == "run" and np.array_equal(run.best["morphology"][g], c.morphology)
        assert c.fitness == run.best["fitness"][g] and c.distances == ()
        assert not any(np.array_equal(run.best["morphology"][h], c.morphology) for h in range(g))  # first generation
    assert [c.fitness for c in found] == sorted((c.fitness for c in found), reverse=True)
    with_final = targets.run_candidates(out, per_run=3, final=4)  # the last generation's fittest, once each
    assert [c.morphology.tobytes() for c in with_final[:len(found)]] == [c.morphology.tobytes() for c in found]
    extra = with_final[len(found):]
    with np.load(out / "final_population.npz") as z:
        pop, fit = z["morphology"], z["fitness"]
    new_bodies = {m.tobytes() for m in pop if m.any()} - {c.morphology.tobytes() for c in found}
    assert len(extra) == min(4, len(new_bodies)) and all(c.generation == cfg.generations - 1 for c in extra)
    assert len({c.morphology.tobytes() for c in with_final}) == len(with_final)
    assert [c.fitness for c in extra] == sorted((c.fitness for c in extra), reverse=True)
    assert all(c.fitness == max(fit[i] for i in range(len(pop)) if np.array_equal(pop[i], c.morphology))
               for c in extra)
    for c in with_final:  # each candidate's genome grows its body again
        assert c.growth == gcfg
        assert np.array_equal(growth.grow_one(c.genome, gcfg, history=False).morphology[0], c.morphology)
    scored = dataclasses.replace(with_final[-1], distances=(20.0, 21.0, 22.0))
    paths = targets.write_targets([("biped", scored)], tmp_path / "t", fractions=(0.9, 0.8, 0.7))
    genome, g2, info = evolve.load_genome(tmp_path / "t" / "biped_genome.npz")
    assert g2 == gcfg and np.array_equal(genome, with_final[-1].genome.astype(np.float32))
    assert info["run"] == "run" and info["generation"] == with_final[-1].generation
    assert json.loads((tmp_path / "t" / "biped.json").read_text())["genome"] == "biped_genome.npz"
    assert tmp_path / "t" / "biped_genome.npz" in paths
    with pytest.raises(ValueError, match="final must be >= 0"):
        targets.run_candidates(out, final=-1)
    cands = targets.candidates_from_runs([out], per_run=3, fractions=(0.9, 0.8), sim_time=0.02, settle_time=0.01)
    assert [len(c.distances) for c in cands] == [2] * len(found)
    assert all(np.isfinite(c.distances).all() for c in cands)


@pytest.mark.slow
def test_an_unfinished_runs_last_generation_is_its_checkpointed_elites(tmp_path, capsys):
    pytest.importorskip("taichi")
    from softregen import cli, evolve, growth

    cfg = evolve.EvolutionConfig.paper(3, "ff", population=8, generations=5, fitness="stand-in", empty_fitness=-20.0)
    out = evolve.run(cfg, 2, tmp_path / "run", progress=False, stop_after=3)
    assert not (out / "final_population.npz").exists() and (out / "checkpoint.npz").exists()
    run = evolve.load_run(out)
    bodies, fitness, genomes, gen, finished = targets.last_generation(run)
    assert gen == 2 and not finished  # generations 0-2 are done; the checkpoint is set for generation 3
    n_elite = cfg.ga_params().elitism
    assert len(bodies) == len(fitness) == len(genomes) == n_elite >= 1
    assert np.isfinite(fitness).all() and fitness.max() == run.best["fitness"][2]  # the fittest of generation 2
    for m, g in zip(bodies, genomes):  # each elite's genome grows its body again
        assert np.array_equal(growth.grow_one(g, cfg.growth_config(), history=False).morphology[0], m)
    extra = targets.run_candidates(out, per_run=1, final=8)[1:]
    assert extra and all(c.generation == 2 for c in extra)
    evolve.run(cfg, 2, out, progress=False)  # finished: the whole final population again
    assert targets.last_generation(evolve.load_run(out))[3:] == (4, True)
    (out / "final_population.npz").unlink()
    (out / "checkpoint.npz").unlink(missing_ok=True)
    with pytest.raises(ValueError, match="neither final_population.npz nor checkpoint.npz"):
        targets.last_generation(evolve.load_run(out))
    assert cli.main(["pick-targets", str(out), "--final", "2", "--out", str(tmp_path / "t")]) == 2
    assert "neither final_population.npz nor checkpoint.npz" in capsys.readouterr().err
