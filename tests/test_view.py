"""The interactive 3D view (softregen.view, `softregen view`) and the surface mesh it draws.

The browser tests open the written HTML in headless Chromium, as a person would in a browser:
the paper's cell colours must be on the screenshot, and two screenshots at different moments of
the animation must differ. Without Chromium they are skipped with the command that installs it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from softregen import render, view
from softregen.cli import main
from softregen.materials import colour_table

ROOT = Path(__file__).resolve().parents[1]
INSTALL = "make browser  (apt-get update && apt-get install -y chromium)"


def four_material_body() -> np.ndarray:
    """A 3x4x4 body: soft floor layer, bone and muscle above, counter-phase muscle on top."""
    m = np.zeros((3, 4, 4), np.uint8)
    m[0] = 1
    m[1, :, :2] = 2
    m[1, :, 2:] = 3
    m[2, 1:3, 1:3] = 4
    return m


def centres(m) -> np.ndarray:
    return np.argwhere(m > 0)[:, ::-1] + 0.5


def sliding(m, frames: int = 40, step: float = 0.25):
    """A made-up trajectory: the body slides along x and bobs (no simulator needed)."""
    c = centres(m)
    pos = np.stack([c + [step * f, 0.0, 0.1 * np.sin(f)] for f in range(frames)])
    return pos, np.linspace(0.0, 0.4, frames)


def rotation(ax, ay, az) -> np.ndarray:
    cx, sx, cy, sy, cz, sz = np.cos(ax), np.sin(ax), np.cos(ay), np.sin(ay), np.cos(az), np.sin(az)
    rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return rz @ ry @ rx


# --- the surface mesh -------------------------------------------------------------------------

@pytest.mark.parametrize("shape", [(1, 1, 1), (1, 1, 2), (3, 3, 3), (2, 3, 4)])
def test_a_box_has_only_its_outer_faces_and_a_closed_skin(shape):
    m = np.ones(shape, np.uint8)
    mesh = render.surface_mesh(m)
    z, y, x = shape
    assert len(mesh.quads) == 2 * (x * y + y * z + x * z)
    # a closed quad skin of a box: V - E + F = 2 with E = 2F
    assert mesh.vertices.shape[1] - 2 * len(mesh.quads) + len(mesh.quads) == 2
    assert mesh.vertices.shape[0] == 1
    np.testing.assert_array_equal(mesh.vertices[0].min(0), [0, 0, 0])
    np.testing.assert_array_equal(mesh.vertices[0].max(0), [x, y, z])


def test_faces_carry_their_voxels_cell_types():
    m = four_material_body()
    mesh = render.surface_mesh(m)
    assert set(np.unique(mesh.cell_type)) == {1, 2, 3, 4}
    assert len(mesh.triangles) == 2 * len(mesh.quads) == len(mesh.triangle_type)
    # the counter-phase block on top shows its 4 sides and its top (4 + 4 + 8 + ... faces)
    assert (mesh.cell_type == 4).sum() == 4 + 8  # top 4 faces, 8 side faces; its bottom is covered


@pytest.mark.parametrize("angles", [(0.3, -0.5, 1.2), (np.pi / 2, 0.0, 0.0), (2.0, 1.0, -2.5)])
def test_a_rigidly_moved_body_keeps_its_shape(angles):
    m = four_material_body()
    rest = render.surface_mesh(m).vertices[0]
    r = rotation(*angles)
    shift = np.array([3.0, -2.0, 5.0])
    pos = (centres(m) @ r.T + shift)[None]
    moved = render.surface_mesh(m, pos).vertices[0]
    np.testing.assert_allclose(moved, rest @ r.T + shift, atol=1e-3)
    rots = render.voxel_rotations(np.argwhere(m > 0)[:, ::-1], pos, regularise=0.0)
    np.testing.assert_allclose(rots[0], np.broadcast_to(r, rots[0].shape), atol=1e-6)


def test_an_uneven_squeeze_moves_shared_corners_between_their_voxels():
    m = np.ones((1, 1, 2), np.uint8)  # two voxels side by side along x
    pos = centres(m)[None].copy()
    pos[0, 1, 0] += 0.5  # the right voxel moves away by half a voxel
    v = render.surface_mesh(m, pos, rotate=False).vertices[0]
    assert np.isclose(v[:, 0].min(), 0.0) and np.isclose(v[:, 0].max(), 2.5)
    middle = v[(v[:, 0] > 0.1) & (v[:, 0] < 2.4), 0]
    np.testing.assert_allclose(middle, 1.25)  # the shared face sits halfway between the estimates


def test_surface_mesh_rejects_positions_of_another_body():
    with pytest.raises(ValueError, match="pos must be"):
        render.surface_mesh(four_material_body(), np.zeros((2, 5, 3)))


# --- frames, distance, figures ------------------------------------------------------------------

@pytest.mark.parametrize("n,max_frames,settle", [(10, 50, 0.0), (500, 60, 0.2), (1000, 150, 1.0), (7, 2, 0.0)])
def test_pick_frames_thins_evenly_and_keeps_both_ends(n, max_frames, settle):
    t = np.linspace(0, 1.25, n)
    idx = view.pick_frames(t, max_frames, settle_time=settle)
    assert idx[0] == 0 and idx[-1] == n - 1
    assert np.all(np.diff(idx) > 0)
    assert len(idx) <= max(max_frames, 2) + 2
    if n > max_frames and settle > 0:
        assert (t[idx] < settle).sum() <= 10  # few frames spent on the settling


@pytest.mark.parametrize("run", ["3d_ff_p100_g300_s0", "2d_ff_p300_g500_s0"])
def test_distance_per_frame_ends_at_the_simulators_distance(run):
    path = ROOT / "data" / "evolution" / run / "best_trajectory.npz"
    if not path.exists():
        pytest.skip(f"{path} not cached")
    tr = view.load_trajectory(path)
    d = view.travelled(tr["t"], tr["pos"], tr["settle_time"])
    assert d[0] == 0.0
    assert d[-1] == pytest.approx(float(tr["distance"]), rel=1e-3)


def test_locomotion_figure_animates_the_body_in_the_papers_colours():
    m = four_material_body()
    pos, t = sliding(m, frames=300)
    fig = view.locomotion_figure(m, pos, t, settle_time=0.1, max_frames=60)
    assert 2 <= len(fig.frames) <= 62
    body = fig.data[0]
    paper = {f"rgb({r},{g},{b})" for r, g, b in np.round(colour_table()[1:] * 255).astype(int)}
    assert paper <= set(body.facecolor)
    first, last = (np.asarray(f.data[0].x) for f in (fig.frames[0], fig.frames[-1]))
    assert last.mean() - first.mean() == pytest.approx(0.25 * 299, rel=1e-3)  # the body slid
    k = np.searchsorted(t, 0.1, side="right") - 1  # the last frame before the muscles start
    assert f"distance {0.25 * (299 - k):.2f} voxel lengths" in fig.frames[-1].layout.title.text
    assert "settling" in fig.frames[0].layout.title.text
    # the camera follows: each frame's x window is centred on the body
    win = fig.frames[-1].layout.scene.xaxis.range
    assert win[0] < last.mean() < win[1]


def test_regrowth_history_ends_on_the_body_regrow_reports():
    from softregen import train
    from softregen.nca import NCA, NCAConfig

    model = NCA(NCAConfig.released(), seed=3)
    target = train.tiny_body()
    states, labels, ticks = view.regrowth_history(model, target, "left", grow_steps=6, regrow_steps=5,
                                                  seed=2, every=2)
    ref = train.regrow_once(model, target, "left", grow_steps=6, regrow_steps=5, seed=2)
    assert ticks == ["g0", "g2", "g4", "g6", "cut", "r2", "r4", "r5"]
    np.testing.assert_array_equal(states[3], ref["grown"])
    np.testing.assert_array_equal(states[4], ref["damaged"])
    np.testing.assert_array_equal(states[-1], ref["regrown"])
    assert labels[-1].endswith(f"similarity {ref['similarity']:.3f}")
    fig = view.regrowth_figure(states, labels, ticks=ticks)
    assert len(fig.frames) == len(states)


def test_the_html_file_needs_no_network(tmp_path):
    out = view.write_html(view.body_figure(four_material_body()), tmp_path / "body.html")
    html = out.read_text()
    assert "<script src=" not in html and "<link" not in html  # nothing loaded from elsewhere
    assert "Plotly.newPlot" in html and len(html) > 1_000_000  # plotly.js itself is inside


# --- GIFs ----------------------------------------------------------------------------------------

def gif_frames(path) -> list[np.ndarray]:
    from PIL import Image, ImageSequence

    with Image.open(path) as im:
        return [np.asarray(f.convert("RGB")).astype(float) for f in ImageSequence.Iterator(im)]


def test_locomotion_gif_shows_the_colours_and_the_body_moving(tmp_path):
    m = four_material_body()
    m[0] = 3  # no soft voxel
    pos, t = sliding(m, frames=30, step=0.1)
    render.locomotion_gif(tmp_path / "walk.gif", m, pos, t, settle_time=0.1, max_frames=8, title="test")
    frames = gif_frames(tmp_path / "walk.gif")
    assert 2 <= len(frames) <= 10
    for k in (2, 3, 4):
        assert pixels_of(frames[0], k) > 50, f"cell type {k}'s colour is missing"
    assert pixels_of(frames[0], 1) < 10
    assert (np.abs(frames[0] - frames[-1]).max(axis=2) > 30).sum() > 200  # it moved (and the caption changed)


def test_regrowth_gif_holds_the_first_the_cut_and_the_last_frame(tmp_path):
    m = four_material_body()
    cut = m.copy()
    cut[:, :, :2] = 0
    states, labels = [m, cut, m], ["grown", "left damage", "regrown"]
    render.regrowth_gif(tmp_path / "r.gif", states, labels, hold=3, fps=6)
    frames = gif_frames(tmp_path / "r.gif")
    from PIL import Image, ImageSequence

    with Image.open(tmp_path / "r.gif") as im:
        durations = [f.info["duration"] for f in ImageSequence.Iterator(im)]
    # 3 x 3 frames at 6 per second; the GIF writer merges repeated frames into longer ones
    assert len(frames) == 3 and sum(durations) == pytest.approx(9 * 1000 / 6, abs=3)
    assert (np.abs(frames[0] - frames[1]).max(axis=2) > 30).sum() > 200  # the cut shows
    with pytest.raises(ValueError, match="labels"):
        render.regrowth_gif(tmp_path / "x.gif", states, labels[:2])


# --- the command ---------------------------------------------------------------------------------

def test_view_writes_a_body_and_a_cached_trajectory(tmp_path, capsys):
    body = tmp_path / "body.npy"
    np.save(body, four_material_body())
    assert main(["view", str(body), "--out", str(tmp_path / "b.html"), "--quiet"]) == 0
    assert (tmp_path / "b.html").stat().st_size > 1_000_000
    tr = tmp_path / "walk.npz"
    pos, t = sliding(four_material_body())
    np.savez(tr, t=t, pos=pos, morphology=four_material_body(), settle_time=0.1)
    assert main(["view", str(tr), "--out", str(tmp_path / "w.html"), "--max-frames", "20", "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "20 frames" in out and "distance 7.50 voxel lengths" in out  # frames 9 to 39, 0.25 apart


def test_view_of_a_model_shows_regrowth(tmp_path, capsys):
    from softregen import train
    from softregen.nca import NCA, NCAConfig, save_model

    path = tmp_path / "model.pt"
    save_model(NCA(NCAConfig.released(), seed=0), path, target=train.tiny_body(), target_name="tiny")
    assert main(["view", str(path), "--damage", "top", "--grow-steps", "4", "--steps", "4", "--every", "2",
                 "--out", str(tmp_path / "r.html"), "--quiet"]) == 0
    assert "6 frames" in capsys.readouterr().out  # g0 g2 g4, cut, r2 r4


def test_progress_shows_on_stderr_and_quiet_silences_it(tmp_path, capsys):
    np.save(tmp_path / "body.npy", four_material_body())
    base = ["view", str(tmp_path / "body.npy"), "--out", str(tmp_path / "b.html")]
    assert main(base) == 0
    assert "stages" in capsys.readouterr().err
    assert main(base + ["--quiet"]) == 0
    assert capsys.readouterr().err == ""
    sim = ["simulate", str(tmp_path / "body.npy"), str(tmp_path / "body.npy"), "--sim-time", "0.002", "--json"]
    assert main(sim) == 0
    assert "2/2" in capsys.readouterr().err
    assert main(sim + ["--quiet"]) == 0
    assert capsys.readouterr().err == ""


@pytest.mark.parametrize("argv,message", [
    (["view", "nothing.npy", "--out", "x.html"], "no such file"),
    (["view", "BODY", "--out", "x.png"], "name it *.html"),
    (["view", "BODY", "--damage", "left", "--out", "x.html"], "--damage needs a model.pt"),
    (["view", "model.pt", "--simulate", "--out", "x.html"], "--simulate takes a body"),
    (["view", "BODY", "--max-frames", "1", "--out", "x.html"], "--max-frames: must be >= 2"),
    (["view", "EMPTY", "--out", "x.html"], "no voxels"),
    (["view", "BAD.npz", "--out", "x.html"], "not a trajectory"),
    (["view", "missing.pt", "--out", "x.html"], "missing.pt"),
])
def test_view_reports_bad_input_in_one_line(argv, message, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    np.save("body.npy", four_material_body())
    np.save("empty.npy", np.zeros((2, 2, 2), np.uint8))
    np.savez("bad.npz", x=np.zeros(3))
    names = {"BODY": "body.npy", "EMPTY": "empty.npy", "BAD.npz": "bad.npz"}
    assert main([names.get(a, a) for a in argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("softregen view: error:") and message in err
    assert len(err.splitlines()) == 1


# --- in a real browser ------------------------------------------------------------------------------

def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip(f"no Chromium for the browser test; install it with: {INSTALL}")


def screenshot(html: Path, fragment: str, out: Path, *, ms: int = 2000, size=(800, 600)) -> np.ndarray:
    """Open ``html#fragment`` in headless Chromium for ``ms`` ms of virtual time; the RGB pixels."""
    from PIL import Image

    with tempfile.TemporaryDirectory() as profile:  # a fresh profile: parallel runs never share one
        cmd = [chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
               "--hide-scrollbars", f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
               f"--virtual-time-budget={ms}", f"--screenshot={out}", f"{html.resolve().as_uri()}#{fragment}"]
        subprocess.run(cmd, check=True, capture_output=True, timeout=300, env={**os.environ, "HOME": profile})
    assert out.exists(), f"chromium wrote no screenshot: {' '.join(cmd)}"
    return np.asarray(Image.open(out).convert("RGB")).astype(float)


