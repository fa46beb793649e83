"""softregen.sim.live: bodies that change in mid-run (issue 29), checked physically.

- a body that never changes steps bit for bit as in ``simulate``, and a hand-on of the whole
  state loses nothing (bit-identical with self-collision off; a robot whose batch-mate changes
  keeps its trajectory exactly, contacts included);
- adding a voxel to a body in uniform motion keeps the body's velocity (momentum per mass), a
  voxel joined to nothing included (placed on the lattice from its nearest voxel);
- a link is made only within JOIN_STRAIN of its rest length, and refilling a cut at rest makes
  every link within 1 % of it;
- 200 insertions, one at a time, under gravity and actuation: nothing diverges;
- removing then re-adding voxels of a body at rest leaves it at rest.
"""

import numpy as np
import pytest

from softregen.morphology import MorphologyError
from softregen.sim import SimConfig, simulate
from softregen.sim.live import JOIN_STRAIN, LiveSim


def _body():
    """A 4x4x2 slab with two muscle columns and a bone: links on all three axes."""
    m = np.zeros((3, 4, 4), np.uint8)
    m[0] = 1
    m[1] = 1
    m[0, :, 0] = 3
    m[0, :, 3] = 4
    m[1, 1, 1] = 2
    return m


def _distance(live: LiveSim) -> np.ndarray:
    cm, ini = live.centre_of_mass(), live.engine.r_ini_cm.to_numpy()[: live.n_robots]
    return np.hypot(cm[:, 0] - ini[:, 0], cm[:, 1] - ini[:, 1]) / live.config.voxel_size


def _link_strain(live: LiveSim) -> np.ndarray:
    b, v = live.batch, live.state()["voxel"]
    real = b.link_a >= 0
    a, c = b.link_a[real], b.link_b[real]
    return np.linalg.norm(v[c, :3] - v[a, :3], axis=1) / (0.5 * (v[a, 7] + v[c, 7])) - 1.0


def test_unchanged_body_is_bit_identical_to_simulate():
    body = _body()
    cfg = SimConfig.paper_3d(sim_time=0.12)
    ref = simulate([body, body[:, ::-1].copy()], cfg)
    live = LiveSim([body, body[:, ::-1].copy()], cfg)
    while live.active().any():
        live.run(517)
        assert live.edit(live.bodies)[0].added == 0  # same bodies: nothing reloaded
    assert np.array_equal(live.steps(), ref.steps)
    assert np.array_equal(_distance(live), ref.distance)


def test_a_hand_on_loses_nothing():
    body = _body()
    cfg = SimConfig.paper_3d(sim_time=0.12, self_collision=False)
    ref = simulate([body], cfg)
    live = LiveSim([body], cfg)
    while live.active().any():
        live.run(333)
        live.edit(live.bodies, force=True)  # the whole state out and back in
    assert np.array_equal(_distance(live), ref.distance)


def test_a_robot_keeps_its_trajectory_when_its_batch_mate_changes():
    body = _body()
    cfg = SimConfig.paper_3d(sim_time=0.12)
    ref = simulate([body], cfg)
    live = LiveSim([body, body], cfg)
    k = 0
    while live.active().any():
        live.run(400)
        k += 1
        other = body.copy()
        if k % 2:
            other[1, 3, 3] = 0  # the batch-mate loses a voxel, then gets it back
        live.edit([live.bodies[0], other])
    assert _distance(live)[0] == ref.distance[0]


def test_adding_a_voxel_keeps_the_velocity_of_a_moving_body():
    body = _body()
    v0 = (0.03, -0.02, 0.01)
    cfg = SimConfig.paper_3d(sim_time=0.05, gravity_enabled=False, floor_enabled=False, actuation_enabled=False,
                             slow_damping=0.0, initial_velocity=v0)  # no force on the body at all
    live = LiveSim([body], cfg)
    live.run(200)
    assert np.allclose(live.velocities()[0], v0, rtol=0, atol=1e-12)
    grown = body.copy()
    grown[2, 1:3, 1:3] = 1  # four voxels on top
    rep = live.edit([grown])[0]
    assert rep.added == 4 and rep.waiting_links == 0
    vel = live.velocities()[0]
    assert np.allclose(vel, v0, rtol=0, atol=1e-12)  # every voxel, old and new, moves with the body
    momentum = vel.sum(0) * 1e-3  # equal masses, 1e-3 kg
    assert np.allclose(momentum, np.asarray(v0) * 1e-3 * np.count_nonzero(grown), rtol=1e-12)


