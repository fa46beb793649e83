"""Interactive 3D views of soft robots: a body, its simulated gait, its regrowth after damage.

Each view is a plotly figure of the body's skin (``render.surface_mesh``) in the paper's cell
colours, which a browser can rotate and zoom; an animated view adds play/pause buttons and a
time slider. ``write_html`` saves one self-contained file (plotly.js embedded, no network
needed). Opening that file with ``#autoplay`` at the end of its address plays the animation at
once (``#autoplay=N``: frames 0 to N, then it stops), and ``#frame=N`` shows frame N (used by
the browser test; a person just presses play).

This module draws; it neither simulates nor grows. ``softregen view`` (cli.py) runs the
simulator or the NCA and hands the recorded frames here.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from .materials import colour_table
from .render import pick_frames, surface_mesh, travelled  # noqa: F401 (part of this module's API)

FRAME_MS = 60  # playback: milliseconds per frame
FLOOR_COLOURS = ("rgb(150,150,150)", "rgb(200,200,200)")  # the floor's checkerboard, one voxel per square
LIGHTING = dict(ambient=0.65, diffuse=0.55, specular=0.05, roughness=0.9, fresnel=0.05)


def _go():
    import plotly.graph_objects as go

    return go


def _rgb(types) -> list[str]:
    """plotly colour strings of cell type ids, in the paper's colours."""
    table = np.round(colour_table() * 255).astype(int)
    return [f"rgb({r},{g},{b})" for r, g, b in table[np.asarray(types, dtype=int)]]


def _mesh_data(mesh, frame: int = 0, *, topology: bool = True) -> dict:
    """Mesh3d properties of one frame of a ``SurfaceMesh`` (its vertices; with ``topology`` its
    triangles and their colours too)."""
    v = mesh.vertices[frame]
    d = dict(x=v[:, 0], y=v[:, 1], z=v[:, 2])
    if topology:
        tri = mesh.triangles
        d.update(i=tri[:, 0], j=tri[:, 1], k=tri[:, 2], facecolor=_rgb(mesh.triangle_type))
    return d


def _body_trace(mesh, frame: int = 0):
    return _go().Mesh3d(**_mesh_data(mesh, frame), flatshading=True, lighting=LIGHTING, name="body",
                        hoverinfo="skip", showscale=False)


def _floor_trace(x0: float, x1: float, y0: float, y1: float):
    """A checkerboard floor at z = 0 over [x0, x1] x [y0, y1], in whole voxel squares."""
    xs = np.arange(np.floor(x0), np.ceil(x1))
    ys = np.arange(np.floor(y0), np.ceil(y1))
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    gx, gy = gx.ravel(), gy.ravel()
    n = len(gx)
    corners = np.stack([np.stack([gx, gy]), np.stack([gx + 1, gy]), np.stack([gx + 1, gy + 1]),
                        np.stack([gx, gy + 1])], axis=1).transpose(2, 1, 0)  # (n, 4, 2)
    xy = corners.reshape(-1, 2)
    base = 4 * np.arange(n)
    tri_i = np.concatenate([base, base])
    tri_j = np.concatenate([base + 1, base + 2])
    tri_k = np.concatenate([base + 2, base + 3])
    shade = ((gx + gy) % 2).astype(int)
    colours = np.array(FLOOR_COLOURS)[np.concatenate([shade, shade])]
    return _go().Mesh3d(x=xy[:, 0], y=xy[:, 1], z=np.full(len(xy), -0.01), i=tri_i, j=tri_j, k=tri_k,
                        facecolor=list(colours), flatshading=True, hoverinfo="skip", name="floor",
                        lighting=dict(ambient=1.0, diffuse=0.0, specular=0.0))


