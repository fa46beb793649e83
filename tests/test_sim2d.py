"""softregen.sim2d, the side-view world: its lattice, physics with known answers, and its promises.

Runs are short (a tenth of a second of simulated time or less) so the file stays fast."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from softregen.materials import BONE, CELL_TYPES, MUSCLE, MUSCLE_COUNTER, SOFT
from softregen.morphology import MorphologyError
from softregen.sim2d import SideConfig, World, build, simulate, simulate_one
from softregen.sim2d.config import V1

G = 27.468 / 1e-3  # |gravity| in voxel sizes / s^2
QUIET = dict(actuation_enabled=False)
COARSE = dict(dt_frac=0.5)  # 8x the default step, for the checks that hold at any stable step (fast)


def sheet(rows):
    """A (1, Y, X) body from rows written top row first, as one draws it."""
    return np.array(rows[::-1], dtype=np.uint8)[None]


def walker():
    """A small body that walks (found among random 2x4 bodies)."""
    return sheet([[MUSCLE, MUSCLE, SOFT, BONE],
                  [MUSCLE_COUNTER, MUSCLE, MUSCLE, 0]])


# --- the lattice ------------------------------------------------------------------------------

def test_a_block_has_shared_corners_and_the_isotropic_spring_ratio():
    lat = build(np.full((1, 7, 7), SOFT, np.uint8))
    assert lat.n_nodes == 64 and len(lat.a) == 7 * 8 * 2 + 2 * 49 and lat.n_voxels == 49
    assert lat.mass.sum() == pytest.approx(49.0)
    k = CELL_TYPES[SOFT].youngs_modulus * 1e-3 / 1e-3  # E L per voxel mass
    edge, y = lat.length == 1.0, lat.position[:, 1]
    inner = edge & (y[lat.a] == y[lat.b]) & (y[lat.a] > 0) & (y[lat.a] < 7)  # horizontal edges between two voxels
    np.testing.assert_allclose(lat.stiffness[inner], 0.75 * k)
    np.testing.assert_allclose(lat.stiffness[~edge], 0.375 * k)  # diagonals: half an inner edge
    assert lat.omega_max == pytest.approx(math.sqrt(9 * k))


def test_voxels_touching_only_at_a_corner_are_not_joined():
    lat = build(sheet([[0, SOFT], [SOFT, 0]]))
    assert lat.n_nodes == 8 and len(lat.a) == 12


def test_an_edge_between_two_materials_holds_both_voxels_springs_in_parallel():
    lat = build(sheet([[SOFT, BONE]]))
    shared = np.flatnonzero((lat.position[lat.a, 0] == 1) & (lat.position[lat.b, 0] == 1))
    assert len(shared) == 1
    e = lambda t: CELL_TYPES[t].youngs_modulus  # noqa: E731
    assert lat.stiffness[shared[0]] == pytest.approx(0.375 * (e(SOFT) + e(BONE)))


def test_a_muscle_shares_its_springs_stiffness_by_phase():
    lat = build(sheet([[MUSCLE, SOFT, MUSCLE_COUNTER]]))
    np.testing.assert_allclose(lat.share.sum(axis=1), 1.0)
    np.testing.assert_allclose(lat.cte, [0.0, -0.01, 0.01])
    half = lat.rest_length([1.0, 0.5, 1.0])  # only the counter-phase muscle (cte -0.01), the rightmost, at half size
    x = lat.position[:, 0]
    lo, hi = np.minimum(x[lat.a], x[lat.b]), np.maximum(x[lat.a], x[lat.b])
    own = lo >= 2  # the rightmost voxel's springs; its left edge (x = 2) it shares with the soft voxel
    right = own & (hi == 3)
    np.testing.assert_allclose(half[right], 0.5 * lat.length[right])
    shared = own & (hi == 2)
    np.testing.assert_allclose(half[shared], 0.75)  # equal stiffness in parallel: the mean rest length
    np.testing.assert_allclose(half[~own], lat.length[~own])


def test_a_three_dimensional_body_is_refused_by_name():
    with pytest.raises(MorphologyError, match="flat sheets"):
        simulate([np.ones((2, 2, 2), np.uint8)])


@pytest.mark.parametrize("bad", [dict(dt_frac=0.0), dict(dt_frac=1.5), dict(sim_time=0.0), dict(node_radius=0.6),
                                 dict(solver_iterations=0), dict(friction=-1.0), dict(gravity=float("nan")),
                                 dict(self_collision=1), dict(largest_piece_only="yes")])
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError, match="SideConfig"):
        SideConfig.side_2d(**bad)


def test_the_world_before_issue_27_is_a_preset():
    v1 = SideConfig.preset("side_2d_v1", sim_time=0.1)
    assert (v1.dt_frac, v1.solver_iterations, v1.self_collision, v1.largest_piece_only, v1.sim_time) == \
        (0.5, 10, False, False, 0.1)
    assert SideConfig.side_2d().replace(**V1) == SideConfig.side_2d_v1()
    with pytest.raises(ValueError, match="side-2d-v1"):
        SideConfig.preset("side-3d")


def test_bad_worker_counts_are_refused():
    with pytest.raises(ValueError, match="workers"):
        simulate([walker()], workers=0)


# --- physics with known answers -----------------------------------------------------------------

def _settled(m, **settings):
    world = World(build(m), SideConfig.side_2d(**QUIET, **COARSE, **settings))
    world.step(math.ceil(0.06 / world.dt))
    return world


@pytest.mark.parametrize("rows", [[[SOFT] * 5] * 3, [[MUSCLE, BONE, MUSCLE_COUNTER], [SOFT, SOFT, SOFT]]])
def test_a_resting_block_carries_its_weight(rows):
    world = _settled(sheet(rows))
    assert world.floor_force() == pytest.approx(world.lattice.mass.sum() * G, rel=0.01)


def test_a_resting_block_sags_as_linear_elasticity_says():
    """Each corner's sag under the block's own weight against the linear solve K u = f with
    the floor corners held (friction keeps them from sliding)."""
    m = sheet([[SOFT] * 3] * 2)
    world = _settled(m)
    lat = world.lattice
    pos, _ = world.state()
    sag = pos - lat.position
    n = lat.n_nodes
    K = np.zeros((2 * n, 2 * n))
    for a, b, k in zip(lat.a, lat.b, lat.stiffness):
        e = (lat.position[b] - lat.position[a]) / np.linalg.norm(lat.position[b] - lat.position[a])
        kk = k * np.outer(e, e)
        for i, j, sign in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
            K[2 * i:2 * i + 2, 2 * j:2 * j + 2] += sign * kk
    f = np.zeros(2 * n)
    f[1::2] = -lat.mass * G
    free = np.flatnonzero(np.repeat(lat.position[:, 1] > 0, 2))
    u = np.zeros(2 * n)
    u[free] = np.linalg.solve(K[np.ix_(free, free)], f[free])
    floor = lat.position[:, 1] == 0
    sink = sag[floor, 1].mean()  # the floor corners settle within pymunk's contact slop
    assert abs(sink) < 1e-3
    np.testing.assert_allclose(sag[~floor, 1] - sink, u[1::2][~floor], rtol=0.02)


def test_a_passive_body_dropped_comes_to_rest_and_its_energy_never_grows():
    m = sheet([[SOFT, BONE, SOFT], [SOFT, SOFT, SOFT], [SOFT, SOFT, SOFT], [0, 0, 0]])  # dropped from a voxel up
    world = World(build(m), SideConfig.side_2d(**QUIET, **COARSE))  # the largest step: the hardest test
    energy = [world.energy()]
    for _ in range(150):
        world.step(35)
        energy.append(world.energy())
    rise = np.diff(energy)
    assert rise.max() <= 1e-9 * energy[0]  # rounding only
    assert energy[-1] < 0.8 * energy[0]  # the landing, the bond damping and friction take energy out
    _, vel = world.state()
    assert world.t > 0.25 and np.abs(vel).max() < 1e-6  # at rest, voxel sizes / s


def _edge_lengths(world, t):
    world.step(math.ceil(t / world.dt) - world.steps)
    lat = world.lattice
    return world.spring_lengths()[lat.length == 1.0]


@pytest.mark.parametrize("muscle, quarter", [(MUSCLE, 3), (MUSCLE_COUNTER, 1)])
def test_muscles_contract_by_the_papers_14_percent_in_and_out_of_phase(muscle, quarter):
    """Rest size 1 + CTE * 14 sin(2 pi t / 25 ms), never above nominal: the in-phase muscle (CTE
    +0.01) is smallest at three quarters of a cycle, the counter-phase one at a quarter; half a
    cycle later each is back at full size. 40 Hz is far below the voxel's own frequencies, so
    the voxel follows its rest size."""
    cfg = SideConfig.side_2d(settle_time=0.05, gravity_enabled=False, floor_enabled=False)
    world = World(build(sheet([[muscle]])), cfg)
    period = cfg.temp_period
    smallest = _edge_lengths(world, 0.05 + quarter * period / 4)
    np.testing.assert_allclose(smallest, 0.86, rtol=0.01)
    full = _edge_lengths(world, 0.05 + period + (quarter + 2) % 4 * period / 4)
    np.testing.assert_allclose(full, 1.0, rtol=0.002)


def test_a_body_without_muscles_does_not_travel():
    res = simulate([sheet([[SOFT, BONE, SOFT], [BONE, 0, BONE]])], SideConfig.side_2d(sim_time=0.1), workers=1)
    assert not res.diverged[0] and res.distance[0] < 1e-3


def test_a_walker_walks():
    res = simulate([walker()], SideConfig.side_2d(sim_time=0.2), workers=1)
    assert not res.diverged[0] and res.distance[0] > 0.5
    assert res.steps[0] == math.ceil(0.2 / res.dt[0] - 1e-9)


def _signed_travel(m, t, **settings):
    """The centre of mass's signed travel along the floor, from the settle time to ``t``."""
    cfg = SideConfig.side_2d(sim_time=t, **settings)
    world = World(build(m), cfg)
    world.step(math.floor(cfg.settle_time / world.dt) + 1)
    start = world.centre_of_mass()[0]
    world.step(math.ceil(t / world.dt) - world.steps)
    return world.centre_of_mass()[0] - start


