"""softregen.walk_regrow and `softregen walk-regrow`: a robot cut in mid-stride regrows as it walks."""

import json

import numpy as np
import pytest

from softregen import train
from softregen.cli import main
from softregen.nca import load_model
from softregen.walk_regrow import WalkRegrowConfig, body_piece, fall_time, recovery_time, tilt, walk_regrow


@pytest.fixture(scope="module")
def model_path(tmp_path_factory):
    return train.tiny_run(tmp_path_factory.mktemp("walk_regrow")) / "model.pt"


def test_body_piece_keeps_the_piece_that_walks():
    grid = np.zeros((1, 1, 7), np.uint8)
    grid[0, 0, [0, 1, 3, 4, 5]] = 1  # two pieces: 2 voxels and 3
    walking = np.zeros_like(grid)
    walking[0, 0, [0, 1, 2]] = 1  # the body that walked held the small piece
    assert body_piece(grid, walking)[0, 0].tolist() == [1, 1, 0, 0, 0, 0, 0]
    assert body_piece(grid, np.zeros_like(grid))[0, 0].tolist() == [0, 0, 0, 1, 1, 1, 0]  # none in common: largest


def test_recovery_time_is_when_the_speed_comes_back_for_good():
    speed = np.array([1.0, 1.0, 1.5, 0.2, 0.95, 0.9, 1.0])  # flails after the cut (1.5), drops, comes back
    assert recovery_time(speed, 1.0, start=2, window=1, share=0.9) == 4
    assert recovery_time(speed, 1.0, start=2, window=2, share=0.9) == 5  # means 0.85, 0.575, 0.925, 0.95
    assert recovery_time(speed[:4], 1.0, start=2, window=1, share=0.9) is None  # ends below
    assert recovery_time(np.ones(6), 1.0, start=2, window=2, share=0.9) == 3  # never dropped


def test_fall_time_is_the_first_cycle_tilted_past_the_bound():
    tilts = [5.0, 6.0, 5.0, 30.0, 70.0, 88.0]
    # the damage at the end of cycle 1 (t = 2 cycles); cycle 4, the first 45 degrees off, ends 3 cycles later
    assert fall_time(tilts, 5.0, damage_cycle=2, cycle_s=0.025) == pytest.approx(0.075)
    assert fall_time(tilts[:4], 5.0, damage_cycle=2, cycle_s=0.025) is None


def test_tilt_of_a_body_on_its_side():
    upright = np.tile([1.0, 0, 0, 0], (4, 1))
    on_side = np.tile([np.cos(np.pi / 4), np.sin(np.pi / 4), 0, 0], (4, 1))  # 90 degrees about x
    assert tilt(upright) == pytest.approx(0.0, abs=1e-9)
    assert tilt(on_side) == pytest.approx(90.0)


def test_walk_regrow_is_deterministic_and_consistent(model_path):
    model, payload = load_model(model_path)
    cfg = WalkRegrowConfig.tiny()
    a = walk_regrow(model, payload, ["left", "sphere:2"], cfg)
    b = walk_regrow(model, payload, ["left", "sphere:2"], cfg)
    for ra, rb in zip(a["robots"], b["robots"]):
        assert ra["speed"] == rb["speed"] and ra["similarity"] == rb["similarity"]
    for r in a["robots"]:
        assert len(r["speed"]) == a["cycles"] == len(r["tilt"])
        # the first record is the body right after the damage, then one per NCA step
        assert len(r["similarity"]) == 1 + (a["cycles"] - a["damage_cycle"]) * cfg.nca_per_cycle
        assert r["similarity"][0] == pytest.approx(r["similarity_damaged"])
        assert 0 < r["removed_share"] < 1
        assert r["edits"]["max_link_strain"] <= 0.15


def test_the_command_reports_speeds_and_writes_its_views(model_path, tmp_path):
    import contextlib
    import io

    gif, html = tmp_path / "walk.gif", tmp_path / "walk.html"

    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["walk-regrow", str(model_path.parent), "--damage", "left", "--tiny", "--json", "--gif", str(gif),
                   "--out", str(html)])
    assert rc == 0
    res = json.loads(buf.getvalue())
    assert [r["damage"] for r in res["robots"]] == ["left"]
    assert gif.stat().st_size > 1000 and html.stat().st_size > 1000
    assert "frames" not in res


@pytest.mark.parametrize("argv, message", [
    (["--damage", "repeat:2:left"], "one damage"),
    (["--damage", "left", "--gif", "x.png"], "must end in .gif"),
    (["--damage", "left", "--at", "0.05"], "must be > 0.1"),
])
def test_the_command_refuses_in_one_line(model_path, argv, message, capsys):
    assert main(["walk-regrow", str(model_path), "--tiny", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