def _scene(lo, hi, eye=(0.9, -1.6, 0.8)) -> dict:
    """A scene whose axes span [lo, hi] at equal scale (cubes look like cubes)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    span = hi - lo
    ratio = span / span.max()
    axis = dict(showbackground=False, showgrid=False, zeroline=False, showticklabels=False, title="")
    return dict(xaxis=dict(range=[lo[0], hi[0]], **axis), yaxis=dict(range=[lo[1], hi[1]], **axis),
                zaxis=dict(range=[lo[2], hi[2]], **axis), aspectmode="manual",
                aspectratio=dict(x=ratio[0], y=ratio[1], z=ratio[2]),
                camera=dict(eye=dict(x=eye[0], y=eye[1], z=eye[2])), domain=dict(x=[0, 1], y=[0.14, 1]))


def _layout(title: str, scene: dict, **extra) -> dict:
    return dict(title=dict(text=title, x=0.02, font=dict(size=14)), scene=scene, uirevision="keep",
                margin=dict(l=0, r=0, t=40, b=0), paper_bgcolor="white", showlegend=False, **extra)


def _controls(names: list[str], labels: list[str], frame_ms: int) -> dict:
    """Play/pause buttons and a slider over the frames ``names``."""
    still = dict(mode="immediate", frame=dict(duration=0, redraw=True), transition=dict(duration=0))
    play = dict(frame=dict(duration=frame_ms, redraw=True), fromcurrent=True, transition=dict(duration=0))
    pause = dict(mode="immediate", frame=dict(duration=0, redraw=False), transition=dict(duration=0))
    buttons = [dict(label="play", method="animate", args=[None, play]),
               dict(label="pause", method="animate", args=[[None], pause])]
    steps = [dict(method="animate", label=lab, args=[[n], still]) for n, lab in zip(names, labels)]
    return dict(
        updatemenus=[dict(type="buttons", direction="left", buttons=buttons, x=0.02, y=0.02,
                          xanchor="left", yanchor="bottom", pad=dict(r=8, t=8), showactive=False)],
        sliders=[dict(steps=steps, active=0, x=0.2, len=0.78, y=0.02, yanchor="bottom",
                      currentvalue=dict(prefix="", visible=True, font=dict(size=12)), pad=dict(t=8),
                      transition=dict(duration=0))])


def body_figure(morphology, *, title: str | None = None):
    """The body ``m[z, y, x]`` at rest, on the floor, to turn around and zoom."""
    mesh = surface_mesh(morphology)
    shape_xyz = np.asarray(np.shape(morphology)[::-1], float)
    lo, hi = np.array([-1.0, -1.0, -0.05]), shape_xyz + [1.0, 1.0, 0.5]
    fig = _go().Figure(data=[_body_trace(mesh), _floor_trace(lo[0], hi[0], lo[1], hi[1])])
    n = int((np.asarray(morphology) > 0).sum())
    fig.update_layout(**_layout(title or f"{n} voxels", _scene(lo, hi)))
    return fig


def gallery_figure(bodies, titles=None, *, height: int = 380):
    """Bodies side by side, each in its own scene to turn around and zoom on its own."""
    from plotly.subplots import make_subplots

    bodies = [np.asarray(b) for b in bodies]
    if not bodies:
        raise ValueError("gallery_figure needs at least one body")
    titles = list(titles) if titles is not None else [f"{int((b > 0).sum())} voxels" for b in bodies]
    if len(titles) != len(bodies):
        raise ValueError(f"{len(bodies)} bodies but {len(titles)} titles")
    n = len(bodies)
    fig = make_subplots(rows=1, cols=n, specs=[[{"type": "scene"}] * n], subplot_titles=titles,
                        horizontal_spacing=0.01)
    layout = {}
    for k, body in enumerate(bodies):
        shape_xyz = np.asarray(body.shape[::-1], float)
        lo, hi = np.array([-1.0, -1.0, -0.05]), shape_xyz + [1.0, 1.0, 0.5]
        fig.add_trace(_body_trace(surface_mesh(body)), row=1, col=k + 1)
        fig.add_trace(_floor_trace(lo[0], hi[0], lo[1], hi[1]), row=1, col=k + 1)
        scene = _scene(lo, hi, eye=(1.05, -1.85, 0.95))  # narrow panels: a step further back
        scene.pop("domain")
        layout["scene" if k == 0 else f"scene{k + 1}"] = scene
    fig.update_layout(**layout, margin=dict(l=0, r=0, t=30, b=0), height=height, showlegend=False,
                      paper_bgcolor="white")
    return fig


def locomotion_figure(morphology, pos, times, *, settle_time: float = 0.0, max_frames: int = 150,
                      title: str = "", frame_ms: int = FRAME_MS):
    """The simulated gait of body ``morphology``: its skin at each recorded frame of ``pos``
    ((F, voxels, 3) centres, ``SimResult.trajectory``), on a checkerboard floor, with the time
    and the distance travelled since the settle time above it. Frames are thinned to at most
    ``max_frames`` (``pick_frames``)."""
    go = _go()
    pos = np.asarray(pos)
    times = np.asarray(times, float)
    if len(times) != len(pos):
        raise ValueError(f"times has {len(times)} frames, pos {len(pos)}")
    keep = pick_frames(times, max_frames, settle_time=settle_time)
    pos, times = pos[keep], times[keep]
    mesh = surface_mesh(morphology, pos)
    dist = travelled(times, pos, settle_time)
    v = mesh.vertices
    # the camera follows the body: a window of fixed size centred on its centre of mass, over a
    # floor that covers the whole run, so the checkerboard slides past as the body travels
    com = v.mean(axis=1)
    size = float(max(np.ptp(v[:, :, 0], axis=1).max(), np.ptp(v[:, :, 1], axis=1).max()))
    half = max(5.0, 0.9 * size)
    top = float(v[:, :, 2].max()) + 1.0
    lo_all, hi_all = com[:, :2].min(0) - half - 1, com[:, :2].max(0) + half + 1
    texts = [(f"{title} · " if title else "")
             + (f"t = {t:.3f} s · settling" if t < settle_time else
                f"t = {t:.3f} s · distance {d:.2f} voxel lengths") for t, d in zip(times, dist)]
    names = [str(f) for f in range(len(times))]

    def window(f):
        c = com[f, :2]
        return dict(xaxis=dict(range=[c[0] - half, c[0] + half]), yaxis=dict(range=[c[1] - half, c[1] + half]))

    frames = [go.Frame(name=names[f], data=[go.Mesh3d(**_mesh_data(mesh, f, topology=False))], traces=[0],
                       layout=dict(title=dict(text=texts[f]), scene=window(f))) for f in range(len(times))]
    scene = _scene([com[0, 0] - half, com[0, 1] - half, -0.05], [com[0, 0] + half, com[0, 1] + half, top],
                   eye=(0.75, -1.35, 0.7))
    fig = go.Figure(data=[_body_trace(mesh, 0), _floor_trace(lo_all[0], hi_all[0], lo_all[1], hi_all[1])],
                    frames=frames)
    fig.update_layout(**_layout(texts[0], scene),
                      **_controls(names, [f"{t:.3f} s" for t in times], frame_ms))
    return fig


def living_figure(frames, *, damage_time: float | None = None, settle_time: float = 0.0, title: str = "",
                  frame_ms: int = FRAME_MS):
    """A body that changes as it walks (``softregen.walk_regrow``): ``frames`` a list of
    {"t", "body", "pos"} (see ``render.living_gif``), each drawn from its own body, on a
    checkerboard floor under the whole run, with play/pause and a time slider."""
    go = _go()
    if not frames:
        raise ValueError("living_figure needs at least one frame")
    meshes = [surface_mesh(f["body"], np.asarray(f["pos"])[None]) for f in frames]
    allv = np.concatenate([m.vertices[0] for m in meshes if len(m.vertices[0])])
    lo, hi = allv.min(0) - 1.0, allv.max(0) + 1.0
    lo[2] = -0.05
    half = float(max(hi[:2] - lo[:2])) / 2
    mid = (lo[:2] + hi[:2]) / 2
    lo[:2], hi[:2] = mid - half, mid + half

    def text(t):
        state = ("settling" if t < settle_time else
                 "walking" if damage_time is None or t < damage_time else "regrowing")
        return (f"{title} · " if title else "") + f"t = {t:.3f} s · {state}"

    names = [str(k) for k in range(len(frames))]
    figs = [go.Frame(name=names[k], data=[go.Mesh3d(**_mesh_data(m))], traces=[0],
                     layout=dict(title=dict(text=text(frames[k]["t"])))) for k, m in enumerate(meshes)]
    fig = go.Figure(data=[_body_trace(meshes[0]), _floor_trace(lo[0], hi[0], lo[1], hi[1])], frames=figs)
    fig.update_layout(**_layout(text(frames[0]["t"]), _scene(lo, hi)),
                      **_controls(names, [f"{f['t']:.2f} s" for f in frames], frame_ms))
    return fig


def regrowth_figure(states, labels, *, title: str = "", frame_ms: int = 150, ticks=None):
    """A body changing on its lattice, one morphology per frame (e.g. growth, a cut, regrowth):
    ``states`` (F, Z, Y, X) cell types, ``labels`` one caption per frame (shown above the body),
    ``ticks`` a short one per frame for the slider (default: the frame numbers)."""
    go = _go()
    states = [np.asarray(s) for s in states]
    if len(labels) != len(states):
        raise ValueError(f"{len(states)} states but {len(labels)} labels")
    if not states:
        raise ValueError("regrowth_figure needs at least one state")
    meshes = [surface_mesh(s) for s in states]
    shape_xyz = np.asarray(states[0].shape[::-1], float)
    lo, hi = np.array([-1.0, -1.0, -0.05]), shape_xyz + [1.0, 1.0, 0.5]
    texts = [f"{title} · {lab}" if title else lab for lab in labels]
    names = [str(f) for f in range(len(states))]
    frames = [go.Frame(name=names[f], data=[go.Mesh3d(**_mesh_data(mesh))], traces=[0],
                       layout=dict(title=dict(text=texts[f]))) for f, mesh in enumerate(meshes)]
    fig = go.Figure(data=[_body_trace(meshes[0]), _floor_trace(lo[0], hi[0], lo[1], hi[1])], frames=frames)
    ticks = [str(f) for f in range(len(states))] if ticks is None else list(ticks)
    if len(ticks) != len(states):
        raise ValueError(f"{len(states)} states but {len(ticks)} ticks")
    fig.update_layout(**_layout(texts[0], _scene(lo, hi)), **_controls(names, ticks, frame_ms))
    return fig


def notebook_mode():
    """Show figures in notebooks both as plotly's own output (JupyterLab, VS Code) and as HTML
    with plotly.js embedded once per notebook (the exported pages, classic Jupyter): offline
    either way."""
    import plotly.io as pio

    pio.renderers.default = "plotly_mimetype+notebook"


# Runs once the figure is drawn: '#autoplay' plays the animation, '#autoplay=N' plays frames 0 to
# N and stops, '#frame=N' jumps to frame N.
_POST_SCRIPT = """
(function () {
  document.body.style.margin = '0';
  document.body.style.overflow = 'hidden';
  var gd = document.getElementById('{plot_id}');
  var hash = window.location.hash || '';
  var frames = (gd._transitionData || {})._frames || [];
  var jump = hash.match(/frame=(\\d+)/);
  if (jump && frames.length) {
    var f = Math.min(parseInt(jump[1], 10), frames.length - 1);
    Plotly.animate(gd, [frames[f].name], {mode: 'immediate', frame: {duration: 0, redraw: true},
                                          transition: {duration: 0}});
  } else if (hash.indexOf('autoplay') >= 0 && frames.length) {
    var upto = hash.match(/autoplay=(\\d+)/);  // '#autoplay=N': play frames 0 to N, then stop
    var names = upto ? frames.slice(0, parseInt(upto[1], 10) + 1).map(function (f) { return f.name; }) : null;
    Plotly.animate(gd, names, {frame: {duration: FRAME_MS, redraw: true}, fromcurrent: !upto,
                               transition: {duration: 0}});
  }
})();
"""


def write_html(fig, path, *, frame_ms: int = FRAME_MS) -> Path:
    """Save ``fig`` as one self-contained HTML file (plotly.js embedded); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    html = fig.to_html(include_plotlyjs=True, full_html=True, auto_play=False,
                       post_script=_POST_SCRIPT.replace("FRAME_MS", str(int(frame_ms))),
                       config=dict(displaylogo=False, responsive=True),
                       default_width="100%", default_height="100vh")
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(html, encoding="utf-8")
    os.replace(tmp, path)
    return path