def test_an_actuated_body_in_free_fall_keeps_its_centre_of_mass_on_the_parabola():
    """No floor: the springs, the muscles' tension and the self-contact are internal forces in
    equal and opposite pairs, so the centre of mass falls as a point would under pymunk's
    step (positions moved with the old velocity: y_n = y_0 - g dt^2 n (n - 1) / 2), whatever
    the muscles do. A force applied to a wrong corner, or only once of a pair, moves it."""
    cfg = SideConfig.side_2d(floor_enabled=False, settle_time=0.005)
    world = World(build(walker()), cfg)
    start = world.centre_of_mass()
    n = math.ceil(0.04 / world.dt)  # 1.6 cycles of the muscles
    world.step(n)
    drift = world.centre_of_mass() - start
    fall = -G * world.dt ** 2 * n * (n - 1) / 2
    assert abs(drift[0]) < 1e-9 and abs(drift[1] - fall) < 1e-9 * abs(fall)
    assert (world.spring_lengths() / world.lattice.length).min() < 0.95  # the muscles did work: the body deforms


def test_without_floor_friction_no_body_walks():
    """Friction 0: the floor pushes only upward, so the horizontal centre of mass stays put up to
    rounding in the contact solver (measured: 3e-8 voxel lengths in 0.25 s for the walker)."""
    assert abs(_signed_travel(walker(), 0.15, friction=0.0)) < 1e-6
    assert abs(_signed_travel(walker(), 0.15)) > 0.3  # with friction it walks


