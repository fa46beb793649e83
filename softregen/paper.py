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
from pathlib import Path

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
    path = require(path, rebuild)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise CacheError(f"corrupt cached result {path} ({e}); rebuild it with: {rebuild}") from None


def read_table(path, rebuild: str):
    """Read a cached CSV or parquet table."""
    import pandas as pd

    path = require(path, rebuild)
    try:
        return pd.read_parquet(path) if path.suffix == ".parquet" else pd.read_csv(path)
    except Exception as e:  # pandas raises many kinds for a damaged file
        raise CacheError(f"corrupt cached result {path} ({e}); rebuild it with: {rebuild}") from None


def save_figure(fig, name: str) -> Path:
    """Save a matplotlib figure as figures/<name>.png (and .pdf)."""
    out = figures_dir() / f"{name}.png"
    # No timestamps in the files, so regenerating an unchanged figure leaves git clean.
    fig.savefig(out, dpi=150, bbox_inches="tight", metadata={"Software": None})
    fig.savefig(out.with_suffix(".pdf"), bbox_inches="tight", metadata={"CreationDate": None})
    return out


def save_table(df, name: str, floatfmt: str = ".3g") -> Path:
    """Save a pandas table as figures/<name>.csv and figures/<name>.md."""
    out = figures_dir() / f"{name}.csv"
    df.to_csv(out, index=False)
    out.with_suffix(".md").write_text(df.to_markdown(index=False, floatfmt=floatfmt) + "\n")
    return out


def plot_fitness_by_network(ax, runs, labels: dict, colours: dict):
    """Best fitness so far over generations, mean over the runs of each network with a
    bootstrapped 95 % CI (Figs. 3b and 4b); returns the final values as a table.

    ``runs``: ``evolve.RunResult`` objects; ``labels`` and ``colours``: by network name.
    """
    import pandas as pd

    from .evolve import fitness_curve

    rows = []
    for net, label in labels.items():
        tables = [r.generations for r in runs if r.config.network == net]
        if not tables:
            continue
        c = fitness_curve(tables)
        ax.plot(c["generation"], c["mean"], color=colours[net], label=f"{label} ({len(tables)} runs)")
        ax.fill_between(c["generation"], c["low"], c["high"], color=colours[net], alpha=0.25, lw=0)
        rows.append({"network": label, "runs": len(tables), "generations": len(c),
                     "final mean best": c["mean"].iloc[-1], "CI low": c["low"].iloc[-1],
                     "CI high": c["high"].iloc[-1]})
    ax.set_xlabel("generation")
    ax.legend(fontsize=8)
    return pd.DataFrame(rows)


def toy_evolution_runs(name: str, dim: int, networks, seeds=(0, 1), **toy) -> list[Path]:
    """SCALE=tiny stand-ins for the evolution runs of Figs. 3-4: one short run per network and
    seed in the notebook's scratch folder (``toy``: EvolutionConfig overrides, which include
    ``sim_time`` and ``settle_time``), each with its best robot's trajectory as
    ``softregen grow --trajectory`` records it. Returns the run folders."""
    import shutil

    from . import evolve

    root = scratch_dir(name)
    paths = []
    for net in networks:
        for seed in seeds:
            out = root / f"{dim}d_{net}_s{seed}"
            shutil.rmtree(out, ignore_errors=True)
            evolve.run(evolve.EvolutionConfig.paper(dim, net, **toy), seed, out, progress=False)
            r = evolve.load_run(out)
            body = r.best["morphology"][int(r.best["best_generation"])]
            if body.any():
                evolve.save_trajectory(out / "best_trajectory.npz", body, dim, record_every=50,
                                       sim_time=toy["sim_time"], settle_time=toy["settle_time"])
            paths.append(out)
    return sorted(paths)


def regen_runs(scale_name: str) -> dict:
    """The differentiable-regeneration runs the notebooks of Figs. 6-8 and Tables 2-3 read, by
    name: ``data/regen/<body>`` at SCALE=cached, one toy run trained in a scratch folder at
    SCALE=tiny (shared by those notebooks)."""
    from . import train

    if scale_name == "tiny":
        return {"tiny": train.tiny_run(scratch_dir("regen_tiny"), steps=10)}
    return {name: data_dir() / "regen" / name for name in train.REGEN_TARGETS}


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
