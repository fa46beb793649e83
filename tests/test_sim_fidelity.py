"""softregen.sim against Voxelyze's own results, and over random bodies.

The full comparison (four reference files, Spearman rho and median error) is
``bench/sim_fidelity.py``; here a few of the reference robots that move most, and a property
test over random small morphologies.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from softregen.morphology import from_layers
from softregen.sim import SimConfig, simulate

from conftest import reference_robots


def _subset(name, ids):
    robots = {r["id"]: r for r in reference_robots(name)}
    picked = [robots[i] for i in ids]
    return [from_layers(r["layers"], r["shape_zyx"]) for r in picked], \
        np.array([r["voxelyze"]["NormFinalDist"] for r in picked])


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_small_3d_walkers_travel_as_far_as_in_voxelyze(precision):
    # three small bodies of the 3D legged file that move far (16-25 voxels, 4-15 voxel lengths)
    bodies, theirs = _subset("3d_legged", ["3d-legged-11-039", "3d-legged-11-005", "3d-legged-11-001"])
    res = simulate(bodies, SimConfig.paper_3d(precision=precision))
    assert not res.diverged.any()
    np.testing.assert_allclose(res.distance, theirs, rtol=0.15)


@pytest.mark.slow
@pytest.mark.parametrize("precision", ["f64", "f32"])
def test_a_2d_sheet_travels_as_far_as_in_voxelyze(precision):
    bodies, theirs = _subset("2d_legged", ["2d-legged-21-037"])
    res = simulate(bodies, SimConfig.paper_2d(settle_early=True, precision=precision))
    np.testing.assert_allclose(res.distance, theirs, rtol=0.15)


bodies = arrays(np.uint8, st.tuples(st.integers(1, 4), st.integers(1, 4), st.integers(1, 4)),
                elements=st.integers(0, 4))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(bodies, min_size=1, max_size=4))
def test_random_bodies_never_crash_or_produce_nan(ms):
    res = simulate(ms, SimConfig.paper_3d(sim_time=0.03, settle_time=0.01))
    for arr in (res.distance, res.fitness, res.dt):
        assert np.isfinite(arr).all()
    assert not res.diverged.any()
    assert res.voxels.tolist() == [int(np.count_nonzero(m)) for m in ms]


def test_fidelity_figures_are_spearman_and_top_half_median_error():
    from softregen.sim.reference import fidelity

    theirs = np.array([1.0, 2.0, 3.0, 4.0])
    ours = np.array([1.5, 2.2, 2.7, 4.0])  # same ranks; top half errors 10 %, 0 %
    f = fidelity(ours, theirs)
    assert f["spearman"] == pytest.approx(1.0)
    assert f["median_rel_err"] == pytest.approx(0.05) and f["n_top"] == 2
    assert fidelity(ours[::-1], theirs)["spearman"] == pytest.approx(-1.0)


def test_compare_runs_a_reference_file_as_one_batch():
    from softregen.sim.reference import TARGETS, compare

    out = compare("2d_legged", limit=2, sim_time=0.05, settle_time=0.01)
    assert out["robots"] == 2 and len(out["per_robot"]) == 2 and out["diverged"] == 0
    assert {"spearman", "median_rel_err", "pass", "wall_s"} <= set(out) and out["precision"] == "f64"
    assert set(TARGETS) == {"f64", "f32"} and TARGETS["f32"] == (0.99, 0.01)  # the fast engine's bar is higher