def test_a_symmetric_body_does_not_walk_and_mirror_images_walk_mirrored():
    """Mirror images walk the same distance the other way, within 1 %, and a symmetric body
    not at all. With pymunk's 10 solver passes of before they did not (one muscle voxel walked
    +0.37 voxel lengths, and so did its mirror image; random bodies differed by up to 8 %)."""
    assert abs(_signed_travel(sheet([[MUSCLE]]), 0.15)) < 1e-3
    assert _signed_travel(sheet([[MUSCLE]]), 0.15, **V1) > 0.05  # the world before issue 27
    assert abs(_signed_travel(sheet([[MUSCLE, SOFT, MUSCLE], [BONE, 0, BONE]]), 0.15)) < 1e-3
    for body in (walker(), sheet([[MUSCLE, 0, MUSCLE_COUNTER], [SOFT, BONE, MUSCLE], [MUSCLE_COUNTER, SOFT, SOFT]])):
        there, back = _signed_travel(body, 0.15), _signed_travel(body[:, :, ::-1].copy(), 0.15)
        assert abs(there) > 0.1 and abs(there + back) <= 0.01 * abs(there)


def _centres(world):
    pos, _ = world.state()
    return pos[world.lattice.quads].mean(axis=1)


@pytest.mark.parametrize("collide", [True, False])
def test_two_unjoined_voxels_of_one_body_cannot_overlap(collide):
    """Two voxels touching at a corner (not joined), one thrown at the other: with
    self-collision their centres never come closer than a voxel's width (less the contact's
    give), without it one passes through the other."""
    cfg = SideConfig.side_2d(gravity_enabled=False, floor_enabled=False, largest_piece_only=False,
                             self_collision=collide)
    world = World(build(sheet([[0, SOFT], [SOFT, 0]])), cfg)
    upper = world.lattice.quads[1]
    for i in upper:
        world.nodes[i].velocity = (-100.0, -70.0)  # voxel sizes / s: down and to the left, into the lower voxel
    gap = []
    for _ in range(60):
        world.step(max(1, math.ceil(5e-4 / world.dt)))
        a, b = _centres(world)
        gap.append(np.abs(b - a).max())  # the centres' distance along the nearer-separating axis
    if collide:
        assert min(gap) > 0.9 and world.penetration < 0.1
    else:
        assert min(gap) < 0.3


