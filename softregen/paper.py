"""Helpers the paper notebooks share: where data and figures live, saving figures and tables,
and reading cached results with a clear message when they are missing.

Every notebook reads ``SCALE`` from the environment: ``cached`` (default; read the results
under ``data/`` and draw the paper's figure) or ``tiny`` (re-run a toy version of the
experiment in a scratch folder, as CI does). ``SOFTREGEN_DATA`` and ``SOFTREGEN_FIGURES``
override the folders (tests point figures at a temporary folder).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

SCALES = ("cached", "tiny")


class CacheError(FileNotFoundError):
    """A cached result a notebook needs is missing or unreadable."""


def scale() -> str:
    s = os.environ.get("SCALE", "cached")
    if s not in SCALES:
        raise ValueError(f"SCALE={s!r} is not one of {SCALES}")
    return s


def data_dir() -> Path:
    return Path(os.environ.get("SOFTREGEN_DATA", "data"))


def figures_dir() -> Path:
    d = Path(os.environ.get("SOFTREGEN_FIGURES", "figures"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def scratch_dir(name: str) -> Path:
    """A folder for a notebook's toy run at SCALE=tiny (under build/, never under data/)."""
    d = Path(os.environ.get("SOFTREGEN_SCRATCH", "build/scratch")) / name
    d.mkdir(parents=True, exist_ok=True)
    return d


def require(path, rebuild: str) -> Path:
    """Return ``path`` if it exists, else raise CacheError naming the command that rebuilds it."""
    path = Path(path)
    if not path.exists():
        raise CacheError(f"missing cached result {path}; rebuild it with: {rebuild}")
    return path


def read_json(path, rebuild: str):
    """Read a cached JSON object (softregen.files.load_json)."""
    from .files import BadFile, load_json

    path = require(path, rebuild)
    try:
        return load_json(path, what="a cached JSON result")
    except BadFile as e:
        raise CacheError(f"corrupt cached result {e}; rebuild it with: {rebuild}") from None


def read_table(path, rebuild: str):
    """Read a cached CSV (softregen.files.load_csv) or parquet table."""
    import pandas as pd

    from .files import BadFile, load_csv

    path = require(path, rebuild)
    try:
        return pd.read_parquet(path) if path.suffix == ".parquet" else load_csv(path)
    except BadFile as e:
        raise CacheError(f"corrupt cached result {e}; rebuild it with: {rebuild}") from None
    except Exception as e:  # pyarrow raises many kinds for a damaged parquet file
        raise CacheError(f"corrupt cached result {path} ({e}); rebuild it with: {rebuild}") from None


def panel_grid(n: int, per_row: int, panel: tuple[float, float], **subplots_kw):
    """A figure of ``n`` panels, at most ``per_row`` to a row, each ``panel`` (width, height)
    inches; the grid's spare cells are hidden. Returns the figure and its 2-D array of axes, whose
    ``.flat`` gives the ``n`` shown panels first."""
    import matplotlib.pyplot as plt

    if n < 1 or per_row < 1:
        raise ValueError(f"panel_grid needs n >= 1 and per_row >= 1, got n={n}, per_row={per_row}")
    cols = min(per_row, n)
    rows = -(-n // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(panel[0] * cols, panel[1] * rows), squeeze=False,
                             **subplots_kw)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


def save_figure(fig, name: str) -> Path:
    """Save a matplotlib figure as figures/<name>.png (and .pdf)."""
    out = figures_dir() / f"{name}.png"
    # No timestamps in the files, so regenerating an unchanged figure leaves git clean.
    fig.savefig(out, dpi=150, bbox_inches="tight", metadata={"Software": None})
    fig.savefig(out.with_suffix(".pdf"), bbox_inches="tight", metadata={"CreationDate": None})
    return out


def save_table(df, name: str, floatfmt: str = ".3g") -> Path:
    """Save a pandas table as figures/<name>.csv and figures/<name>.md (a missing value is an
    empty cell in both)."""
    out = figures_dir() / f"{name}.csv"
    df.to_csv(out, index=False)
    shown = df.astype(object).where(df.notna(), None)  # tabulate leaves None, not NaN, empty
    out.with_suffix(".md").write_text(shown.to_markdown(index=False, floatfmt=floatfmt, missingval="") + "\n")
    return out


def plot_fitness_by_network(ax, runs, labels: dict, colours: dict):
    """Best fitness so far over generations (Figs. 3b, 4b, the side-view figure): every run as a
    thin line, and the mean over each network's finished runs with its 95 % bootstrap band
    (``softregen.comparison``; all runs, cut to the shortest, when none has finished). Returns
    the final values as a table, one row per network.

    ``runs``: ``EvolutionRun`` (or ``evolve.RunResult``) objects; ``labels`` and ``colours``: by
    network name.
    """
    import pandas as pd

    rows = []
    for net, label in labels.items():
        mine = [r for r in runs if r.config.network == net and len(r.generations)]
        if not mine:
            continue
        finished = [r for r in mine if len(r.generations) == r.config.generations]
        for r in mine:
            g = r.generations
            ax.plot(g["generation"], g["best_so_far"], color=colours[net], lw=0.6, alpha=0.35)
        c = fitness_by_network(finished or mine, {net: label})[net]
        more = len(mine) - len(finished)
        if finished:
            note = _runs(len(finished)) + (f"; {more} unfinished, thin only" if more else "")
        else:
            note = f"no finished run: mean of {more} unfinished, to generation {len(c) - 1}"
        ax.plot(c["generation"], c["mean"], color=colours[net], lw=1.8, label=f"{label} ({note})")
        ax.fill_between(c["generation"], c["low"], c["high"], color=colours[net], alpha=0.25, lw=0)
        rows.append({"network": label, "runs": len(finished), "unfinished": more,
                     "mean over": "finished runs" if finished else "unfinished runs so far", "generations": len(c),
                     "final mean best": c["mean"].iloc[-1], "CI low": c["low"].iloc[-1],
                     "CI high": c["high"].iloc[-1]})
    ax.set_xlabel("generation")
    ax.legend(fontsize=7, loc="upper left")
    return pd.DataFrame(rows)


def _runs(n: int) -> str:
    return f"{n} run" + ("" if n == 1 else "s")


