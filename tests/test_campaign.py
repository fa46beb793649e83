"""Campaigns (softregen.campaign): the runs of Figs. 3b and 4b, finished runs read from their own
records, resumed runs equal to uninterrupted ones, one writer per run, whole runs on Ray."""

import multiprocessing as mp
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import set_generation_walls
from softregen import campaign, cli, evolve

TIMING = list(evolve.TIMING_COLUMNS)


def table(path: Path) -> pd.DataFrame:
    return pd.read_csv(path / "generations.csv").drop(columns=TIMING)


def test_paper_campaigns_match_the_paper_design_and_the_runs_made_before():
    f3, f4 = campaign.campaign("fig3b"), campaign.campaign("fig4b")
    assert (f3.dim, f3.population, f3.generations, f3.runs_per_network) == (2, 300, 500, 10)
    assert (f4.dim, f4.population, f4.generations, f4.runs_per_network) == (3, 100, 300, 24)
    assert f3.config("ff") == evolve.EvolutionConfig.paper_2d("ff")
    c = f4.config("lstm")  # the robust fitness of the paper-scale runs made for issue 13
    assert (c.fitness_ensemble, c.fitness_rescore, c.sim_precision) == (3, 0.2, "f64")
    assert [r.name for r in f4.runs(2)] == ["robust_3d_ff_p100_g300_s0", "robust_3d_lstm_p100_g300_s0",
                                             "robust_3d_ff_p100_g300_s1", "robust_3d_lstm_p100_g300_s1"]
    with pytest.raises(ValueError, match="unknown campaign"):
        campaign.campaign("fig9")


def test_pending_puts_unfinished_runs_first_and_ignores_file_times(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=2)
    runs = camp.runs()
    assert [r.name for r in campaign.pending(camp, tmp_path)] == [r.name for r in runs]
    campaign.run_one(runs[0], tmp_path)  # ff s0 complete
    campaign.run_one(runs[3], tmp_path, stop_after=1)  # lstm s1 stopped after one generation
    state = campaign.run_state(runs[3], tmp_path)
    assert (state.generations_done, state.complete, state.started) == (1, False, True)
    assert [r.name for r in campaign.pending(camp, tmp_path)] == [runs[3].name, runs[1].name, runs[2].name]
    # a fresh clone: every file gets a new time; what is done still reads as done
    for p in tmp_path.rglob("*"):
        os.utime(p, (time.time() + 100, time.time() + 100))
    assert campaign.run_state(runs[0], tmp_path).complete
    assert (tmp_path / runs[0].name / "best_trajectory.npz").exists()
    assert (tmp_path / runs[0].name / "best.vxa").exists()


def test_a_resumed_run_equals_an_uninterrupted_one(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=1)
    run = camp.runs()[1]
    campaign.run_one(run, tmp_path / "a", stop_after=1)
    campaign.run_one(run, tmp_path / "a", stop_after=1)
    assert not campaign.run_state(run, tmp_path / "a").complete
    campaign.run_one(run, tmp_path / "a")
    campaign.run_one(run, tmp_path / "b")
    pd.testing.assert_frame_equal(table(tmp_path / "a" / run.name), table(tmp_path / "b" / run.name))
    assert campaign.run_state(run, tmp_path / "a").complete


def _hold_lock(path, ready, release):
    with evolve.run_lock(path):
        ready.set()
        release.wait(30)


def test_a_run_being_written_by_another_process_is_refused(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=1)
    run = camp.runs()[0]
    ctx = mp.get_context("spawn")
    ready, release = ctx.Event(), ctx.Event()
    holder = ctx.Process(target=_hold_lock, args=(run.path(tmp_path), ready, release))
    holder.start()
    try:
        assert ready.wait(60)
        with pytest.raises(evolve.RunBusy, match="another process"):
            campaign.run_one(run, tmp_path)
        with pytest.raises(evolve.RunBusy):
            evolve.run(run.config(), run.seed, run.path(tmp_path), progress=False)
        assert not (run.path(tmp_path) / "config.json").exists()  # nothing written
        skipped, other = campaign.run_local(camp, tmp_path, jobs=2)  # the held run skipped, the other made
        assert skipped is None and other.complete
        assert campaign.run_or_skip(run, tmp_path) is None  # a campaign started twice shares the runs out
    finally:
        release.set()
        holder.join(30)
    assert campaign.run_one(run, tmp_path).complete  # the lock dies with its holder
    with evolve.run_lock(run.path(tmp_path)), evolve.run_lock(run.path(tmp_path)):  # re-entrant in one process
        pass