def test_the_largest_piece_walks_alone_unless_told_otherwise():
    body = sheet([[0, 0, MUSCLE], [SOFT, MUSCLE, 0], [BONE, MUSCLE_COUNTER, 0]])  # the top right voxel: a corner only
    cfg = SideConfig.side_2d(sim_time=0.02)
    pruned = simulate([body], cfg.replace(record_every=50), workers=1)
    assert pruned.voxels[0] == 4
    assert sorted(pruned.trajectory[0]["cell_type"]) == sorted([SOFT, MUSCLE, BONE, MUSCLE_COUNTER])
    assert simulate([body], cfg.replace(largest_piece_only=False), workers=1).voxels[0] == 5
    tie = sheet([[MUSCLE, 0], [0, BONE]])  # two lone voxels: the first in raster order (row 0, on the floor) stays
    assert simulate_one(tie, cfg.replace(record_every=50))["trajectory"]["cell_type"].tolist() == [BONE]


# --- promises -------------------------------------------------------------------------------------

def test_the_same_body_gives_the_same_distance_whatever_the_batch_and_workers():
    other = sheet([[MUSCLE_COUNTER, SOFT, MUSCLE], [SOFT, 0, SOFT]])
    cfg = SideConfig.side_2d(sim_time=0.08, **COARSE)
    one = simulate([walker(), other], cfg, workers=1)
    again = simulate([walker(), other], cfg, workers=1)
    np.testing.assert_array_equal(one.distance, again.distance)
    np.testing.assert_array_equal(simulate([other, walker()], cfg, workers=2).distance, one.distance[::-1])


def test_empty_lone_and_disconnected_bodies_give_results():
    bodies = [np.zeros((1, 3, 3), np.uint8), sheet([[MUSCLE]]), sheet([[MUSCLE, 0, MUSCLE_COUNTER], [SOFT, 0, BONE]])]
    res = simulate(bodies, SideConfig.side_2d(sim_time=0.08, largest_piece_only=False), workers=1)
    assert res.steps[0] == 0 and res.distance[0] == 0 and res.fitness[0] == 0 and res.voxels[0] == 0
    assert (res.steps[1:] > 0).all() and np.isfinite(res.distance).all() and not res.diverged.any()
    assert list(res.voxels) == [0, 1, 4]