# --- what the views show: a cached trajectory, and a regrowth run of a trained NCA ------------

def load_trajectory(path) -> dict:
    """A trajectory .npz as ``softregen grow --trajectory`` writes it: ``t``, ``pos``,
    ``morphology``, ``settle_time`` (and ``distance``). A file lacking them raises ValueError."""
    from .files import BadFile, load_npz

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    data = load_npz(path, what="a trajectory", keys=("t", "pos", "morphology"),
                    fix="write one with `softregen grow RUN --trajectory FILE.npz`")
    t, pos = np.asarray(data["t"]), np.asarray(data["pos"])
    if t.ndim != 1 or pos.ndim != 3 or pos.shape[0] != len(t) or pos.shape[-1] != 3 or len(t) < 1:
        raise BadFile(path, f"not a trajectory: times of shape {t.shape} and positions of shape {pos.shape} "
                            "(want (T,) and (T, voxels, 3))")
    try:
        data["settle_time"] = float(data.get("settle_time", 0.0))
    except (TypeError, ValueError):
        raise BadFile(path, "not a trajectory: settle_time is not a number") from None
    return data


def regrowth_history(model, target, damage_kind: str | None, *, grow_steps: int = 60,
                     regrow_steps: int = 200, seed: int = 0, every: int | None = None,
                     radius: float = 3.0, cell=None) -> tuple[list, list, list]:
    """A trained regeneration NCA growing its target from the seed, then (with ``damage_kind``)
    cut and regrowing: every ``every``-th morphology (default: about 60 frames in all) with a
    caption naming the step and the similarity to the target, and a short tick for a slider
    (``g12`` growth step 12, ``cut``, ``r40`` regrowth step 40). The runs are those of
    ``train.regrow_once`` with the same seed, so the last frame is the body ``softregen regrow``
    reports."""
    from . import damage
    from .metrics import similarity
    from .morphology import validate
    from .nca import grow, types

    target = validate(target, name="target")
    shape = target.shape
    total = grow_steps + (regrow_steps if damage_kind else 0)
    every = every or max(1, round(total / 60))
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")

    def picks(n):
        return sorted(set(range(0, n + 1, every)) | {n})

    grown, hist = grow(model, shape, grow_steps, seed=seed, record=True, cell=cell)  # cell: the model's seed_cell
    states, labels, ticks = [], [], []
    for k in picks(grow_steps):
        states.append(hist[k])
        labels.append(f"growth step {k} · similarity {similarity(hist[k], target):.3f}")
        ticks.append(f"g{k}")
    if damage_kind:
        mask = damage.mask_for(damage_kind, shape, rng=np.random.default_rng(seed), radius=radius)
        damaged = damage.apply(grown, mask)
        _, hist = grow(model, shape, regrow_steps, seed=seed + 1, start=damaged, record=True)
        cut = types(damaged, model.config)
        states.append(cut)
        labels.append(f"{damage_kind} damage · similarity {similarity(cut, target):.3f}")
        ticks.append("cut")
        for k in picks(regrow_steps)[1:]:
            states.append(hist[k])
            labels.append(f"regrowth step {k} · similarity {similarity(hist[k], target):.3f}")
            ticks.append(f"r{k}")
    return states, labels, ticks