def test_run_local_runs_every_pending_run_on_two_cores_and_status_counts_them(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=2)
    states = campaign.run_local(camp, tmp_path, jobs=2)
    assert len(states) == 4 and all(s.complete for s in states)
    assert campaign.pending(camp, tmp_path) == []
    assert campaign.run_local(camp, tmp_path, jobs=2) == []
    for r in camp.runs():  # the same numbers as a run in this process
        campaign.run_one(r, tmp_path / "here")
        pd.testing.assert_frame_equal(table(r.path(tmp_path)), table(r.path(tmp_path / "here")))
    st = campaign.status(camp, tmp_path, runs_per_network=3)
    assert list(st["state"]) == ["complete"] * 4 + ["not started"] * 2
    assert (st["hours_left"].iloc[:4] == 0).all() and (st["hours_left"].iloc[4:] >= 0).all()
    assert campaign.summary(st).startswith("campaign tiny: runs complete ff 2 of 3, lstm 2 of 3")
    with pytest.raises(ValueError, match="jobs must be >= 1"):
        campaign.run_local(camp, tmp_path, jobs=0)


def test_status_estimates_from_the_complete_runs_cost_profile(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=2)
    a, b = camp.runs()[0], camp.runs()[2]  # ff s0, ff s1
    campaign.run_one(a, tmp_path)
    campaign.run_one(b, tmp_path, stop_after=1)
    set_generation_walls(a.path(tmp_path), [3.0, 1.0, 1.0])  # a cost profile: 3 s, 1 s, 1 s
    set_generation_walls(b.path(tmp_path), [36.0])  # 3/5 of its total by the profile: 60 s in all, 24 s left
    st = campaign.status(camp, tmp_path).set_index("run")
    assert st.loc[b.name, "hours_left"] == pytest.approx(24 / 3600, abs=0.005)
    assert st.loc[camp.runs()[1].name, "state"] == "not started"


def test_status_scales_the_profile_to_the_runs_own_recent_pace(tmp_path, monkeypatch):
    camp = campaign.Campaign.tiny(runs_per_network=2)
    a, b = camp.runs()[0], camp.runs()[2]  # ff s0 complete, ff s1 at 2 of 3 generations
    campaign.run_one(a, tmp_path)
    campaign.run_one(b, tmp_path, stop_after=2)
    for run, walls in [(a, [3000.0, 1000.0, 1000.0]), (b, [3000.0, 7000.0])]:
        set_generation_walls(run.path(tmp_path), walls)
    monkeypatch.setattr(campaign, "PACE_WINDOW", 1)
    # its last generation cost 7x the peer's, so the peer's last 1000 s cost it 7000 s (the
    # fraction of the peer's compute spent by generation 2 alone would say 2500 s)
    st = campaign.status(camp, tmp_path).set_index("run")
    assert st.loc[b.name, "hours_left"] == pytest.approx(7000 / 3600, abs=0.006)
    assert st.loc[camp.runs()[1].name, "hours_left"] == pytest.approx(5000 / 3600, abs=0.006)  # not started


def test_compute_leaves_out_a_pause_but_not_a_slow_stretch():
    walls = np.r_[np.full(30, 60.0), 6870.0, np.full(30, 60.0)]  # a 1.9 h SIGSTOP in one generation
    assert campaign.compute_walls(walls).sum() == pytest.approx(61 * 60.0)
    profile = np.r_[np.full(40, 200.0), np.linspace(200.0, 20.0, 40), np.full(40, 20.0)]  # bodies shrink
    assert np.array_equal(campaign.compute_walls(profile), profile)
    assert len(campaign.compute_walls([])) == 0


def test_status_hours_spent_leave_out_pauses(tmp_path):
    camp = campaign.Campaign.tiny(runs_per_network=1)
    a = camp.runs()[0]
    campaign.run_one(a, tmp_path)
    set_generation_walls(a.path(tmp_path), [36.0, 3600.0, 36.0])  # the middle generation paused for an hour
    st = campaign.status(camp, tmp_path).set_index("run")
    assert st.loc[a.name, "hours_spent"] == pytest.approx(3 * 36.0 / 3600, abs=0.005)