def test_a_trajectory_holds_every_corner_and_the_quads_that_draw_each_voxel():
    cfg = SideConfig.side_2d(sim_time=0.02, record_every=50)
    out = simulate_one(walker(), cfg)
    tr = out["trajectory"]
    assert tr["pos"].shape == (len(tr["t"]), 14, 2) and tr["quads"].shape == (7, 4)
    assert tr["t"][0] == 0 and tr["t"][-1] == pytest.approx(out["steps"] * out["dt"])
    np.testing.assert_array_equal(np.sort(tr["cell_type"]), [SOFT, BONE, MUSCLE, MUSCLE, MUSCLE, MUSCLE, MUSCLE_COUNTER])
    assert tr["pos"][0, :, 1].min() == 0.0  # corners start on their lattice heights, the floor at y = 0


# --- the side-view world in the GA, regen-evolve and the CLI -------------------------------------

SHORT = dict(sim_time=0.03, settle_time=0.01)


def test_an_evolution_in_the_side_world_scores_bodies_as_sim2d_does(tmp_path):
    from softregen import evolve

    config = evolve.EvolutionConfig.paper(2, "ff", population=6, generations=2, world="side", **SHORT)
    out = evolve.run(config, 0, tmp_path / "run", progress=False)
    run = evolve.load_run(out)
    described = json.loads((out / "config.json").read_text())["fitness"]
    assert described["world"] == "side"
    _, best = run.best_of(1)
    again = simulate([best], SideConfig.side_2d(**SHORT), workers=1)
    assert run.generations["best"].iloc[1] == pytest.approx(again.fitness[0], abs=0)


@pytest.mark.parametrize("bad, message", [(dict(dim=3), "2D bodies only"), (dict(sim_precision="f32"), "floor world"),
                                          (dict(settle_early=False), "floor world"), (dict(world="moon"), "world")])
def test_the_side_world_refuses_what_it_cannot_do(bad, message):
    from softregen import evolve

    settings = {"dim": 2, "world": "side", **bad}
    dim = settings.pop("dim")
    with pytest.raises(ValueError, match=message):
        evolve.EvolutionConfig.paper(dim, "ff", **settings)


def test_regen_evolve_regrows_a_2d_sheet_and_walks_it_from_the_side(tmp_path, capsys):
    from softregen import cli, morphology

    target = np.zeros((1, 7, 7), np.uint8)
    target[0, :2, 1:6] = [[BONE, MUSCLE, SOFT, MUSCLE_COUNTER, BONE], [SOFT, MUSCLE, MUSCLE, MUSCLE_COUNTER, SOFT]]
    path = morphology.save(target, tmp_path / "sheet.npy")
    assert cli.main(["regen-evolve", str(path), "--tiny", "--world", "side", "--locomotion", "--quiet",
                     "--out", str(tmp_path / "regen")]) == 0
    row = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert row["grid_cells"] == 49 and 0 < row["similarity"] <= 1
    tiny = SideConfig.side_2d(sim_time=0.06, settle_time=0.01)  # regen-evolve --tiny's locomotion settings
    assert row["original"] == pytest.approx(simulate([target], tiny, workers=1).distance[0])
    assert (tmp_path / "regen" / "locomotion.json").exists()


