"""softregen.sim against physics with known answers, and the engine's promises.

Analytic cases use switches of SimConfig to isolate one mechanism (no floor, no gravity, no
actuation, no global damping). Sim times are short so the file stays fast on a 2-core CI box.
The analytic cases and the engine's promises run in both engines, the reference (f64) and the
fast one (f32; float32 rounding widens a few tolerances, each noted).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from softregen.materials import BONE, CELL_TYPES, MUSCLE, MUSCLE_COUNTER, SOFT
from softregen.morphology import MorphologyError
from softregen.sim import SimConfig, simulate

L = 1e-3  # voxel size, m
MASS = CELL_TYPES[SOFT].density * L ** 3
QUIET = dict(actuation_enabled=False, slow_damping=0.0)  # nothing but the mechanism under test
PRECISIONS = ("f64", "f32")


@pytest.fixture(params=PRECISIONS)
def precision(request):
    return request.param


def block(shape, material=SOFT):
    return np.full(shape, material, dtype=np.uint8)


def walker():
    """A small two-phase body that moves when actuated."""
    m = np.zeros((2, 3, 4), np.uint8)
    m[0] = SOFT
    m[0, :, 0] = m[0, :, 3] = BONE
    m[1, :, :2] = MUSCLE
    m[1, :, 2:] = MUSCLE_COUNTER
    return m


# --- analytic cases ---------------------------------------------------------------------------

def test_free_fall_follows_semi_implicit_euler_exactly(precision):
    cfg = SimConfig(sim_time=0.05, settle_time=0.0, floor_enabled=False, record_every=50, precision=precision,
                    **QUIET)
    res = simulate([block((1, 1, 1))], cfg)
    tr, dt = res.trajectory[0], res.dt[0]
    n = np.rint(tr["t"] / dt)
    # v_n = n g dt and z_n = z_0 + g dt^2 n (n + 1) / 2 (in f32 to the rounding of ~1100 steps
    # of a position of up to 35 voxel lengths: 2e-6 each)
    expected = (0.5 + cfg.gravity * dt * dt * n * (n + 1) / 2 / L)
    np.testing.assert_allclose(tr["pos"][:, 0, 2], expected, rtol=0, atol={"f64": 1e-9, "f32": 2e-3}[precision])
    t = tr["t"][-1]  # ... which tends to free fall z0 + g t^2 / 2
    assert tr["pos"][-1, 0, 2] - 0.5 == pytest.approx(0.5 * cfg.gravity * t * t / L, rel=2 * dt / t)


def test_resting_block_weight_is_carried_by_the_floor(precision):
    cfg = SimConfig(sim_time=0.12, settle_time=0.0, record_every=10 ** 6, precision=precision, **QUIET)
    m = block((1, 3, 3))
    res = simulate([m], cfg)
    z = res.trajectory[0]["pos"][-1, :, 2] * L
    penetration = 0.5 * L - z  # every voxel keeps its nominal size without actuation
    floor_force = 2 * CELL_TYPES[SOFT].youngs_modulus * L * penetration  # Voxelyze: k = 2 E L
    weight = m.size * MASS * -cfg.gravity
    assert floor_force.sum() == pytest.approx(weight, rel=1e-3)
    assert np.ptp(penetration) < 1e-3 * penetration.mean()  # a flat block sinks evenly


def test_sliding_block_decelerates_at_mu_k_g(precision):
    v0 = 0.5
    cfg = SimConfig(sim_time=0.05, settle_time=0.0, initial_velocity=(v0, 0.0, 0.0), record_every=20,
                    precision=precision, **QUIET)
    res = simulate([block((1, 1, 1))], cfg)
    tr = res.trajectory[0]
    x, t = tr["pos"][:, 0, 0] * L, tr["t"]
    a = CELL_TYPES[SOFT].kinetic_friction * -cfg.gravity
    assert x[-1] - x[0] == pytest.approx(v0 * v0 / (2 * a), rel=0.02)  # stopping distance
    v = np.diff(x) / np.diff(t)
    mid = (t[1:] > 0.005) & (t[1:] < 0.03)
    slope = np.polyfit(t[1:][mid], v[mid], 1)[0]
    assert -slope == pytest.approx(a, rel=0.02)
    assert abs(v[-1]) < 1e-9  # static friction holds it once stopped


def test_cantilever_deflects_as_an_euler_bernoulli_beam(precision):
    beam = block((1, 1, 4), BONE)
    clamp = np.zeros(beam.shape, bool)
    clamp[0, 0, 0] = True
    g = -1.0  # small load: every link stays in Voxelyze's small-angle (linear) regime
    cfg = SimConfig(sim_time=0.25, settle_time=0.0, floor_enabled=False, gravity=g,
                    actuation_enabled=False, record_every=10 ** 6, precision=precision)
    res = simulate([beam], cfg, fixed=[clamp])
    z = res.trajectory[0]["pos"][:, :, 2]
    dz = (z[-1] - z[0]) * L  # from the start (0.5 voxel lengths up; in f32, 0.5 mm rounded)
    EI = CELL_TYPES[BONE].youngs_modulus * L ** 4 / 12
    P = MASS * -g  # each voxel's weight at its centre, x = L, 2L, 3L from the clamp
    xs = np.arange(1, 4) * L

    def deflection(x):  # superposed point loads on a clamped beam
        return sum(-P * np.where(x <= a, x * x * (3 * a - x), a * a * (3 * x - a)) / (6 * EI) for a in xs)

    assert dz[0] == 0.0
    np.testing.assert_allclose(dz[1:], deflection(xs), rtol=5e-3)


def test_momentum_is_conserved_without_floor_and_gravity(precision):
    cfg = SimConfig(sim_time=0.08, settle_time=0.0, floor_enabled=False, gravity_enabled=False,
                    slow_damping=0.0, record_every=10 ** 6, precision=precision)
    res = simulate([walker()], cfg)
    pos = res.trajectory[0]["pos"]
    moved = np.abs(pos[-1] - pos[0]).max()
    assert moved > 0.01  # the muscles did work...
    # ...but internal forces cannot move the centre of mass (in f32: by the rounding of each
    # voxel's momentum, far below the walker's 0.01-0.1 voxel lengths of motion)
    tol = {"f64": 1e-9, "f32": 1e-4}[precision]
    drift = np.abs(pos[-1].mean(axis=0) - pos[0].mean(axis=0)).max()
    assert drift < tol
    assert res.distance[0] < tol


# --- the engine's promises -------------------------------------------------------------------

SHORT = SimConfig.paper_3d(sim_time=0.06, settle_time=0.01)


def test_repeat_runs_are_bit_identical(precision):
    bodies = [walker(), block((2, 2, 3), MUSCLE)]
    a = simulate(bodies, replace(SHORT, record_every=200, precision=precision))
    b = simulate(bodies, replace(SHORT, record_every=200, precision=precision))
    assert np.array_equal(a.distance, b.distance) and np.array_equal(a.fitness, b.fitness)
    for ta, tb in zip(a.trajectory, b.trajectory):
        assert np.array_equal(ta["pos"], tb["pos"])


def test_a_robot_does_not_depend_on_its_batch_mates(precision):
    cfg = replace(SHORT, precision=precision)
    alone = simulate([walker()], cfg)
    crowd = simulate([block((3, 3, 3), BONE), walker(), np.zeros((1, 2, 2), np.uint8), block((1, 1, 1))], cfg)
    assert crowd.distance[1] == alone.distance[0]
    assert crowd.steps[1] == alone.steps[0]


def test_a_batch_runs_on_a_larger_engine_already_built_with_the_same_numbers(monkeypatch, precision):
    from softregen.sim import api

    cfg = replace(SHORT, precision=precision)
    alone = simulate([walker()], cfg)
    monkeypatch.setattr(api, "_ENGINES", {})  # a fresh process, as far as engines go
    big = [block((9, 9, 9)) for _ in range(6)]  # 4374 voxels: more than the smallest engine holds
    simulate(big, replace(cfg, sim_time=0.011))
    assert len(api._ENGINES) == 1
    again = simulate([walker()], cfg)
    assert len(api._ENGINES) == 1  # reused, not a smaller engine compiled
    assert again.distance[0] == alone.distance[0] and again.steps[0] == alone.steps[0]


def test_both_drivers_give_the_same_numbers(precision):
    # one robot per thread for many steps (CPU default) and one step of the whole batch at a
    # time (GPU default) run the same functions in the same order per robot
    bodies = [walker(), block((3, 3, 3), BONE), block((1, 1, 1)), np.zeros((1, 2, 2), np.uint8),
              block((2, 2, 3), MUSCLE)]
    cfg = replace(SHORT, record_every=150, precision=precision)
    a = simulate(bodies, cfg, driver="robot")
    b = simulate(bodies, cfg, driver="batch")
    assert np.array_equal(a.distance, b.distance) and np.array_equal(a.steps, b.steps)
    assert a.distance[0] > 1e-3  # the walker moved, so the comparison covers actuation
    for ta, tb in zip(a.trajectory, b.trajectory):
        assert np.array_equal(ta["t"], tb["t"]) and np.array_equal(ta["pos"], tb["pos"])
    with pytest.raises(ValueError, match="driver"):
        simulate(bodies, cfg, driver="gpu")


def test_per_batch_time_step_is_the_smallest():
    cfg = SimConfig(sim_time=0.01, settle_time=0.005, dt_per_robot=False)
    res = simulate([block((1, 1, 2), SOFT), block((1, 1, 2), BONE)], cfg)
    assert res.dt[0] == res.dt[1] == pytest.approx(0.9 / (2 * np.pi * np.sqrt(5e7 * L / MASS)), rel=1e-6)
    per_robot = simulate([block((1, 1, 2), SOFT)], SimConfig(sim_time=0.01, settle_time=0.005))
    assert per_robot.dt[0] == pytest.approx(res.dt[0] * np.sqrt(5), rel=1e-6)


def test_time_step_and_step_count_follow_voxelyze():
    res = simulate([block((1, 1, 2), BONE)], SimConfig(sim_time=0.01, settle_time=0.005))
    dt = 0.9 / (2 * 3.1415926 * np.sqrt(5e7 * L / MASS))  # Voxelyze: DtFrac / (2 pi sqrt(k / m))
    assert res.dt[0] == pytest.approx(dt, rel=1e-12)
    assert res.steps[0] == int(np.floor(0.01 / dt)) + 1  # runs while t <= sim_time


def test_the_engines_agree_to_float32_rounding_and_keep_their_own_sizes():
    # the fast engine is the reference one in float32: a short run of a moving body agrees to
    # a small fraction of its motion; each precision builds its own engine
    from softregen.sim import api

    bodies = [walker(), block((2, 2, 3), MUSCLE), block((1, 3, 3), BONE)]
    a = simulate(bodies, replace(SHORT, record_every=10 ** 6))
    b = simulate(bodies, replace(SHORT, record_every=10 ** 6, precision="f32"))
    assert a.config.precision == "f64" and b.config.precision == "f32"
    assert np.array_equal(a.steps, b.steps) and np.array_equal(a.dt, b.dt)
    assert a.distance[0] > 1e-3 and not b.diverged.any()
    np.testing.assert_allclose(b.distance, a.distance, rtol=1e-2, atol=1e-5)
    for ta, tb in zip(a.trajectory, b.trajectory):
        assert np.abs(ta["pos"] - tb["pos"]).max() < 1e-3  # voxel lengths
    assert {k[0] for k in api._ENGINES} >= {"f64", "f32"}
    with pytest.raises(ValueError, match="precision"):
        SimConfig(precision="f16")


def test_empty_single_and_disconnected_robots():
    two_pieces = np.zeros((1, 1, 5), np.uint8)
    two_pieces[0, 0, :2] = MUSCLE
    two_pieces[0, 0, 3:] = MUSCLE_COUNTER
    bodies = [np.zeros((2, 2, 2), np.uint8), block((1, 1, 1), MUSCLE), two_pieces]
    res = simulate(bodies, SHORT)
    assert res.fitness[0] == 0 and res.distance[0] == 0 and res.steps[0] == 0 and res.voxels[0] == 0
    assert res.voxels.tolist() == [0, 1, 4]
    assert np.isfinite(res.distance).all() and not res.diverged.any()
    assert res.fitness[1] == pytest.approx(res.distance[1] - SHORT.voxel_cost)


def test_no_robots_and_only_empty_robots():
    assert len(simulate([], SHORT)) == 0
    res = simulate([np.zeros((1, 7, 7), np.uint8)] * 3, SHORT)
    assert res.fitness.tolist() == [0.0, 0.0, 0.0] and res.steps.tolist() == [0, 0, 0]


def test_paper_sized_bodies_2d_sheets_and_9x9x9():
    rng = np.random.default_rng(0)
    sheet = rng.integers(1, 5, size=(1, 7, 7)).astype(np.uint8)
    res2 = simulate([sheet], SimConfig.paper_2d(sim_time=0.03, settle_time=0.01))
    cube = rng.integers(1, 5, size=(9, 9, 9)).astype(np.uint8)
    res3 = simulate([cube], SimConfig.paper_3d(sim_time=0.02, settle_time=0.01))
    for res in (res2, res3):
        assert np.isfinite(res.distance).all() and not res.diverged.any() and res.steps[0] > 0
    assert res3.voxels[0] == 729


def test_an_exploding_robot_is_flagged_and_leaves_the_rest_alone():
    # contracting muscles stretch their neighbours by ~7 %: over a 1 % limit that counts as divergence
    cfg = SimConfig.paper_3d(sim_time=0.02, settle_time=0.005, divergence_strain=0.01)
    res = simulate([walker(), block((1, 1, 1))], cfg)
    assert res.diverged[0] and res.fitness[0] == 0 and res.distance[0] == 0
    assert not res.diverged[1] and np.isfinite(res.distance[1])


def test_trajectory_records_every_n_steps_in_voxel_lengths():
    cfg = SimConfig.paper_3d(sim_time=0.02, settle_time=0.01, record_every=100)
    res = simulate([block((1, 2, 3)), np.zeros((1, 1, 1), np.uint8)], cfg)
    tr = res.trajectory[0]
    assert tr["pos"].shape == (len(tr["t"]), 6, 3) and tr["t"][0] == 0.0
    np.testing.assert_allclose(tr["pos"][0, 0], [0.5, 0.5, 0.5])
    assert np.all(np.diff(tr["t"]) > 0) and tr["t"][-1] > 0.015
    assert res.trajectory[1]["pos"].shape[1] == 0


def test_settle_early_skips_a_resting_sheets_settling():
    sheet = block((1, 5, 5))
    sheet[0, :, 2:] = MUSCLE
    full = simulate([sheet], SimConfig.paper_2d(sim_time=0.25, settle_time=0.2))
    early = simulate([sheet], SimConfig.paper_2d(sim_time=0.25, settle_time=0.2, settle_early=True))
    assert early.steps[0] < 0.5 * full.steps[0]
    assert early.distance[0] == pytest.approx(full.distance[0], rel=0.1, abs=0.02)


# --- errors -------------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [np.zeros((7, 7), np.uint8), np.full((2, 2, 2), 9, np.uint8),
                                 np.zeros((2, 2, 2), np.float32)])
def test_bad_morphologies_raise_morphology_error(bad):
    with pytest.raises(MorphologyError):
        simulate([bad], SHORT)


def test_bad_fixed_masks_and_configs_raise():
    with pytest.raises(MorphologyError):
        simulate([block((1, 1, 2))], SHORT, fixed=[np.zeros((1, 1, 3), bool)])
    with pytest.raises(MorphologyError):
        simulate([block((1, 1, 2))], SHORT, fixed=[])
    with pytest.raises(ValueError):
        SimConfig(sim_time=-1)
    with pytest.raises(ValueError):
        SimConfig.preset("paper-4d")


def test_presets_hold_the_paper_settings():
    p3, p2 = SimConfig.preset("paper-3d"), SimConfig.preset("paper_2d")
    assert (p3.sim_time, p3.settle_time, p3.voxel_cost) == (0.55, 0.05, 0.0583)
    assert (p2.sim_time, p2.settle_time, p2.voxel_cost) == (1.25, 1.0, 0.0)
    assert p3.gravity == -27.468 and p3.dt_frac == 0.9 and p3.self_collision
    assert (p3.bond_damping, p3.collision_damping, p3.slow_damping) == (1.0, 0.8, 0.001)
    assert p3.precision == p2.precision == "f64"  # the reference engine unless asked
