"""Damage: the six cuts, sphere and random damage, on morphologies and NCA states."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from softregen import damage


@pytest.mark.parametrize("side,axis,low", [("left", 2, True), ("right", 2, False), ("bottom", 0, True),
                                           ("top", 0, False), ("front", 1, True), ("back", 1, False)])
def test_cut_removes_three_of_seven_columns_along_its_axis(side, axis, low):
    mask = damage.cut_mask((7, 7, 7), side)
    assert mask.sum() == 3 * 49
    removed = np.flatnonzero(mask.any(axis=tuple(a for a in range(3) if a != axis)))
    assert removed.tolist() == ([0, 1, 2] if low else [4, 5, 6])


def test_opposite_cuts_are_mirror_images_and_leave_the_middle():
    for a, b, axis in [("left", "right", 2), ("bottom", "top", 0), ("front", "back", 1)]:
        ma, mb = damage.cut_mask((7, 7, 7), a), damage.cut_mask((7, 7, 7), b)
        assert np.array_equal(np.flip(ma, axis), mb)
        assert not (ma | mb).take(3, axis=axis).any()


def test_cut_on_non_cubic_grid_and_bad_inputs():
    assert damage.cut_mask((3, 5, 9), "right").sum() == 3 * 5 * 3
    with pytest.raises(ValueError, match="unknown cut"):
        damage.cut_mask((7, 7, 7), "middle")
    with pytest.raises(ValueError, match="width"):
        damage.cut_mask((2, 7, 7), "top")
    with pytest.raises(ValueError, match="choose one of"):
        damage.mask_for("diagonal", (7, 7, 7))


def test_sphere_mask_counts_cells_within_radius():
    m = damage.sphere_mask((9, 9, 9), (4, 4, 4), 1.0)
    assert m.sum() == 7  # centre and its 6 face neighbours
    m3 = damage.sphere_mask((9, 9, 9), (4, 4, 4), 3.0)
    z, y, x = np.nonzero(m3)
    assert ((z - 4) ** 2 + (y - 4) ** 2 + (x - 4) ** 2 <= 9).all() and m3.sum() == 123
    corner = damage.sphere_mask((7, 7, 7), (0, 0, 0), 3.0)
    octant = sum(1 for a in range(4) for b in range(4) for c in range(4) if a * a + b * b + c * c <= 9)
    assert corner.sum() == octant  # clipped by the grid
    assert not corner[6, 6, 6]


def test_random_mask_removes_the_requested_share_of_voxels(rng):
    m = np.zeros((4, 4, 4), np.uint8)
    m[:2] = 3
    mask = damage.random_mask(m, 0.25, rng)
    assert mask.sum() == 8 and (m[mask] != 0).all()
    with pytest.raises(ValueError):
        damage.random_mask(m, 1.5, rng)


def test_apply_to_morphology_and_state_agree():
    m = np.full((7, 7, 7), 2, np.uint8)
    mask = damage.cut_mask(m.shape, "left")
    dm = damage.apply(m, mask)
    assert (dm[mask] == 0).all() and (dm[~mask] == 2).all() and (m == 2).all()  # input untouched
    state = torch.randn(2, 7, 7, 7, 16)
    ds = damage.apply(state, mask)
    expected = torch.zeros(16)
    expected[0] = 1
    assert torch.equal(ds[:, torch.from_numpy(mask)], expected.expand(2, int(mask.sum()), 16))
    assert torch.equal(ds[:, torch.from_numpy(~mask)], state[:, torch.from_numpy(~mask)])
    dn = damage.apply(state.numpy(), mask)
    assert np.array_equal(dn, ds.numpy())


def test_apply_rejects_mismatched_shapes():
    with pytest.raises(ValueError, match="does not match"):
        damage.apply(np.zeros((5, 5, 5), np.uint8), np.zeros((7, 7, 7), bool))
    with pytest.raises(ValueError, match="does not match"):
        damage.apply(torch.zeros(1, 5, 5, 5, 16), np.zeros((7, 7, 7), bool))
