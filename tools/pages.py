"""Pages to read: each executed notebook as a self-contained HTML page, and an index of them.

    python tools/pages.py build build/notebooks/*.ipynb --index build/notebooks/index.html
    python tools/pages.py page build/notebooks/fig_x.ipynb --out build/notebooks/fig_x.html
    python tools/pages.py index build/notebooks/*.ipynb --out build/notebooks/index.html

A page is nbconvert's JupyterLab-style HTML of the executed notebook, with its outputs and
figures embedded (nothing is loaded from elsewhere), so it can be read anywhere, sent or
archived on its own. The index lists the notebooks with their titles (each one's first
markdown heading) in the order of the paper, `PAPER_ORDER`; a notebook not listed there
comes after them, by name.

`build` (what `make` runs) writes, in one process, the page of each notebook whose page is
missing or older than the notebook or than this script and its templates, then the index when
anything changed; with nothing to do it returns before importing nbconvert.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

TEMPLATES = Path(__file__).resolve().parent / "pages"

# The notebooks in the order their figure or table appears in the paper, then those beyond it;
# add a new notebook here (tests/test_lab.py checks that every notebook under notebooks/ is).
PAPER_ORDER = (
    "fig_cell_types",              # section 2.1: the cell types and a morphology
    "fig_evolution_2d",            # Fig. 3
    "fig_evolution_3d",            # Fig. 4
    "fig_targets",                 # section 4: the three regeneration targets, picked by rule
    "table_evolved_regeneration",  # Table 1
    "fig_evolved_regeneration",    # Fig. 5
    "fig_training_curves",         # Fig. 6
    "fig_growth_nca",              # Fig. 7
    "fig_regeneration",            # Fig. 8
    "table_locomotion_recovery",   # Table 2
    "table_similarity",            # Table 3
    "fig_locomotion_recovery",     # Fig. 9
    "table_paper_comparison",      # beyond the paper: its numbers beside ours
    "fig_animations",              # beyond the paper: the robots of Figs. 3, 4 and 8 in motion
    "fig_sim_fidelity",            # beyond the paper: the simulator against Voxelyze
    "fig_side_view_2d",            # beyond the paper: 2D walkers seen from the side (softregen.sim2d)
    "fig_damage_sweeps",           # beyond the paper: regrowth against the share of the body removed
    "fig_regrowth_while_walking",  # beyond the paper: a robot cut in mid-stride regrows as it walks
)

class PageError(ValueError):
    """An executed notebook that cannot be read."""


def read(path: Path):
    """An executed notebook; PageError (one line, naming the file) when it cannot be read."""
    import nbformat

    try:
        return nbformat.read(path, as_version=4)
    except (OSError, ValueError, KeyError, AttributeError, nbformat.ValidationError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else ""
        raise PageError(f"cannot read {path} as a notebook ({type(e).__name__}: {first[:200]})") from None


_HEADING = re.compile(r"^\s{0,3}#{1,6}\s+(.+?)\s*#*\s*$")


@dataclass(frozen=True)
class Entry:
    """One notebook as the index lists it."""

    name: str   # the notebook's stem, e.g. fig_cell_types
    title: str  # its first markdown heading (the name when it has none)
    about: str  # the paragraph under that heading, as HTML ("" when there is none)
    page: str   # the page's file name, relative to the index


def title_and_about(nb) -> tuple[str | None, str]:
    """The first markdown heading of a notebook, and the paragraph that follows it (Markdown)."""
    for cell in nb.cells:
        if cell.cell_type != "markdown":
            continue
        lines = cell.source.splitlines()
        for i, line in enumerate(lines):
            m = _HEADING.match(line)
            if m:
                rest = "\n".join(lines[i + 1:]).strip()
                about = re.split(r"\n\s*\n", rest)[0] if rest else ""
                return m.group(1), "" if _HEADING.match(about) else about
    return None, ""


def paper_order(names) -> list[str]:
    """``names`` sorted into the paper's order; those not in PAPER_ORDER last, by name."""
    rank = {n: i for i, n in enumerate(PAPER_ORDER)}
    return sorted(names, key=lambda n: (rank.get(n, len(rank)), n))


