"""softregen.paper: the notebooks' cached-result readers fail with the command that rebuilds."""

from __future__ import annotations

import json

import pytest

from conftest import set_generation_walls
from softregen import paper


def test_read_regen_names_the_rebuild_command(tmp_path):
    run = tmp_path / "legged-038"
    run.mkdir()
    with pytest.raises(paper.CacheError, match=r"make -f data.mk data/regen/legged-038/eval.json"):
        paper.read_regen({"legged-038": run}, "eval.json")
    (run / "eval.json").write_text("{not json")
    with pytest.raises(paper.CacheError, match="legged-038/eval.json"):
        paper.read_regen({"legged-038": run}, "eval.json")
    (run / "eval.json").write_text(json.dumps({"trials": 8}))
    assert paper.read_regen({"legged-038": run}, "eval.json") == {"legged-038": {"trials": 8}}
    with pytest.raises(paper.CacheError, match="model.pt"):
        paper.read_regen({"legged-038": run}, "model.pt")


def test_regen_runs_lists_the_cached_bodies(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    runs = paper.regen_runs("cached")
    assert set(runs) == {"legged-038", "legged-025", "walker-047"}
    assert all(p.parent == tmp_path / "regen" for p in runs.values())


# --- the paper's values ------------------------------------------------------------------------

import numpy as np
import pandas as pd

from softregen import paper_values, regen_evolve, train
from softregen.paper_values import CUTS, TARGETS


def test_paper_tables_have_every_cell_with_a_citation():
    for target in TARGETS:
        for q in ("similarity", "original distance", "damaged", "regrown"):
            assert paper_values.get("table1", target, q).where.startswith("Table 1")
        for cut in CUTS:
            assert 0 < paper_values.value("table3", target, cut) <= 1
            for which in ("damaged", "regrown"):
                assert paper_values.get("table2", target, f"{cut} {which}").where.startswith("Table 2")
    t = paper_values.table()
    assert t["where"].str.contains(r"paper\.tex l\. \d+").all()
    assert len(t) == len(t[["topic", "target", "quantity"]].drop_duplicates())


def test_paper_table1_is_self_consistent():
    """The printed percentages follow from the printed distances and cell counts (the paper
    truncates them, so within one percentage point)."""
    for target in TARGETS:
        v = lambda q: paper_values.value("table1", target, q)  # noqa: E731
        assert abs(v("matched cells") / 729 - v("similarity")) < 0.01
        for which in ("damaged", "regrown"):
            assert 0 <= v(f"{which} distance") / v("original distance") - v(which) < 0.01


def test_paper_values_lookup_errors_and_defaults():
    with pytest.raises(KeyError, match="no 'left' for Quadruped"):
        paper_values.get("table3", "Quadruped", "left")
    assert paper_values.value("table3", None, "left") is None
    assert paper_values.value("table3", "Biped", "sphere", default=float("nan")) != 0


# --- the regeneration targets ---------------------------------------------------------------

def test_reference_bodies_stand_in_without_a_targets_file(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    for kind in paper.RUN_KINDS:
        got = paper.regen_targets(kind)
        assert [(t.name, t.paper) for t in got] == list(zip(paper.REFERENCE_TARGETS, paper.PAPER_TARGETS))


def _write_targets(root, records):
    """Target records as softregen.targets.write_targets writes them: morphologies/<slot>.json."""
    (root / "morphologies").mkdir(parents=True, exist_ok=True)
    for slot, record in records.items():
        text = record if isinstance(record, str) else json.dumps(record)
        (root / "morphologies" / f"{slot}.json").write_text(text)


def test_evolved_targets_take_over_once_their_runs_are_cached(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    _write_targets(tmp_path, {"multiped": {"name": "multiped", "feet": 5},
                              "biped": {"name": "biped", "generation": 7, "class": "biped"}})
    # Recorded but not run yet: the reference bodies still stand in.
    assert paper.regen_targets("regen")[0] == paper.Target("walker-047", "Biped")
    (tmp_path / "regen" / "biped").mkdir(parents=True)
    (tmp_path / "regen" / "legged-025").mkdir()
    # A run under way (its folder, no eval.json yet) does not take over either.
    assert paper.regen_targets("regen")[0] == paper.Target("walker-047", "Biped")
    (tmp_path / "regen" / "biped" / "eval.json").write_text("{}")
    got = paper.regen_targets("regen")
    assert [(t.name, t.paper) for t in got] == [("biped", "Biped"), ("legged-025", None)]
    assert got[0].info["generation"] == 7
    (tmp_path / "regen" / "multiped").mkdir()
    (tmp_path / "regen" / "multiped" / "eval.json").write_text("{}")
    assert [t.name for t in paper.regen_targets("regen")] == ["biped", "multiped", "legged-025"]  # paper order
    assert list(paper.regen_runs("cached")) == ["biped", "multiped", "legged-025"]
    # The other kind of run switches over on its own.
    assert paper.regen_targets("regen_evolved")[0].name == "walker-047"


def test_a_target_record_may_name_its_run_folder(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    _write_targets(tmp_path, {"tripod": {"name": "3d_ff_s1_g212", "class": "multiped"}})
    (tmp_path / "regen_evolved" / "3d_ff_s1_g212_lstm").mkdir(parents=True)  # under way
    (tmp_path / "regen_evolved" / "3d_ff_s1_g212_ff").mkdir()
    assert paper.regen_targets("regen_evolved")[0].name == "walker-047"
    (tmp_path / "regen_evolved" / "3d_ff_s1_g212_ff" / "locomotion.json").write_text("{}")
    assert paper.regen_targets("regen_evolved") == (paper.Target("3d_ff_s1_g212", "Tripod"),)


@pytest.mark.parametrize("records", [{"biped": "{not json"}, {"biped": "[1, 2]"},
                                     {"biped": {"name": "same"}, "tripod": {"name": "same"}}])
def test_a_bad_target_record_is_one_clear_error(monkeypatch, tmp_path, records):
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    _write_targets(tmp_path, records)
    with pytest.raises(paper.CacheError, match="morphologies") as e:
        paper.regen_targets()
    assert "\n" not in str(e.value)


# --- loaders on synthetic run folders --------------------------------------------------------

def test_regen_run_reads_each_file_when_used_and_names_the_missing_one(tmp_path):
    run = paper.RegenRun("body", tmp_path / "body")
    (tmp_path / "body").mkdir()
    with pytest.raises(paper.CacheError) as e:
        run.eval
    msg = str(e.value)
    assert "body/eval.json" in msg and "make -f data.mk data/regen/body/eval.json" in msg and "\n" not in msg
    target = train.tiny_body()
    from softregen import morphology

    (tmp_path / "body" / "config.json").write_text(json.dumps(
        {"target_layers": morphology.to_layers(target), "target_shape_zyx": list(target.shape)}))
    (tmp_path / "body" / "loss.csv").write_text("step,loss\n0,1.5\n1,0.5\n")
    assert np.array_equal(run.target, target)
    assert run.loss["loss"].tolist() == [1.5, 0.5]
    with pytest.raises(paper.CacheError, match="model.pt"):
        run.model


def test_regen_run_loads_a_tiny_training_run(tmp_path):
    folder = train.tiny_run(tmp_path / "tiny", steps=3)
    run = paper.RegenRun("tiny", folder)
    model, payload = run.model
    assert np.array_equal(run.target, payload["target"])
    assert run.summary["steps"] == len(run.loss) == 3
    assert set(run.eval["damage"]) == set(CUTS)
    assert run.body("left", "damaged").shape == run.target.shape


def test_evolved_regen_run_round_trip(tmp_path):
    body = train.tiny_body()
    big = np.zeros((7, 7, 7), np.uint8)
    big[1:6, 1:6, 1:6] = body
    cfg = regen_evolve.RegenEvolutionConfig.tiny("ff")
    out = regen_evolve.run(cfg, regen_evolve.start_from_body(big, "left"), 0, tmp_path / "toy", progress=False)
    run = paper.EvolvedRegenRun("toy", out)
    assert np.array_equal(run.target, big)
    assert not run.damaged[:, :, :3].any()
    assert run.grid_cells == 729 and run.similarity == run.matches / 729
    assert run.matches == int(regen_evolve.matches(run.regrown[None], regen_evolve.start_from_body(big, "left"))[0])
    assert run.config == cfg
    assert len(run.generations) == cfg.generations
    with pytest.raises(paper.CacheError, match=r"toy/locomotion.json.*make -f data.mk data/regen_evolved/toy"):
        run.locomotion
    (out / "result.npz").unlink()
    with pytest.raises(paper.CacheError, match="result.npz"):
        paper.EvolvedRegenRun("toy", out).regrown


def test_evolution_run_names_the_missing_file(tmp_path):
    (tmp_path / "3d_ff_p4_g2_s0").mkdir()
    with pytest.raises(paper.CacheError, match=r"config.json.*best_trajectory.npz"):
        paper.load_evolution_run(tmp_path / "3d_ff_p4_g2_s0")


def test_fitness_by_network_averages_runs_of_each_network():
    class Run:
        def __init__(self, net, values):
            self.config = type("C", (), {"network": net})()
            self.generations = pd.DataFrame({"best_so_far": values})

    runs = [Run("ff", [1.0, 2.0, 3.0]), Run("ff", [3.0, 4.0, 5.0]), Run("lstm", [7.0, 7.0])]
    curves = paper.fitness_by_network(runs, {"ff": "feed forward", "lstm": "LSTM", "cnn": "none"})
    assert set(curves) == {"ff", "lstm"}
    assert curves["ff"]["mean"].tolist() == [2.0, 3.0, 4.0]
    assert (curves["ff"]["low"] <= curves["ff"]["mean"]).all() and (curves["ff"]["high"] >= curves["ff"]["mean"]).all()
    assert curves["lstm"]["low"].tolist() == [7.0, 7.0] == curves["lstm"]["high"].tolist()


def test_saved_tables_leave_a_missing_value_empty(monkeypatch, tmp_path):
    monkeypatch.setenv("SOFTREGEN_FIGURES", str(tmp_path))
    table = pd.DataFrame({"network": ["ff", "ff minus lstm"], "runs": [3.0, np.nan], "reading": [None, "not resolved"]})
    paper.save_table(table, "t")
    md = (tmp_path / "t.md").read_text()
    assert "nan" not in md.lower() and "None" not in md and "not resolved" in md
    back = pd.read_csv(tmp_path / "t.csv")
    assert back["runs"].isna().tolist() == [False, True] and back["reading"].isna().tolist() == [True, False]


def test_panel_grid_wraps_panels_into_rows_and_hides_the_spare_cells():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = paper.panel_grid(5, 4, (2.0, 1.5))
    assert axes.shape == (2, 4)
    assert [ax.get_visible() for ax in axes.flat] == [True] * 5 + [False] * 3
    assert tuple(fig.get_size_inches()) == (8.0, 3.0)
    fig2, axes = paper.panel_grid(2, 4, (2.0, 1.5))
    assert axes.shape == (1, 2)
    plt.close(fig)
    plt.close(fig2)
    with pytest.raises(ValueError, match="n >= 1"):
        paper.panel_grid(0, 4, (2.0, 1.5))


# --- the cached runs ------------------------------------------------------------------------

DATA = paper.Path(__file__).resolve().parents[1] / "data"
needs_data = pytest.mark.skipif(not (DATA / "regen").is_dir(), reason="no cached data/")


@needs_data
def test_cached_runs_of_both_kinds_share_their_targets(monkeypatch):
    monkeypatch.setenv("SOFTREGEN_DATA", str(DATA))
    regen, evolved = paper.load_regen("cached"), paper.load_evolved_regen("cached")
    for name in set(regen) & set(evolved):
        assert np.array_equal(regen[name].target, evolved[name].target)
        # The same body at the same settings travels the same distance in both records.
        assert regen[name].locomotion["original"] == pytest.approx(evolved[name].locomotion["original"])
        assert regen[name].paper == evolved[name].paper
    assert [r.paper for r in regen.values() if r.paper] == [p for p in paper.PAPER_TARGETS
                                                            if p in {r.paper for r in regen.values()}]


@needs_data
def test_cached_evolution_run_and_its_trajectory(monkeypatch):
    monkeypatch.setenv("SOFTREGEN_DATA", str(DATA))
    runs = [r for r in paper.load_campaign("fig4b", "cached") if r.finished]
    assert runs
    r = next(r for r in runs if r.has_trajectory and r.best_body.any())
    traj = r.trajectory()
    assert np.array_equal(traj.morphology, r.best_body)
    assert traj.distance == pytest.approx(float(r.best["distance"][r.best_generation]))
    assert traj.pos.shape[1] == len(traj.material) == int((r.best_body > 0).sum())


def test_simulated_trajectories_travel_the_distances_of_the_metrics():
    from softregen import metrics
    from softregen.sim import SimConfig

    if not metrics.sim_available():
        pytest.skip("no simulator")
    body = train.tiny_body()
    empty = np.zeros_like(body)
    short = dict(sim_time=0.02, settle_time=0.01)
    trs = paper.simulate_trajectories([body, empty, body[:, :, ::-1]], record_every=100, **short)
    want = metrics.distances([body, empty, body[:, :, ::-1]], SimConfig.paper_3d(settle_early=False, **short))
    assert [t.distance for t in trs] == pytest.approx(want)
    assert trs[1].empty and trs[1].distance == 0.0
    assert trs[0].pos.shape[1:] == (int((body > 0).sum()), 3) and len(trs[0].t) == len(trs[0].pos)
    assert np.array_equal(trs[0].material, body[body > 0])
    assert trs[0].frames(3)[0] == np.searchsorted(trs[0].t, 0.01) and trs[0].frames(3)[-1] == len(trs[0].t) - 1


def _biped_regen_task(monkeypatch, tmp_path):
    """A data folder whose biped target is recorded, and the left-cut regrowth task of a toy
    body in a 7x7x7 grid, for regen-evolve runs under ``tmp_path/regen_evolved/biped_*``."""
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    _write_targets(tmp_path, {"biped": {"name": "biped"}})
    big = np.zeros((7, 7, 7), np.uint8)
    big[1:6, 1:6, 1:6] = train.tiny_body()
    return regen_evolve.start_from_body(big, "left")


def test_of_a_targets_runs_with_two_networks_the_better_one_is_shown(monkeypatch, tmp_path):
    task = _biped_regen_task(monkeypatch, tmp_path)
    matches = {}
    for net in ("ff", "lstm"):
        out = regen_evolve.run(regen_evolve.RegenEvolutionConfig.tiny(net), task, 0,
                               tmp_path / "regen_evolved" / f"biped_{net}", progress=False)
        (out / "locomotion.json").write_text("{}")  # what --locomotion writes last
        matches[net] = paper.EvolvedRegenRun(net, out).matches
    got = paper.load_evolved_regen("cached")
    best = max(matches, key=lambda n: (matches[n], n == "ff"))
    assert list(got) == [f"biped_{best}"] and got[f"biped_{best}"].paper == "Biped"


def test_a_targets_locomotion_network_is_its_evolution_runs(monkeypatch, tmp_path):
    from softregen import evolve

    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    _write_targets(tmp_path, {"biped": {"name": "biped", "run": "walk_lstm"},
                              "tripod": {"name": "tripod", "run": "gone"}, "multiped": {"name": "multiped"}})
    cfg = evolve.EvolutionConfig.paper(2, "lstm", population=4, generations=1, fitness="stand-in")
    evolve.run(cfg, 0, tmp_path / "evolution" / "walk_lstm", progress=False)
    got = {t.name: t.locomotion_network for t in paper.evolved_targets()}
    assert got == {"biped": "lstm", "tripod": None, "multiped": None}
    assert paper.Target("walker-047", "Biped").locomotion_network is None


def test_every_network_lists_unfinished_runs_with_their_checkpointed_generations(monkeypatch, tmp_path):
    task = _biped_regen_task(monkeypatch, tmp_path)
    root = tmp_path / "regen_evolved"
    cfg = regen_evolve.RegenEvolutionConfig.tiny  # 5 generations, a checkpoint every 2
    done = regen_evolve.run(cfg("ff"), task, 0, root / "biped_ff", progress=False)
    (done / "locomotion.json").write_text("{}")
    regen_evolve.run(cfg("lstm"), task, 0, root / "biped_lstm", progress=False, stop_after=3)
    (root / "biped_old").mkdir()  # no config.json: not a run
    got = paper.load_evolved_regen("cached", every_network=True)
    assert sorted(got) == ["biped_ff", "biped_lstm"]
    ff, lstm = got["biped_ff"], got["biped_lstm"]
    assert ff.finished and not lstm.finished
    assert (ff.config.network, lstm.config.network) == ("ff", "lstm")
    assert list(ff.history["generation"]) == list(range(5))
    assert list(lstm.history["generation"]) == [0, 1]  # what its checkpoint holds, not the 3 that ran
    assert ff.history["best"].max() == ff.matches
    # Table 1 shows only the finished run
    assert list(paper.load_evolved_regen("cached")) == ["biped_ff"]
    # without a checkpoint, an unfinished run has no history yet
    assert regen_evolve.checkpointed_rows(tmp_path / "nowhere").empty


def test_pipeline_status_says_how_far_each_run_got(monkeypatch, tmp_path):
    import numpy as np

    from softregen import evolve, morphology, regen_evolve, train

    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    cfg = evolve.EvolutionConfig.paper(2, "ff", population=6, generations=3, fitness="stand-in")
    evolve.run(cfg, 0, tmp_path / "evolution" / "robust_toy", progress=False, stop_after=1)
    evolve.run(cfg, 1, tmp_path / "evolution" / "robust_done", progress=False)
    body = np.zeros((7, 7, 7), np.uint8)
    body[0, 2:5, 2:5] = 1
    rcfg = regen_evolve.RegenEvolutionConfig.tiny("ff")  # checkpoints every 2 generations
    regen_evolve.run(rcfg, regen_evolve.start_from_body(body), 0, tmp_path / "regen_evolved" / "biped_ff",
                     progress=False, stop_after=3)
    train.tiny_run(tmp_path / "regen" / "tripod", steps=10)
    (tmp_path / "morphologies").mkdir()
    morphology.write_vxa(body, tmp_path / "morphologies" / "biped.vxa")
    (tmp_path / "morphologies" / "biped.json").write_text(json.dumps({"name": "biped"}))
    t = paper.pipeline_status().set_index("run")
    assert (t.loc["robust_toy", "state"], t.loc["robust_toy", "done"], t.loc["robust_toy", "of"]) == ("unfinished", 1, 3)
    assert t.loc["robust_toy", "hours_left"] >= 0 and t.loc["robust_toy", "s_per_unit"] > 0
    assert (t.loc["robust_done", "state"], t.loc["robust_done", "done"]) == ("complete", 3)
    assert (t.loc["morphologies", "state"], t.loc["morphologies", "done"]) == ("partial", 1)
    # only checkpointed generations count: 3 ran, the checkpoint holds 2
    assert (t.loc["biped_ff", "state"], t.loc["biped_ff", "done"], t.loc["biped_ff", "of"]) == (
        "unfinished", 2, rcfg.generations)
    # its rate is the checkpoint's compute over the generations it holds
    assert t.loc["biped_ff", "s_per_unit"] == pytest.approx(
        regen_evolve.checkpointed_seconds(tmp_path / "regen_evolved" / "biped_ff") / 2, rel=5e-3)
    # the compute spent so far: the checkpoint's, the generations' wall time, the training's
    assert t.loc["biped_ff", "hours_spent"] == pytest.approx(
        round(regen_evolve.checkpointed_seconds(tmp_path / "regen_evolved" / "biped_ff") / 3600, 4))
    runs = {n: pd.read_csv(tmp_path / "evolution" / n / "generations.csv") for n in ("robust_toy", "robust_done")}
    for n, g in runs.items():
        assert t.loc[n, "hours_spent"] == pytest.approx(round(g["wall_s"].sum() / 3600, 4)) and g["wall_s"].sum() > 0
    assert (t.loc["tripod", "state"], t.loc["tripod", "done"]) == ("complete", 10)
    # a picked target's runs not started yet are listed; with no LSTM run so far, its hours left are unknown
    assert (t.loc["biped_lstm", "state"], t.loc["biped_lstm", "done"]) == ("not started", 0)
    assert t.loc["biped_lstm", "of"] == regen_evolve.RegenEvolutionConfig.paper().generations
    assert np.isnan(t.loc["biped_lstm", "hours_left"])  # no LSTM run has a rate yet
    assert t.loc["biped", "state"] == "not started" and t.loc["biped", "step"] == "4 train-regen"
    assert "tripod_ff" not in t.index  # the tripod is not a picked target here


def test_pipeline_status_gives_a_campaign_run_the_campaigns_estimate(monkeypatch, tmp_path):
    import dataclasses

    from softregen import campaign

    # a toy stand-in for Fig. 4b's campaign, its run folders named robust_* like the real ones
    camp = dataclasses.replace(campaign.Campaign.tiny(runs_per_network=1), name="fig4b", prefix="robust_toy")
    monkeypatch.setitem(campaign.CAMPAIGNS, "fig4b", lambda: camp)
    monkeypatch.setattr(campaign, "PACE_WINDOW", 1)
    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    root = tmp_path / "evolution"
    done, going = camp.runs()  # ff s0 complete, lstm s0 at 2 of 3 generations
    campaign.run_one(done, root)
    campaign.run_one(going, root, stop_after=2)
    for run, walls in [(done, [3000.0, 1000.0, 1000.0]), (going, [3000.0, 7000.0])]:
        set_generation_walls(run.path(root), walls)
    t = paper.pipeline_status().set_index("run")
    # the campaign's cost profile says 7000 s are left; the median generation would say 5000 s
    expected = campaign.status(camp, root).set_index("run").loc[going.name, "hours_left"]
    assert t.loc[going.name, "hours_left"] == expected == pytest.approx(7000 / 3600, abs=0.006)
    assert t.loc[going.name, "s_per_unit"] == 5000 and t.loc[done.name, "state"] == "complete"


def test_regen_pairs_match_runs_of_the_same_body(tmp_path):
    regen = {n: paper.RegenRun(n, tmp_path / n, p) for n, p in
             (("biped", "Biped"), ("tripod", "Tripod"), ("walker-047", None))}
    evolved = {n: paper.EvolvedRegenRun(n, tmp_path / n, p) for n, p in
               (("biped_lstm", "Biped"), ("walker-047", None), ("legged-025", "Tripod"))}
    assert paper.target_of("biped_ff") == paper.target_of("biped_lstm") == "biped"
    assert paper.target_of("legged-025") == "legged-025" and paper.target_of("_ff") == "_ff"
    # A stand-in for the Tripod (legged-025) is not paired with the evolved tripod's training.
    got = [(n, d.name) for n, _, d in paper.regen_pairs(regen, evolved)]
    assert got == [("biped_lstm", "biped"), ("walker-047", "walker-047")]
    toy = paper.regen_pairs({"tiny": regen["biped"]}, {"toy": evolved["biped_lstm"]}, by_paper=True)
    assert [(n, d.name) for n, _, d in toy] == [("toy", "biped")]