def compare_networks(runs, labels: dict, *, paper_better: str | None = None, paper_runs: int | None = None,
                     column: str = "best_so_far") -> dict:
    """The two networks of ``labels`` (first minus second) at the last generation, over their
    finished runs: difference of means with its bootstrap CI, Mann-Whitney U p-value, and the
    reading of the paper's finding (``paper_better``: the network the paper found fitter, over
    ``paper_runs`` runs each) by ``softregen.comparison.reading``."""
    from . import comparison

    a, b = list(labels)[:2]
    final = {}
    for net in (a, b):
        done = [r for r in runs if r.config.network == net and len(r.generations) == r.config.generations]
        final[net] = [float(r.generations[column].iloc[-1]) for r in done]
    out = {"compared": f"{labels[a]} minus {labels[b]}", "runs": f"{len(final[a])} + {len(final[b])}"}
    if final[a] and final[b]:
        d = comparison.difference(final[a], final[b])
        out.update(difference=d["difference"], low=d["low"], high=d["high"], p_mwu=d["p_mwu"])
        if paper_better:
            sign = 1 if paper_better == a else -1
            out["reading"] = comparison.reading(d["low"], d["high"], sign, d["runs_a"], d["runs_b"])
    else:
        out.update(difference=None, low=None, high=None, p_mwu=None)
        if paper_better:
            out["reading"] = "not resolved"
    if paper_better:
        out["paper"] = f"{labels[paper_better]} fitter" + (f" ({paper_runs} runs each)" if paper_runs else "")
    return out


def compare_columns(table, labels: dict, columns, *, by: str = "network"):
    """Two networks compared on each of ``columns`` of a table with one row per run (``by``
    holds the network's label, a value of ``labels``): each network's mean with its 95 %
    bootstrap CI over its runs, and the difference (first minus second) with its bootstrap CI
    and Mann-Whitney U p-value (``softregen.comparison``). One row per column."""
    import pandas as pd

    from . import comparison

    a, b = list(labels.values())[:2]
    missing = [c for c in [by, *columns] if c not in table.columns]
    if missing:
        raise ValueError(f"compare_columns: the table has no column {', '.join(map(repr, missing))}")
    rows = []
    for col in columns:
        row = {"measure": col}
        values = {}
        for label in (a, b):
            v = table.loc[table[by] == label, col].dropna().to_numpy(dtype=float)
            values[label] = v
            if len(v):
                mean, low, high = comparison.bootstrap_band(v[:, None])
                row.update({f"{label} runs": len(v), f"{label} mean": mean[0], f"{label} CI": f"{low[0]:.3g}-{high[0]:.3g}"})
        if len(values[a]) and len(values[b]):
            d = comparison.difference(values[a], values[b])
            row.update({"difference": d["difference"], "CI low": d["low"], "CI high": d["high"], "p (Mann-Whitney U)": d["p_mwu"]})
        rows.append(row)
    return pd.DataFrame(rows)


def fitness_figure(runs, labels: dict, colours: dict, name: str, *, title: str,
                   ylabel: str = "best fitness (voxel lengths)", paper_better: str | None = None,
                   paper_runs: int | None = None):
    """The fitness-by-network panel of Figs. 3b, 4b and the side-view figure, drawn with
    ``plot_fitness_by_network`` and saved as figures/<name>.png; its table (one row per network,
    then the last generation's comparison of the two, ``compare_networks``) as
    figures/<name>.csv/.md. Returns the table."""
    import matplotlib.pyplot as plt
    import pandas as pd

    fig, ax = plt.subplots(figsize=(5.5, 3.4))
    summary = plot_fitness_by_network(ax, runs, labels, colours)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    save_figure(fig, name)
    if len(summary) == 2:
        c = compare_networks(runs, labels, paper_better=paper_better, paper_runs=paper_runs)
        summary = pd.concat([summary, pd.DataFrame([{
            "network": c["compared"], "runs": c["runs"], "final mean best": c["difference"],
            "CI low": c["low"], "CI high": c["high"], "p (Mann-Whitney U)": c["p_mwu"],
            **({"reading of the paper": f"{c['reading']} (paper: {c['paper']})"} if paper_better else {})}])],
            ignore_index=True)
    save_table(summary, name)
    return summary