def entries(notebooks) -> list[Entry]:
    """Index entries for executed notebooks (paths to .ipynb files), in the paper's order."""
    from nbconvert.filters import markdown2html

    by_name = {Path(p).stem: Path(p) for p in notebooks}
    out = []
    for name in paper_order(by_name):
        title, about = title_and_about(read(by_name[name]))
        out.append(Entry(name=name, title=title or name, about=markdown2html(about) if about else "",
                         page=f"{name}.html"))
    return out


def _write(out: Path, text: str) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, out)


def write_page(notebook: Path, out: Path) -> Path:
    """Write one executed notebook as a self-contained HTML page."""
    from nbconvert import HTMLExporter

    nb = read(notebook)
    title, _ = title_and_about(nb)
    nb.metadata["title"] = title or notebook.stem
    exporter = HTMLExporter(template_name="lab", template_file=str(TEMPLATES / "page.html.j2"),
                            embed_images=True)
    body, _ = exporter.from_notebook_node(nb, resources={"metadata": {"name": notebook.stem}})
    _write(out, body)
    return out


def write_index(notebooks, out: Path, heading: str = "softregen: the paper's notebooks") -> Path:
    """Write the index page listing ``notebooks`` (executed .ipynb files) in the paper's order."""
    import jinja2

    env = jinja2.Environment(loader=jinja2.FileSystemLoader(TEMPLATES), autoescape=True)
    html = env.get_template("index.html.j2").render(heading=heading, notebooks=entries(notebooks))
    _write(out, html)
    return out


def _outdated(out: Path, sources) -> bool:
    """Whether ``out`` is missing or older than any of ``sources`` (as make decides)."""
    if not out.exists():
        return True
    return out.stat().st_mtime < max(Path(s).stat().st_mtime for s in sources)


def build(notebooks, index: Path, tools=None) -> list[Path]:
    """Write the page (beside it, as .html) of every notebook whose page is out of date, then
    the index if it is out of date or a page was written. Returns the files written.

    ``tools``: files whose change makes every page out of date (default: this script and its
    templates)."""
    notebooks = [Path(p) for p in notebooks]
    if tools is None:
        tools = [Path(__file__).resolve(), *sorted(TEMPLATES.glob("*.j2"))]
    written = [write_page(nb, nb.with_suffix(".html")) for nb in notebooks
               if _outdated(nb.with_suffix(".html"), [nb, *tools])]
    if written or _outdated(index, [*notebooks, *tools]):
        written.append(write_index(notebooks, index))
    return written


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    every = sub.add_parser("build", help="the pages that are out of date, and the index")
    every.add_argument("notebooks", type=Path, nargs="+")
    every.add_argument("--index", type=Path, required=True)
    page = sub.add_parser("page", help="one executed notebook as an HTML page")
    page.add_argument("notebook", type=Path)
    page.add_argument("--out", type=Path, required=True)
    index = sub.add_parser("index", help="the index page of executed notebooks")
    index.add_argument("notebooks", type=Path, nargs="+")
    index.add_argument("--out", type=Path, required=True)
    args = p.parse_args(argv)

    paths = [args.notebook] if args.command == "page" else args.notebooks
    for path in paths:
        if not path.is_file():
            print(f"pages: no such executed notebook {path}", file=sys.stderr)
            return 2
    try:
        if args.command == "build":
            written = build(args.notebooks, args.index)
            if written:
                print(f"pages: wrote {len(written) - 1} pages and {args.index}")
        elif args.command == "page":
            write_page(args.notebook, args.out)
        else:
            write_index(args.notebooks, args.out)
    except PageError as e:
        print(f"pages: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
