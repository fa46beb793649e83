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


# --- the damage grammar (issue 28) -------------------------------------------------------------

def _blob():
    m = np.zeros((7, 7, 7), np.uint8)
    m[1:6, 1:6, 1:6] = 3
    m[0, 3, 3] = 1
    return m


@pytest.mark.parametrize("spec", ["left", "sphere", "sphere:2", "sphere:2.5@3,3,3", "random:0.3", "chunk:0.5", "ball:0.4",
                                  "cut:top:2", "repeat:10:sphere:3", "repeat:2:chunk:0.25"])
def test_a_parsed_damage_names_itself_back(spec):
    d = damage.parse(spec)
    assert str(d) == spec and damage.parse(str(d)) == d


@pytest.mark.parametrize("spec,words", [
    ("random:1", "fraction must be in (0, 1)"), ("chunk:0", "fraction must be in (0, 1)"),
    ("random:-0.2", "fraction"), ("sphere:0.5", "radius must be >= 1"), ("sphere:nan", "finite"),
    ("cut:middle:3", "unknown side 'middle'"), ("cut:left:0", "width must be >= 1"),
    ("cut:left:x", "width must be an integer"), ("repeat:0:left", "rounds must be >= 1"),
    ("repeat:2:repeat:2:left", "cannot nest"), ("repeat:3", "needs a kind"), ("blob", "unknown damage"),
    ("sphere:2@1,2", "z,y,x"), ("random:abc", "must be a number"), ("", "non-empty")])
def test_malformed_or_impossible_damage_is_a_one_line_error(spec, words):
    with pytest.raises(damage.DamageError) as e:
        damage.parse(spec)
    assert words in str(e.value) and "\n" not in str(e.value)


def test_damage_that_does_not_fit_the_grid_is_an_error_at_mask_time():
    with pytest.raises(damage.DamageError, match="outside the 7x7x7 grid"):
        damage.parse("sphere:2@9,0,0").mask(_blob())
    with pytest.raises(damage.DamageError, match="exceeds the 7 layers"):
        damage.parse("cut:top:8").mask(_blob())
    with pytest.raises(damage.DamageError, match="needs an rng"):
        damage.parse("random:0.5").mask(_blob())
    with pytest.raises(damage.DamageError, match="take each round's mask"):
        damage.parse("repeat:2:left").mask(_blob())


def test_bare_names_are_the_paper_damages():
    rng_a, rng_b = np.random.default_rng(4), np.random.default_rng(4)
    assert np.array_equal(damage.parse("sphere").mask(_blob(), rng_a), damage.mask_for("sphere", (7, 7, 7), rng=rng_b))
    assert np.array_equal(damage.parse("front").mask(_blob()), damage.cut_mask((7, 7, 7), "front"))
    assert np.array_equal(damage.parse("cut:front:2").mask(_blob()), damage.cut_mask((7, 7, 7), "front", 2))


def test_named_masks_are_seeded_and_hit_the_body():
    body = _blob()
    for spec in ("sphere:1.5", "random:0.4", "chunk:0.4"):
        d = damage.parse(spec)
        a, b = d.mask(body, np.random.default_rng(3)), d.mask(body, np.random.default_rng(3))
        assert np.array_equal(a, b) and (a & (body > 0)).any()
        c = d.mask(body, np.random.default_rng(5))
        assert not np.array_equal(a, c)
    ball = damage.parse("sphere:1@0,3,3").mask(body)
    assert ball.sum() == 6 and ball[0, 3, 3] and ball[1, 3, 3]  # centre and 5 neighbours: the floor clips one


def test_chunk_is_one_connected_region_of_the_asked_share():
    from scipy import ndimage

    body = _blob()
    n = int((body > 0).sum())
    for seed in range(5):
        m = damage.chunk_mask(body, 0.3, np.random.default_rng(seed))
        assert m.sum() == round(0.3 * n) and not (m & (body == 0)).any()
        assert ndimage.label(m)[1] == 1  # face-connected (scipy's default structure)


def test_chunk_of_a_body_in_pieces_goes_on_in_another_piece():
    body = np.zeros((3, 3, 9), np.uint8)
    body[1, 1, :2] = 2
    body[1, 1, 6:] = 2
    for seed in range(4):
        m = damage.chunk_mask(body, 0.8, np.random.default_rng(seed))  # 4 of 5 voxels, pieces of 2 and 3
        assert m.sum() == 4 and not (m & (body == 0)).any() and m[1, 1, :2].any() and m[1, 1, 6:].any()


def test_sphere_for_fraction_removes_about_the_fraction():
    body = _blob()
    n = int((body > 0).sum())
    rng = np.random.default_rng(1)
    for f in (0.1, 0.5, 0.9):
        got = []
        for _ in range(20):
            mask, r = damage.sphere_for_fraction(body, f, rng)
            # the mask is the ball of its radius around some body voxel
            got.append((mask & (body > 0)).sum() / n)
            assert r >= 0 and mask.sum() >= 1
        assert abs(np.mean(got) - f) < 0.05


def test_removes_everything_and_batched_damage():
    body = _blob()
    assert damage.removes_everything(body, damage.parse("sphere:12@3,3,3").mask(body))
    assert not damage.removes_everything(body, damage.parse("left").mask(body))
    states = torch.randn(3, 7, 7, 7, 16)
    masks = np.stack([damage.cut_mask((7, 7, 7), s) for s in ("left", "top", "back")])
    out = damage.apply_batch(states, masks)
    for i in range(3):
        assert torch.equal(out[i], damage.apply(states[i], masks[i]))
    with pytest.raises(ValueError, match="do not match"):
        damage.apply_batch(states, masks[:2])