def pixels_of(img: np.ndarray, type_id: int) -> int:
    """Pixels of the paper's colour of ``type_id`` under any shading (same RGB direction)."""
    c = colour_table()[type_id] * 255
    px = img.reshape(-1, 3)
    norm = np.linalg.norm(px, axis=1)
    cos = px @ c / (np.maximum(norm, 1e-9) * np.linalg.norm(c))
    return int(((cos > 0.998) & (norm > 60)).sum())


@pytest.mark.slow
def test_the_browser_shows_the_papers_colours_and_the_animation_moves(tmp_path):
    chromium()
    m = four_material_body()
    m[0] = 3  # no soft passive voxel: its light blue must not appear
    pos, t = sliding(m)
    html = view.write_html(view.locomotion_figure(m, pos, t, settle_time=0.1, title="test"), tmp_path / "a.html")
    first = screenshot(html, "frame=0", tmp_path / "first.png")
    last = screenshot(html, f"frame={len(t) - 1}", tmp_path / "last.png")
    for img in (first, last):
        for k in (2, 3, 4):
            assert pixels_of(img, k) > 200, f"{k}: the colour of cell type {k} is not on the screenshot"
        assert pixels_of(img, 1) < 20  # light blue is absent, as the body has no soft voxel
    changed = np.abs(first - last).max(axis=2) > 30
    assert changed.sum() > 2000  # the body moved and the caption changed
    # played, not jumped to: with #autoplay=12 the page plays frames 0 to 12 itself and stops
    # (an animation still running when the time budget ends can stall headless Chromium on a
    # busy machine; a budget far below a second can too)
    played = screenshot(html, "autoplay=12", tmp_path / "played.png", ms=3000)
    moved = np.abs(first - played).max(axis=2) > 30
    assert moved[60:400].sum() > 2000  # in the picture of the body, not only in the caption