def best_robots_gallery(runs, labels: dict, name: str, *, title: str, cols: int = 8):
    """Every run's best robot (Figs. 3c-d and 4c-d from all runs), one row block per network, each
    titled with its seed and best fitness, and, in 3D, its group by ``morphology.body_group``;
    saved as figures/<name>.png, with a table of the runs (figures/<name>.csv/.md) that is
    returned."""
    import matplotlib.pyplot as plt
    import pandas as pd

    from . import morphology, render

    shown = [r for net in labels for r in sorted(runs, key=lambda r: r.seed) if r.config.network == net
             and len(r.generations)]
    if not shown:
        raise ValueError("best_robots_gallery needs at least one run with a finished generation")
    rows = []
    three_d = shown[0].config.dim == 3
    cols = max(1, min(cols, max(sum(r.config.network == net for r in shown) for net in labels)))
    n_rows = sum(-(-sum(r.config.network == net for r in shown) // cols) for net in labels)
    fig = plt.figure(figsize=(1.6 * cols, 1.8 * n_rows))
    slot = 0
    for net, label in labels.items():
        mine = [r for r in shown if r.config.network == net]
        for i, r in enumerate(mine):
            body = r.best_body
            group = morphology.body_group(body)
            rows.append({"network": label, "seed": r.seed, "run": r.name, "finished": r.finished,
                         "best fitness": r.best_fitness, "generation": r.best_generation,
                         "voxels": morphology.num_voxels(body), "group": group})
            caption = f"{net} s{r.seed}: {r.best_fitness:.2f}" + ("" if r.finished else " *")
            if three_d:
                ax = fig.add_subplot(n_rows, cols, slot + i + 1, projection="3d")
                render.voxels(ax, body, title=f"{caption}\n{group}")
            else:
                render.sheet(fig.add_subplot(n_rows, cols, slot + i + 1), body, title=caption)
        slot += -(-len(mine) // cols) * cols
    fig.suptitle(title + " (* unfinished run: its best so far)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, name)
    table = pd.DataFrame(rows)
    save_table(table, name)
    return table


def load_campaign(campaign_name: str, scale_name: str | None = None, **toy) -> list[EvolutionRun]:
    """The runs of campaign ``campaign_name`` (``softregen.campaign``: fig3b, fig4b) that have
    started, finished or not, at SCALE=cached; at SCALE=tiny the toy runs of
    ``toy_evolution_runs(**toy)``."""
    from . import campaign

    name = campaign_name
    scale_name = scale_name or scale()
    camp = campaign.campaign(name)
    if scale_name == "tiny":
        return [load_evolution_run(p) for p in toy_evolution_runs(dim=camp.dim, **toy)]
    root = data_dir() / "evolution"
    runs = [load_evolution_run(r.path(root)) for r in camp.runs() if (r.path(root) / "generations.csv").exists()]
    if not runs:
        raise CacheError(f"no run of campaign {name} under {root}; make them with: make -f data.mk paper-{name}")
    return runs


def toy_evolution_runs(name: str, dim: int, networks, seeds=(0, 1), **toy) -> list[Path]:
    """SCALE=tiny stand-ins for the evolution runs of Figs. 3-4: one short run per network and
    seed in the notebook's scratch folder (``toy``: EvolutionConfig overrides, which include
    ``sim_time`` and ``settle_time``), each with its best robot's trajectory as
    ``softregen grow --trajectory`` records it (not in the side-view world, ``world="side"``,
    whose notebook simulates its walkers itself). Returns the run folders."""
    import shutil

    from . import evolve

    root = scratch_dir(name)
    paths = []
    side = toy.get("world") == "side"
    for net in networks:
        for seed in seeds:
            out = root / f"{'side_' if side else ''}{dim}d_{net}_s{seed}"
            shutil.rmtree(out, ignore_errors=True)
            evolve.run(evolve.EvolutionConfig.paper(dim, net, **toy), seed, out, progress=False)
            r = evolve.load_run(out)
            body = r.best["morphology"][int(r.best["best_generation"])]
            if body.any() and not side:
                evolve.save_trajectory(out / "best_trajectory.npz", body, dim, record_every=50,
                                       sim_time=toy["sim_time"], settle_time=toy["settle_time"])
            paths.append(out)
    return sorted(paths)


def regen_runs(scale_name: str) -> dict:
    """The differentiable-regeneration run folders the notebooks of Figs. 6-9 and Tables 2-3 read,
    by name: ``data/regen/<body>`` for the bodies of ``regen_targets("regen")`` at SCALE=cached,
    one toy run trained in a scratch folder at SCALE=tiny (shared by those notebooks)."""
    from . import train

    if scale_name == "tiny":
        return {"tiny": train.tiny_run(scratch_dir("regen_tiny"), steps=10)}
    return {t.name: data_dir() / "regen" / t.name for t in regen_targets("regen")}


def read_regen(runs: dict, filename: str) -> dict:
    """``filename`` of every run in ``runs`` (a JSON file, a CSV table or ``model.pt``, loaded
    with ``nca.load_model``); a missing or corrupt file raises CacheError naming the command
    that rebuilds it."""
    out = {}
    for name, folder in runs.items():
        rebuild = f"make -f data.mk data/regen/{name}/eval.json"
        path = Path(folder) / filename
        if filename.endswith(".json"):
            out[name] = read_json(path, rebuild)
        elif filename.endswith(".csv"):
            out[name] = read_table(path, rebuild)
        else:
            from .nca import load_model

            out[name] = load_model(require(path, rebuild))
    return out


# --- the regeneration targets: the paper's Biped, Tripod and Multiped, and ours ----------------

PAPER_TARGETS = ("Biped", "Tripod", "Multiped")
# Until the project's own evolved targets are cached, three Voxelyze reference bodies stand in
# for the paper's, matched by position only (no likeness of shape is claimed): walker-047 for
# the Biped, legged-025 for the Tripod, legged-038 for the Multiped.
REFERENCE_TARGETS = ("walker-047", "legged-025", "legged-038")
# The evolved targets (softregen.targets.write_targets) are data/morphologies/<slot>.vxa with a
# record <slot>.json beside it, for the slots biped, tripod and multiped: the body in slot
# "biped" stands for the paper's Biped, and so on (a slot the rule filled with another number of
# feet says so in its record's "class"). The record's "name" (default: the slot) is the run
# folder under data/regen/ and data/regen_evolved/; its other keys are shown as they are.
TARGET_SLOTS = tuple(t.lower() for t in PAPER_TARGETS)
RUN_KINDS = ("regen", "regen_evolved")
# The file a run of each kind writes last (its data.mk target): a folder without it holds a run
# still under way (a training, or a regen-evolve run committed with its checkpoint between
# sessions), which the figures leave out until it is finished.
FINISHED = {"regen": "eval.json", "regen_evolved": "locomotion.json"}


@dataclass(frozen=True)
class Target:
    """One regeneration target: our body ``name`` and the paper's target it stands for."""

    name: str
    paper: str | None  # "Biped", "Tripod", "Multiped"; None for an extra row (a reference body)
    info: dict = field(default_factory=dict, compare=False)  # the target record (<slot>.json)

    @property
    def locomotion_network(self) -> str | None:
        """The growth network ("ff", "lstm") of the evolution run the body came from, which the
        paper found to be the better regeneration network too (section 4.1.2); None for a
        body with no recorded run, or a run no longer in data/evolution."""
        config = data_dir() / "evolution" / str(self.info.get("run", "")) / "config.json"
        if not self.info.get("run") or not config.exists():
            return None
        return read_json(config, f"make -f data.mk {config.parent}/best_trajectory.npz")["config"]["network"]


def evolved_targets() -> tuple[Target, ...]:
    """The evolved targets recorded as ``data/morphologies/<slot>.json``, in the paper's order
    (none while no record exists)."""
    out = []
    for slot, paper_name in zip(TARGET_SLOTS, PAPER_TARGETS):
        path = data_dir() / "morphologies" / f"{slot}.json"
        if not path.exists():
            continue
        info = read_json(path, "the data.mk recipe of the regeneration targets (softregen.targets.write_targets)")
        if not isinstance(info, dict) or not str(info.get("name", slot)):
            raise CacheError(f"{path}: expected a target record (a JSON object with the body's \"name\")")
        out.append(Target(str(info.get("name", slot)), paper_name, info))
    if len({t.name for t in out}) != len(out):
        raise CacheError(f"{data_dir() / 'morphologies'}: two target records name the same run folder")
    return tuple(out)


def regen_targets(kind: str = "regen") -> tuple[Target, ...]:
    """The bodies whose ``data/<kind>/`` runs the regeneration figures and tables show, in the
    paper's order (Biped, Tripod, Multiped), each with the paper target it stands for.

    The evolved targets (``evolved_targets``) with a finished ``kind`` run (``FINISHED``) come
    first, and the reference bodies follow as extra rows (paper None). While none of them has
    one (or no target is recorded) the reference bodies stand in for the paper's targets.
    """
    if kind not in RUN_KINDS:
        raise ValueError(f"kind must be one of {RUN_KINDS}, got {kind!r}")
    root = data_dir() / kind
    evolved = [t for t in evolved_targets() if _run_folders(root, t.name, FINISHED[kind])]
    if not evolved:
        return tuple(Target(n, p) for n, p in zip(REFERENCE_TARGETS, PAPER_TARGETS))
    names = {t.name for t in evolved}
    extras = [Target(n, None) for n in REFERENCE_TARGETS if n not in names and (root / n).is_dir()]
    return tuple(evolved + extras)


def _run_folders(root: Path, name: str, finished: str | None = None) -> list[Path]:
    """A target's run folders under ``root``: ``<name>``, or one per network type,
    ``<name>_ff`` and ``<name>_lstm`` (evolutionary regeneration ran both, as the paper did);
    with ``finished``, only those holding that file."""
    found = [d for d in (root / name, root / f"{name}_ff", root / f"{name}_lstm") if d.is_dir()]
    return [d for d in found if finished is None or (d / finished).exists()]


# --- one loader per kind of cached run ------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Trajectory:
    """A simulated run of one body (``softregen grow --trajectory``, ``evolve.simulate_trajectory``):
    ``t`` (F,) s, ``pos`` (F, voxels, 3) voxel lengths, ``material`` (voxels,), distance."""

    t: np.ndarray
    pos: np.ndarray
    material: np.ndarray
    morphology: np.ndarray
    distance: float
    settle_time: float

    @classmethod
    def from_dict(cls, d) -> "Trajectory":
        return cls(np.asarray(d["t"]), np.asarray(d["pos"]), np.asarray(d["material"]),
                   np.asarray(d["morphology"]), float(d["distance"]), float(d["settle_time"]))

    @classmethod
    def load(cls, path, rebuild: str) -> "Trajectory":
        from .files import BadFile, load_npz

        path = require(Path(path), rebuild)
        try:
            return cls.from_dict(load_npz(path, what="a cached trajectory",
                                          keys=("t", "pos", "material", "morphology", "distance", "settle_time")))
        except BadFile as e:
            raise CacheError(f"corrupt cached result {e}; rebuild it with: {rebuild}") from None

    @property
    def empty(self) -> bool:
        return len(self.material) == 0

    def frames(self, n: int = 5) -> np.ndarray:
        """``n`` frame indices evenly spread from the settle time to the end."""
        return np.linspace(np.searchsorted(self.t, self.settle_time), len(self.t) - 1, n).astype(int)

    def draw(self, ax, *, view: str = "side", n: int = 5, size: float = 8.0, title: str | None = None):
        """The body at ``n`` moments after the settle time, side by side (``render.locomotion_snapshots``;
        each later frame shifted right by the body's width plus three voxels, on top of its real
        displacement, so that small motions stay readable)."""
        from . import render

        if self.empty:
            ax.text(0.5, 0.5, "empty body", ha="center", va="center", transform=ax.transAxes)
            ax.set_axis_off()
            return ax
        return render.locomotion_snapshots(ax, self.pos, self.material, frames=self.frames(n), view=view,
                                           spacing=np.ptp(self.pos[0, :, 0]) + 3, size=size, title=title)


def simulate_trajectories(bodies, *, record_every: int = 500, **sim_overrides) -> list[Trajectory]:
    """Simulate 3D bodies in one batch at ``SimConfig.paper_3d()`` (full settle, as the cached
    locomotion records were made; ``sim_overrides`` change it), recording every
    ``record_every`` steps. Empty bodies are not simulated (one frame, distance 0)."""
    from .sim import SimConfig, simulate

    sim_overrides.setdefault("settle_early", False)
    config = SimConfig.paper_3d(record_every=record_every, **sim_overrides)
    bodies = [np.asarray(b, np.uint8) for b in bodies]
    live = [i for i, b in enumerate(bodies) if b.any()]
    res = simulate([bodies[i] for i in live], config) if live else None
    out = []
    for i, b in enumerate(bodies):
        if i in live:
            k = live.index(i)
            tr = res.trajectory[k]
            out.append(Trajectory(np.asarray(tr["t"]), np.asarray(tr["pos"], np.float32), b[b > 0], b,
                                  float(res.distance[k]), config.settle_time))
        else:
            out.append(Trajectory(np.zeros(1), np.zeros((1, 0, 3), np.float32), np.zeros(0, np.uint8), b,
                                  0.0, config.settle_time))
    return out


@dataclass(frozen=True, eq=False)
class EvolutionRun:
    """A run folder of ``softregen evolve`` (``data/evolution/<run>``: Figs. 3-4), loaded."""

    path: Path
    config: "object"       # evolve.EvolutionConfig
    seed: int
    generations: "object"  # pandas DataFrame, one row per generation (generations.csv)
    best: dict             # the arrays of best.npz
    provenance: dict       # provenance.json ({} if absent)

    @property
    def name(self) -> str:
        return self.path.name

    @property
    def rebuild(self) -> str:
        return _evolution_rebuild(self.path)

    @property
    def finished(self) -> bool:
        return len(self.generations) == self.config.generations

    @property
    def best_fitness(self) -> float:
        return float(self.generations["best_so_far"].iloc[-1])

    @property
    def best_generation(self) -> int:
        return int(self.best["best_generation"])

    @property
    def best_body(self) -> np.ndarray:
        return self.best["morphology"][self.best_generation]

    @property
    def scale(self) -> str:
        """Population x generations done, e.g. "100 x 300"."""
        return f"{self.config.population} x {len(self.generations)}"

    @property
    def wall_s(self) -> float | None:
        return self.provenance.get("wall_s")

    @property
    def has_trajectory(self) -> bool:
        return (self.path / "best_trajectory.npz").exists()

    def trajectory(self) -> Trajectory:
        """The best robot's recorded run (best_trajectory.npz)."""
        return Trajectory.load(self.path / "best_trajectory.npz", self.rebuild)


def _evolution_rebuild(path: Path) -> str:
    """The data.mk command that makes (or resumes) an evolution run folder: the side-view
    runs end in their best body, the paper's in its best robot's trajectory."""
    last = "best.vxa" if Path(path).name.startswith("side") else "best_trajectory.npz"
    return f"make -f data.mk {path}/{last}"


def load_evolution_run(path) -> EvolutionRun:
    """An evolution run folder; a missing file raises CacheError naming it and the data.mk command."""
    import pandas as pd

    from . import evolve

    path = Path(path)
    rebuild = _evolution_rebuild(path)
    for f in ("config.json", "generations.csv", "best.npz"):
        require(path / f, rebuild)
    try:
        r = evolve.load_run(path)
    except (ValueError, KeyError, OSError, pd.errors.ParserError) as e:
        raise CacheError(f"corrupt cached result {path} ({e}); rebuild it with: {rebuild}") from None
    prov = read_json(path / "provenance.json", rebuild) if (path / "provenance.json").exists() else {}
    return EvolutionRun(path, r.config, r.seed, r.generations, r.best, prov)


def load_robust_runs() -> list[EvolutionRun]:
    """The rescored paper-scale 3D runs the targets are picked from (``data/evolution/robust_*``,
    data.mk's paper-evolution), finished or still going (a run spans sessions)."""
    root = data_dir() / "evolution"
    return [load_evolution_run(p.parent) for p in sorted(root.glob("robust_*/generations.csv"))]


def plot_rescored_fitness(ax, run: EvolutionRun) -> None:
    """A rescored run's best fitness per generation, as selected (the median of the rescoring
    runs) and as the best single run would have had it (``generations.csv``'s best_single_run)."""
    g = run.generations
    ax.plot(g["generation"], g["best"], label="best, rescored median (selected on)")
    if "best_single_run" in g:
        ax.plot(g["generation"], g["top_single_run"], lw=0.8, alpha=0.7, label="top single run")
    state = "finished" if run.finished else f"{len(g)} of {run.config.generations} generations so far"
    ax.set_title(f"{run.name} ({state})", fontsize=9)
    ax.set_xlabel("generation")
    ax.set_ylabel("fitness")
    ax.legend(fontsize=7)


def fitness_by_network(runs, labels: dict, column: str = "best_so_far") -> dict:
    """Per network of ``labels`` (name -> label) with runs: the mean over its runs of one
    generations.csv column with a bootstrapped 95 % CI (``evolve.fitness_curve``)."""
    from .evolve import fitness_curve

    out = {}
    for net in labels:
        tables = [r.generations for r in runs if r.config.network == net]
        if tables:
            out[net] = fitness_curve(tables, column)
    return out


@dataclass(frozen=True)
class RegenRun:
    """A differentiable-regeneration run (``data/regen/<body>``: train-regen, then regrow --damage
    all; Figs. 6-8, Tables 2-3). Each file is read when first used; a missing one raises
    CacheError naming it and the command that rebuilds it."""

    name: str
    path: Path
    paper: str | None = None  # the paper target this body stands for
    rebuild: str = ""

    def _rebuild(self) -> str:
        return self.rebuild or f"make -f data.mk data/regen/{self.name}/eval.json"

    @cached_property
    def config(self) -> dict:
        """config.json: the TrainConfig record, seed, target body, provenance."""
        return read_json(self.path / "config.json", self._rebuild())

    @cached_property
    def summary(self) -> dict:
        return read_json(self.path / "summary.json", self._rebuild())

    @cached_property
    def loss(self):
        """loss.csv, one row per training step (loss, batch similarity, ...)."""
        return read_table(self.path / "loss.csv", self._rebuild())

    @cached_property
    def eval(self) -> dict:
        """eval.json of ``softregen regrow --damage all`` (growth, six cuts, stability, locomotion)."""
        return read_json(self.path / "eval.json", self._rebuild())

    @cached_property
    def model(self):
        """(NCA, payload) of model.pt."""
        from .nca import load_model

        path = require(self.path / "model.pt", self._rebuild())
        try:
            return load_model(path)
        except ValueError as e:
            raise CacheError(f"{e}; rebuild it with: {self._rebuild()}") from None

    @property
    def target(self) -> np.ndarray:
        """The target body (from config.json, no torch needed)."""
        from . import morphology

        return morphology.from_layers(self.config["target_layers"], self.config["target_shape_zyx"])

    @property
    def locomotion(self) -> dict | None:
        """eval.json's locomotion: original distance, and per cut damaged/regrown and ratios."""
        return self.eval.get("locomotion")

    def body(self, cut: str, which: str = "regrown") -> np.ndarray:
        """The damaged or regrown body of the evaluation's first trial after one cut (the body
        whose distance the locomotion record holds)."""
        return np.array(self.eval["damage"][cut][f"{which}_example"], np.uint8)


def load_regen(scale_name: str | None = None) -> dict:
    """The differentiable-regeneration runs, by body name (see ``regen_runs``), as RegenRun."""
    scale_name = scale_name or scale()
    paths = regen_runs(scale_name)
    papers = {t.name: t.paper for t in regen_targets("regen")} if scale_name == "cached" else {"tiny": PAPER_TARGETS[0]}
    tiny = "a toy run (softregen.train.tiny_run), remade by the SCALE=tiny notebook"
    return {n: RegenRun(n, Path(p), papers.get(n), tiny if scale_name == "tiny" else "")
            for n, p in paths.items()}


@dataclass(frozen=True)
class EvolvedRegenRun:
    """An evolutionary-regeneration run (``data/regen_evolved/<body>``: regen-evolve --locomotion;
    Table 1, Fig. 5), read when first used; a missing file raises CacheError naming it and the
    command that rebuilds it."""

    name: str
    path: Path
    paper: str | None = None
    rebuild: str = ""

    def _rebuild(self) -> str:
        return self.rebuild or f"make -f data.mk data/regen_evolved/{self.name}/locomotion.json"

    @cached_property
    def result(self) -> dict:
        """``regen_evolve.load_result``: best genome, target, damaged start, regrown body, table."""
        from . import regen_evolve

        for f in ("result.npz", "generations.csv", "config.json"):
            require(self.path / f, self._rebuild())
        try:
            return regen_evolve.load_result(self.path)
        except (OSError, KeyError, ValueError) as e:
            raise CacheError(f"corrupt cached result {self.path} ({e}); rebuild it with: {self._rebuild()}") from None

    @cached_property
    def config(self):
        """The run's RegenEvolutionConfig (config.json, written when the run starts)."""
        from .regen_evolve import RegenEvolutionConfig

        raw = read_json(self.path / "config.json", self._rebuild())
        try:
            return RegenEvolutionConfig.from_dict(raw["config"])
        except (KeyError, TypeError, ValueError) as e:
            raise CacheError(f"corrupt {self.path / 'config.json'} ({e}); rebuild it with: {self._rebuild()}") from None

    @property
    def finished(self) -> bool:
        """Every generation ran (result.npz is written at the end)."""
        return (self.path / "result.npz").exists()

    @property
    def generations(self):
        return self.result["generations"]

    @cached_property
    def history(self):
        """Best, mean and quartiles of the matched cells per generation: a finished run's
        generations.csv, or the generations an unfinished run's checkpoint holds."""
        from . import regen_evolve

        return self.generations if self.finished else regen_evolve.checkpointed_rows(self.path)

    @cached_property
    def locomotion(self) -> dict:
        """locomotion.json: original, damaged and regrown distance and the two ratios."""
        return read_json(self.path / "locomotion.json", self._rebuild())

    @cached_property
    def provenance(self) -> dict:
        return read_json(self.path / "provenance.json", self._rebuild())

    @property
    def target(self) -> np.ndarray:
        return self.result["target"]

    @property
    def damaged(self) -> np.ndarray:
        return self.result["start_types"]

    @property
    def regrown(self) -> np.ndarray:
        return self.result["regrown"]

    @property
    def matches(self) -> int:
        return int(self.result["best_matches"])

    @property
    def grid_cells(self) -> int:
        return int(self.result["grid_cells"])

    @property
    def similarity(self) -> float:
        """Matched cells of the growth grid as a fraction (the paper's Table 1 similarity)."""
        return self.matches / self.grid_cells


def _toy_evolved_regen(name: str, network: str, locomotion: bool) -> "EvolvedRegenRun":
    from . import cli

    folder = scratch_dir("regen_evolved_tiny") / name
    if not (folder / "result.npz").exists() or (locomotion and not (folder / "locomotion.json").exists()):
        argv = ["regen-evolve", "data/morphologies/walker.vxa", "--tiny", "--network", network,
                "--quiet", "--out", str(folder)]
        if cli.main(argv + (["--locomotion"] if locomotion else [])) != 0:
            raise RuntimeError(f"the toy regen-evolve run {name} failed")
    return EvolvedRegenRun(name, folder, PAPER_TARGETS[0], "the SCALE=tiny notebook remakes it")


def load_evolved_regen(scale_name: str | None = None, *, locomotion: bool = True,
                       every_network: bool = False) -> dict:
    """The evolutionary-regeneration runs by run name: ``data/regen_evolved/<body>[_<network>]``
    for the targets of ``regen_targets("regen_evolved")`` at SCALE=cached, the better network's
    run of each target (as Table 1 shows); with ``every_network``, every run started, finished
    or not (``EvolvedRegenRun.finished``, ``.history``). At SCALE=tiny one toy run of
    ``softregen regen-evolve --tiny`` on walker.vxa (with its locomotion if asked), and with
    ``every_network`` its LSTM twin, ``toy_lstm``."""
    scale_name = scale_name or scale()
    if scale_name == "tiny":
        out = {"toy": _toy_evolved_regen("toy", "ff", locomotion)}
        if every_network:
            out["toy_lstm"] = _toy_evolved_regen("toy_lstm", "lstm", locomotion)
        return out
    root = data_dir() / "regen_evolved"
    out = {}
    for t in regen_targets("regen_evolved"):
        if every_network:
            out.update({d.name: EvolvedRegenRun(d.name, d, t.paper) for d in _run_folders(root, t.name)
                        if (d / "config.json").exists()})
            continue
        # Of a target's runs with different network types, the one that regrew more cells: the
        # paper reports "the highest performing network type" (section 4.1.2).
        finished = _run_folders(root, t.name, FINISHED["regen_evolved"])
        runs = [EvolvedRegenRun(d.name, d, t.paper) for d in finished or _run_folders(root, t.name) or [root / t.name]]
        done = [r for r in runs if (r.path / "result.npz").exists()]
        best = max(done, key=lambda r: r.matches) if len(done) > 1 else (done or runs)[0]
        out[best.name] = best
    return out


# --- damage sweeps (issue 28; notebook fig_damage_sweeps) -----------------------------------------

METHOD_LABELS = {"differentiable": "differentiable (4.2)", "evolved": "evolved (4.1, left cut only)"}


def _toy_damage_sweep() -> Path:
    """A toy sweep at SCALE=tiny: a 10-step train-regen and the toy regen-evolve run on walker.vxa."""
    from . import cli

    root = scratch_dir("damage_sweep_tiny")
    model = root / "regen" / "model.pt"
    if not model.exists() and cli.main(["train-regen", "data/morphologies/walker.vxa", "--tiny", "--steps", "10",
                                        "--quiet", "--out", str(model.parent)]) != 0:
        raise RuntimeError("the toy train-regen run of the damage sweep failed")
    evolved = _toy_evolved_regen("toy", "ff", locomotion=False)
    out = root / "sweep"
    if not (out / "summary.json").exists() and cli.main(
            ["sweep-damage", str(model), "--evolved", str(evolved.path), "--tiny", "--quiet", "--out", str(out)]) != 0:
        raise RuntimeError("the toy damage sweep failed")
    return out


def load_damage_sweeps(scale_name: str | None = None) -> dict:
    """The damage sweeps by target name, each ``damage_sweep.load``'s dict plus ``paper`` (the
    paper target it stands for): ``data/damage_sweep/<target>/`` for the evolved targets with a
    finished sweep at SCALE=cached, one toy sweep (``toy``) at SCALE=tiny."""
    from . import damage_sweep

    scale_name = scale_name or scale()
    if scale_name == "tiny":
        return {"toy": {**damage_sweep.load(_toy_damage_sweep()), "paper": PAPER_TARGETS[0]}}
    out = {}
    for t in evolved_targets():
        path = data_dir() / "damage_sweep" / t.name
        if (path / "summary.json").exists():
            try:
                out[t.name] = {**damage_sweep.load(path), "paper": t.paper}
            except (OSError, ValueError) as e:
                raise CacheError(f"corrupt damage sweep {path} ({e}); rebuild it with: "
                                 f"make -f data.mk {path}/summary.json") from None
    if not out:
        raise CacheError(f"no damage sweep in {data_dir() / 'damage_sweep'}; make one with: "
                         "make -f data.mk damage-sweeps")
    return out


# --- regrowth while walking (softregen.walk_regrow; notebook fig_regrowth_while_walking) ----------

def _toy_walk_regrow() -> Path:
    """A toy walk at SCALE=tiny: a toy train-regen model, the six cuts, WalkRegrowConfig.tiny."""
    from . import cli
    from .damage import CUTS
    from .train import tiny_run

    root = scratch_dir("walk_regrow_tiny")
    out = root / "toy.json"
    if not out.exists():
        model = tiny_run(root / "regen") / "model.pt"
        import contextlib
        import io

        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = cli.main(["walk-regrow", str(model), *[a for c in CUTS for a in ("--damage", c)], "--tiny",
                           "--json", "--gif", str(root / "toy_left.gif")])
        if rc != 0:
            raise RuntimeError("the toy walk-regrow run failed")
        from .provenance import atomic_write_text

        atomic_write_text(out, buf.getvalue())
    return out


def load_walk_regrow(scale_name: str | None = None, variant: str = "") -> dict:
    """The walks with regrowth by target name (``data/walk_regrow/<variant>/<target>.json``, each
    with ``paper``, the paper target it stands for, and ``gif``, the left cut's GIF when there is
    one); at SCALE=tiny one toy walk (``toy``), whatever the variant. ``variant`` "fast": the
    walks that regrow four times as fast."""
    scale_name = scale_name or scale()
    if scale_name == "tiny":
        path = _toy_walk_regrow()
        return {"toy": {**read_json(path, "softregen walk-regrow --json"), "paper": PAPER_TARGETS[0],
                        "gif": path.parent / "toy_left.gif"}}
    out = {}
    for t in evolved_targets():
        path = data_dir() / "walk_regrow" / variant / f"{t.name}.json"
        if path.exists():
            res = read_json(path, "softregen walk-regrow --json (make -f data.mk walk-regrow)")
            if not isinstance(res, dict) or "robots" not in res:
                raise CacheError(f"{path}: not a walk-regrow record; rebuild it with: make -f data.mk {path}")
            gif = path.with_name(f"{t.name}_left.gif")
            out[t.name] = {**res, "paper": t.paper, "gif": gif if gif.exists() else None}
    if not out:
        raise CacheError(f"no walk in {data_dir() / 'walk_regrow'}; make them with: make -f data.mk walk-regrow")
    return out


# --- the side-view world (softregen.sim2d; notebook fig_side_view_2d) -----------------------------

# data/evolution/<ladder>_2d_<network>_p<population>_g<generations>_s<seed>: the runs in the world of
# issue 27 (the side_2d_* runs of issue 15, in the world before it, are not read), by the fitness
# ladder they were evolved with (data.mk): the top 20 % of a generation scored by the smallest
# distance over two steps (dt, dt/2) or three (dt, dt/2, dt/4)
SIDE_LADDERS = {"sidev2": ("over dt and dt/2", "side-view"), "sider3": ("over dt, dt/2 and dt/4", "side-view-robust")}
SIDE_REGEN = tuple(f"{ladder}_" for ladder in SIDE_LADDERS)  # data/regen_evolved/<side-view evolution run>_<network>


def load_side_view(scale_name: str | None = None, *, ladder: str = "sidev2", **toy) -> list[EvolutionRun]:
    """The side-view evolution runs of one fitness ladder (``SIDE_LADDERS``):
    ``data/evolution/<ladder>_2d_*`` at SCALE=cached (only the finished ones when any is
    finished), or at SCALE=tiny the toy runs of ``toy_evolution_runs(world="side", **toy)``."""
    scale_name = scale_name or scale()
    if ladder not in SIDE_LADDERS:
        raise ValueError(f"ladder must be one of {', '.join(SIDE_LADDERS)}, got {ladder!r}")
    if scale_name == "tiny":
        return [load_evolution_run(p) for p in toy_evolution_runs(dim=2, world="side", **toy)]
    root = data_dir() / "evolution"
    paths = sorted(p.parent for p in root.glob(f"{ladder}_2d_*_s*/generations.csv"))
    if not paths:
        raise CacheError(f"no {ladder}_2d_* side-view evolution runs under {root}; rebuild them with: "
                         f"make -f data.mk {SIDE_LADDERS[ladder][1]}")
    runs = [load_evolution_run(p) for p in paths]
    return [r for r in runs if r.finished] or runs


def best_grown_body(run: EvolutionRun) -> np.ndarray:
    """The body the run's best-ever genome grows (``softregen grow RUN``)."""
    from . import evolve, growth

    genome, gcfg, _ = evolve.load_genome(require(run.path / "best_genome.npz", run.rebuild))
    return growth.grow_one(genome, gcfg, history=False).morphology[0]


def load_side_regen(scale_name: str | None = None, *, source: EvolutionRun | None = None) -> dict:
    """The side-view regrowth runs by name: ``data/regen_evolved/sidev2_*`` and ``sider3_*``
    (one per fitness ladder) at SCALE=cached (``regen-evolve --world side --locomotion`` on a
    side-view walker, grown by its genome); at
    SCALE=tiny one toy run (``--tiny``) on the best body of the toy run ``source``."""
    scale_name = scale_name or scale()
    if scale_name == "tiny":
        from . import cli, morphology

        if source is None:
            raise ValueError("SCALE=tiny needs the toy evolution run to regrow (source=)")
        folder = scratch_dir("side_regen_tiny") / f"{source.name}_ff"
        body = morphology.save(best_grown_body(source), folder.parent / f"{source.name}.npy")
        if not (folder / "locomotion.json").exists():
            argv = ["regen-evolve", str(body), "--grown-by", str(source.path / "best_genome.npz"), "--tiny",
                    "--world", "side", "--locomotion", "--quiet", "--out", str(folder)]
            if cli.main(argv) != 0:
                raise RuntimeError(f"the toy regen-evolve run {folder.name} failed")
        return {folder.name: EvolvedRegenRun(folder.name, folder, None, "the SCALE=tiny notebook remakes it")}
    root = data_dir() / "regen_evolved"
    runs = {d.name: EvolvedRegenRun(d.name, d) for d in sorted(root.glob("side*"))
            if d.name.startswith(SIDE_REGEN) and (d / FINISHED["regen_evolved"]).exists()}
    if not runs:
        raise CacheError(f"no finished side-view regrowth run under {root}; rebuild it with: make -f data.mk side-view")
    return runs


def target_of(run_name: str) -> str:
    """The target body a run folder belongs to: ``biped_ff`` and ``biped_lstm`` -> ``biped``."""
    for suffix in ("_ff", "_lstm"):
        if run_name.endswith(suffix) and len(run_name) > len(suffix):
            return run_name[: -len(suffix)]
    return run_name


def regen_pairs(regen: dict, evolved: dict, *, by_paper: bool = False) -> list:
    """``[(name, EvolvedRegenRun, RegenRun)]``: each evolutionary-regeneration run with the
    differentiable run of the same target body (``load_evolved_regen``, ``load_regen``), for
    the figures that set the two side by side (paper Fig. 9). ``by_paper`` also pairs runs of
    different bodies that stand for the same paper target (the SCALE=tiny toys)."""
    papers = {r.paper: r for r in regen.values() if r.paper}
    out = []
    for name, ev in evolved.items():
        diff = regen.get(target_of(name))
        if diff is None and by_paper and ev.paper:
            diff = papers.get(ev.paper)
        if diff is not None:
            out.append((name, ev, diff))
    return out


# --- the pipeline's progress (issue 13's runs span sessions) ----------------------------------

def _progress_row(step: str, path: Path, done: int, total: int, unit: str, per: float | None,
                  complete: bool, spent_s: float | None = None) -> dict:
    left = None if complete or per is None else per * (total - done) / 3600
    state = "complete" if complete else ("unfinished" if done else "not started")
    return {"step": step, "run": path.name, "state": state,
            "done": done, "of": total, "unit": unit, "s_per_unit": None if per is None else float(f"{per:.3g}"),  # 3 digits: a toy run's are milliseconds
            "hours_spent": None if spent_s is None else round(spent_s / 3600, 4),
            "hours_left": None if left is None else round(left, 2)}


def _json_or_empty(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {}


def pipeline_status():
    """Where data.mk's paper pipeline stands (``make -f data.mk paper-status``): one row per run
    of its steps, with the generations or steps done, the seconds one took so far (the
    machine's speed and load included), the hours of compute spent (summed over the sessions a
    run spanned; one core each; pauses left out, ``campaign.compute_walls``) and the hours left
    at that rate (Fig. 4b's runs: its campaign's estimate). "unfinished" is a run
    stopped between sessions, or one still running: the files cannot tell."""
    import pandas as pd

    from . import campaign, growth, regen_evolve

    rows, root = [], data_dir()
    # 1. the rescored evolution runs. Fig. 4b's campaign holds most of them: those take its
    # estimate of the hours left (``campaign.status``), so that paper-status prints one figure
    # per run; any other run, the median generation times the generations left.
    fig4b = campaign.status(campaign.campaign("fig4b"), root / "evolution").set_index("run")["hours_left"]
    for path in sorted((root / "evolution").glob("robust_*")):
        total = int(_json_or_empty(path / "config.json").get("config", {}).get("generations", 0))
        table = pd.read_csv(path / "generations.csv") if (path / "generations.csv").exists() else pd.DataFrame()
        walls = campaign.compute_walls(table["wall_s"]) if len(table) else None  # pauses left out
        per = float(np.median(walls)) if len(table) else None
        complete = _json_or_empty(path / "provenance.json").get("status") == "complete" and len(table) == total
        row = _progress_row("1 evolution", path, len(table), total, "generation", per, complete,
                            float(walls.sum()) if len(table) else None)
        if path.name in fig4b.index and row["hours_left"] is not None and pd.notna(fig4b[path.name]):
            row["hours_left"] = float(fig4b[path.name])
        rows.append(row)
    picked = [s for s in TARGET_SLOTS if (root / "morphologies" / f"{s}.json").exists()]  # 2. the targets
    state = "complete" if len(picked) == 3 else "partial" if picked else "not started"
    rows.append({"step": "2 targets", "run": "morphologies", "state": state,
                 "done": len(picked), "of": 3, "unit": "target"})
    # 3. Table 1's runs: every picked target with both network types (data.mk's
    # REGEN_EVO_PAPER), started or not; a run not started is estimated at the rate of the
    # runs of its network type so far.
    planned = {f"{slot}_{net}" for slot in picked for net in growth.NETWORKS}
    found = {p.name for p in (root / "regen_evolved").glob("*_*") if p.name.split("_")[0] in TARGET_SLOTS}
    step3 = []
    for name in sorted(planned | found):
        path = root / "regen_evolved" / name
        total = int(_json_or_empty(path / "config.json").get("config", {}).get("generations", 0)) or \
            regen_evolve.RegenEvolutionConfig.paper().generations
        complete = (path / "result.npz").exists()
        done = total if complete else regen_evolve.checkpointed_generation(path) if path.is_dir() else 0
        busy = _json_or_empty(path / "provenance.json").get("generation_s_total") if complete else \
            regen_evolve.checkpointed_seconds(path)
        step3.append((path, done, total, busy / done if busy and done else None, complete, busy))
    rates = {net: [per for path, _, _, per, _, _ in step3 if per and path.name.endswith(f"_{net}")]
             for net in growth.NETWORKS}
    for path, done, total, per, complete, busy in step3:
        if per is None and rates.get(path.name.rsplit("_", 1)[-1]):
            per = float(np.median(rates[path.name.rsplit("_", 1)[-1]]))
        rows.append(_progress_row("3 regen-evolve", path, done, total, "generation", per, complete, busy))
    for slot in TARGET_SLOTS:  # 4. Tables 2-3's trainings
        path = root / "regen" / slot
        if not path.is_dir():
            if slot in picked:
                rows.append(_progress_row("4 train-regen", path, 0, 0, "step", None, False))
            continue
        loss = pd.read_csv(path / "loss.csv") if (path / "loss.csv").exists() else pd.DataFrame()
        complete = (path / "eval.json").exists()  # trained and evaluated
        budget = int(_json_or_empty(path / "config.json").get("config", {}).get("steps", 0))
        spent = float(loss["wall_s"].iloc[-1]) if len(loss) else None
        rows.append(_progress_row("4 train-regen", path, len(loss), len(loss) if complete else budget, "step",
                                  spent / len(loss) if spent else None, complete, spent))
    return pd.DataFrame(rows)