def test_the_cli_simulates_from_the_side_into_one_gif(tmp_path, capsys):
    from softregen import cli, morphology

    path = morphology.save(walker(), tmp_path / "walker.npy")
    assert cli.main(["simulate", str(path), "--world", "side", "--sim-time", "0.03", "--gif", str(tmp_path / "w.gif"),
                     "--json", "--quiet"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["preset"] == "side-2d" and row["gif"] == str(tmp_path / "w.gif") and (tmp_path / "w.gif").stat().st_size
    cube = morphology.save(np.ones((2, 2, 2), np.uint8), tmp_path / "cube.npy")
    assert cli.main(["simulate", str(cube), "--world", "side"]) == 2
    assert "flat sheets" in capsys.readouterr().err
    for preset in ("side-2d", "side-2d-v1"):
        assert cli.main(["simulate", str(path), "--preset", preset]) == 2
        assert "--world side" in capsys.readouterr().err


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"  # a zombie has exited
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads process states from /proc")
def test_workers_exit_when_their_parent_is_killed(tmp_path):
    """A killed notebook kernel runs no atexit: its workers must still go, not wait forever."""
    script = tmp_path / "parent.py"
    script.write_text(
        "import time\nimport numpy as np\nfrom softregen.sim2d import SideConfig, api, simulate\n"
        "if __name__ == '__main__':\n"
        "    m = np.ones((1, 1, 2), np.uint8)\n"
        "    simulate([m, m], SideConfig.side_2d(sim_time=0.005), workers=2)\n"
        "    print(' '.join(str(p) for p in api._POOL['pool']._processes), flush=True)\n"
        "    time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    try:
        pids = [int(p) for p in proc.stdout.readline().split()]
    finally:
        proc.kill()
        proc.wait()
    assert len(pids) == 2
    deadline = time.time() + 15
    while time.time() < deadline and any(_running(p) for p in pids):
        time.sleep(0.2)
    assert not any(_running(p) for p in pids)


def test_missing_side_view_runs_say_how_to_make_them(tmp_path, monkeypatch):
    from softregen import paper

    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    with pytest.raises(paper.CacheError, match="make -f data.mk side-view"):
        paper.load_side_view("cached")
    with pytest.raises(paper.CacheError, match="make -f data.mk side-view-robust"):
        paper.load_side_view("cached", ladder="sider3")
    with pytest.raises(ValueError, match="ladder must be one of sidev2, sider3"):
        paper.load_side_view("cached", ladder="sidev3")
    with pytest.raises(paper.CacheError, match="make -f data.mk side-view"):
        paper.load_side_regen("cached")


def test_side_view_regrowth_runs_are_read_for_both_ladders_only_when_finished(tmp_path, monkeypatch):
    from softregen import paper

    monkeypatch.setenv("SOFTREGEN_DATA", str(tmp_path))
    root = tmp_path / "regen_evolved"
    for name, finished in (("sidev2_2d_ff_p20_g16_s0_ff", True), ("sider3_2d_ff_p20_g16_s0_ff", True),
                           ("sider3_2d_ff_p20_g16_s1_ff", False), ("side_2d_ff_p30_g40_s0_ff", True),
                           ("biped_ff", True)):
        (root / name).mkdir(parents=True)
        if finished:
            (root / name / "locomotion.json").write_text("{}")
    runs = paper.load_side_regen("cached")
    # the world before issue 27 (side_2d_*), an unfinished run and the 3D targets are left out
    assert list(runs) == ["sider3_2d_ff_p20_g16_s0_ff", "sidev2_2d_ff_p20_g16_s0_ff"]
    assert set(paper.SIDE_REGEN) == {f"{ladder}_" for ladder in paper.SIDE_LADDERS}


def test_a_side_view_fitness_ensemble_halves_the_step():
    from softregen.backends import make_fitness

    fit = make_fitness("simulator", 2, world="side", ensemble=3, reduce="min", sim_overrides=SHORT)
    steps = [SideConfig.side_2d().dt_frac * f for f in (1, 0.5, 0.25)]
    assert fit.describe()["dt_frac"] == steps and fit.describe()["world"] == "side"
    body = walker()
    runs = [simulate([body], SideConfig.side_2d(dt_frac=f, **SHORT), workers=1).fitness[0] for f in steps]
    assert fit([body]).fitness[0] == min(runs)


def test_a_rescored_side_view_evolution_runs(tmp_path):
    from softregen import evolve

    config = evolve.EvolutionConfig.paper(2, "ff", population=6, generations=2, world="side", fitness_ensemble=2,
                                          fitness_reduce="min", fitness_rescore=0.34, **SHORT)
    out = evolve.run(config, 0, tmp_path / "run", progress=False)
    rescore = json.loads((out / "config.json").read_text())["fitness"]["rescore"]
    assert rescore["dt_frac"] == [SideConfig.side_2d().dt_frac, SideConfig.side_2d().dt_frac / 2] and rescore["top"] == 2
    assert len(evolve.load_run(out).generations) == 2