def test_a_voxel_joined_to_nothing_is_placed_on_the_lattice_and_moves_with_the_body():
    body = _body()
    v0 = (0.02, 0.0, 0.0)
    cfg = SimConfig.paper_3d(sim_time=0.05, gravity_enabled=False, floor_enabled=False, actuation_enabled=False,
                             slow_damping=0.0, initial_velocity=v0)
    grid = np.zeros((4, 4, 4), np.uint8)
    grid[:3] = body
    live = LiveSim([grid], cfg)
    live.run(100)
    lone = grid.copy()
    lone[3, 3, 3] = 1  # two layers above the body's corner voxel (1, 3, 3): no face neighbour
    rep = live.edit([lone])[0]
    assert rep.added == 1 and rep.new_links == 0
    pos, vel = live.positions()[0], live.velocities()[0]
    # raster order: the lone voxel is last; the nearest voxel on the lattice is (z, y, x) = (1, 3, 3)
    corner = int(np.flatnonzero((np.argwhere(lone > 0) == (1, 3, 3)).all(1))[0])
    assert np.allclose(pos[-1] - pos[corner], (0.0, 0.0, 2.0), atol=1e-9)  # voxel lengths, unturned body
    assert np.allclose(vel[-1], v0, atol=1e-12)


def test_refilling_a_cut_at_rest_makes_every_link_near_its_rest_length():
    body = np.ones((3, 5, 5), np.uint8)
    body[0, :, 2] = 3
    cfg = SimConfig.paper_3d(sim_time=0.3, actuation_enabled=False)
    live = LiveSim([body], cfg)
    live.run(3000)
    cut = body.copy()
    cut[:, :, :2] = 0
    live.edit([cut])
    rep = live.edit([body])[0]
    assert rep.added == 30 and rep.waiting_links == 0
    assert rep.max_link_strain < 0.01
    assert np.abs(_link_strain(live)).max() < 0.01


def test_links_are_made_within_the_join_strain_while_walking():
    body = _body()
    live = LiveSim([body], SimConfig.paper_3d(sim_time=0.3))
    rng = np.random.default_rng(0)
    filled = np.argwhere(body > 0)
    made = 0
    for _ in range(12):
        live.run(300)
        new = body.copy()
        new[tuple(filled[rng.integers(len(filled))])] = 0  # another voxel out: the last one comes back
        e = live.edit([new])[0]
        assert e.max_link_strain <= JOIN_STRAIN
        made += e.new_links
    assert made > 0 and not live.diverged().any()


def test_two_hundred_insertions_do_not_diverge():
    rng = np.random.default_rng(1)
    grid = np.zeros((7, 7, 7), np.uint8)
    grid[0, 3, 3] = 1
    cfg = SimConfig.paper_3d(sim_time=2.0)
    live = LiveSim([grid], cfg)
    for k in range(200):
        live.run(40)
        filled = np.argwhere(grid > 0)
        frontier = set()
        for z, y, x in filled:
            for dz, dy, dx in ((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)):
                c = (z + dz, y + dy, x + dx)
                if all(0 <= a < 7 for a in c) and grid[c] == 0:
                    frontier.add(c)
        cell = sorted(frontier)[rng.integers(len(frontier))]
        grid = grid.copy()
        grid[cell] = rng.integers(1, 5)
        e = live.edit([grid])[0]
        assert e.added == 1
        assert not live.diverged()[0], f"diverged after insertion {k + 1}"
    live.run(2000)
    v = live.state()["voxel"]
    assert np.isfinite(v).all() and not live.diverged()[0]
    assert np.count_nonzero(grid) == 201
    assert np.abs(live.velocities()[0]).max() < 2.0  # m/s: a body of 201 voxels walking, not flying apart


def test_removing_and_re_adding_voxels_leaves_a_body_at_rest():
    body = np.ones((2, 4, 4), np.uint8)
    body[1, 1:3, 1:3] = 2
    cfg = SimConfig.paper_3d(sim_time=0.4, actuation_enabled=False)
    live = LiveSim([body], cfg)
    live.run(8000)  # settled
    assert np.abs(live.velocities()[0]).max() < 1e-4
    before = live.centre_of_mass()[0].copy()
    cut = body.copy()
    cut[1, 1:3, 1:3] = 0
    live.edit([cut])
    live.edit([body])
    live.run(4000)
    assert np.abs(live.velocities()[0]).max() < 1e-3  # m/s
    assert np.linalg.norm(live.centre_of_mass()[0] - before) / cfg.voxel_size < 0.01


def test_edit_refuses_bodies_that_do_not_fit():
    live = LiveSim([_body()], SimConfig.paper_3d(sim_time=0.05))
    with pytest.raises(MorphologyError, match="2 bodies for 1 robots"):
        live.edit([_body(), _body()])
    with pytest.raises(MorphologyError, match="grid is"):
        live.edit([np.ones((2, 2, 2), np.uint8)])