def test_cli_campaign_pending_and_errors(tmp_path, capsys):
    root = tmp_path / "evolution"
    assert cli.main(["campaign", "fig3b", "--data", str(root), "--pending", "--runs-per-network", "2"]) == 0
    assert capsys.readouterr().out.split() == ["2d_ff_p300_g500_s0", "2d_lstm_p300_g500_s0",
                                                "2d_ff_p300_g500_s1", "2d_lstm_p300_g500_s1"]
    for argv, msg in [(["--jobs", "0"], "--jobs: must be >= 1, got 0"),
                      (["--runs-per-network", "0"], "--runs-per-network: must be"),
                      (["--only", "2d_ff_p30_g20_s0"], "is not a run of campaign fig3b")]:
        assert cli.main(["campaign", "fig3b", "--data", str(root), *argv]) == 2
        err = capsys.readouterr().err
        assert msg in err and len(err.strip().splitlines()) == 1
    assert not root.exists()  # a refusal writes nothing


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    """A local cluster of two CPUs started as a user would (``ray start --head``), with Ray's
    token authentication as a user sets it up: a token made on the head node, which every client
    reads (here from a file of the test's own, not ~/.ray). Yields (address, environment of a
    client); the drivers run in subprocesses, so that this process's Ray state (a process that has
    met token authentication keeps expecting it) stays as the other Ray tests need it."""
    pytest.importorskip("ray", reason="Ray is not installed (pip install 'softregen[ray]')")
    ray_bin = Path(sys.executable).with_name("ray")
    port = 6391
    temp = tmp_path_factory.mktemp("ray")
    gen = subprocess.run([str(ray_bin), "get-auth-token", "--generate"], capture_output=True, text=True,
                         timeout=120, env={**os.environ, "HOME": str(temp)})
    token = temp / ".ray" / "auth_token"
    if gen.returncode or not token.exists():
        pytest.fail(f"ray get-auth-token failed: {gen.stderr[-2000:]}")
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token), "RAY_ENABLE_UV_RUN_RUNTIME_ENV": "0"}
    start = subprocess.run([str(ray_bin), "start", "--head", f"--port={port}", "--num-cpus=2",
                            "--include-dashboard=false", f"--temp-dir={temp}", "--disable-usage-stats"],
                           capture_output=True, text=True, timeout=180, env=env)
    if start.returncode:
        pytest.fail(f"ray start failed: {start.stderr[-2000:]}")
    yield f"127.0.0.1:{port}", env
    subprocess.run([str(ray_bin), "stop", "--force"], capture_output=True, timeout=120, env=env)


DRIVER = """
import signal, sys
from softregen import campaign
camp = campaign.Campaign.tiny(runs_per_network=1)
states = campaign.run_ray(camp, sys.argv[1], address=sys.argv[2], session_generations=1, progress=False)
assert len(states) == 2 and all(s.complete for s in states), states
assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL, "ray's SIGTERM handler left behind"
"""


def test_whole_runs_on_a_ray_cluster_equal_the_local_runs(ray_cluster, tmp_path):
    address, env = ray_cluster
    camp = campaign.Campaign.tiny(runs_per_network=1)
    half = tmp_path / "ray"
    campaign.run_one(camp.runs()[0], half, stop_after=1)  # one run already under way: it resumes there
    driver = subprocess.run([sys.executable, "-c", DRIVER, str(half), address], capture_output=True, text=True,
                            timeout=600, env=env)
    assert driver.returncode == 0, driver.stderr[-3000:]
    for r in camp.runs():
        campaign.run_one(r, tmp_path / "local")
        pd.testing.assert_frame_equal(table(r.path(half)), table(r.path(tmp_path / "local")))
        assert not (r.path(half) / "checkpoint.npz").exists()
        a = np.load(r.path(half) / "best_trajectory.npz")
        b = np.load(r.path(tmp_path / "local") / "best_trajectory.npz")
        np.testing.assert_array_equal(a["pos"], b["pos"])
    assert campaign.pending(camp, half) == []
    shutil.rmtree(tmp_path / "local")

ROOT = Path(__file__).resolve().parents[1]


def _make_dry_run(*goals) -> str:
    softregen = Path(sys.executable).with_name("softregen")
    # under `make test` the outer make's MAKEFLAGS and MAKELEVEL would make this one a sub-make,
    # which prints "make[1]: Entering directory ..." lines: run it as a make of its own
    env = {k: v for k, v in os.environ.items() if k not in ("MAKEFLAGS", "MAKELEVEL", "MFLAGS")}
    out = subprocess.run(["make", "--no-print-directory", "-f", "data.mk", "-n", *goals, f"SOFTREGEN={softregen}"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 0, out.stderr
    return out.stdout


@pytest.mark.skipif(shutil.which("make") is None, reason="make is not installed (apt-get install make)")
def test_data_mk_redoes_no_cached_result_and_lists_only_the_pending_campaign_runs():
    # every cached result is in git, so on a fresh clone (every file at the checkout's time) as
    # here nothing is to be redone: file prerequisites are order-only
    assert [line for line in _make_dry_run("all").splitlines() if not line.startswith("make: ")] == []
    for name in ("fig3b", "fig4b"):
        listed = [line.split("--only ")[1].split()[0] for line in _make_dry_run(f"paper-{name}").splitlines()
                  if "--only " in line]
        assert listed == [r.name for r in campaign.pending(campaign.campaign(name), ROOT / "data" / "evolution")]
