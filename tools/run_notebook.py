"""Execute one jupytext py:percent notebook and save the executed .ipynb.

    python tools/run_notebook.py notebooks/fig_x.py --out build/notebooks/fig_x.ipynb

The notebook runs with the repository root as its working directory. Its `parameters` cell
reads SCALE ("cached" by default, "tiny" in CI) and the data/figures folders from the
environment, so the same file regenerates the paper's figure or exercises a toy run.
A failing cell makes this exit non-zero and names the cell.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import jupytext
import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[1]


def run(path: Path, out: Path | None, timeout: int = 3600) -> float:
    nb = jupytext.read(path)
    client = NotebookClient(nb, timeout=timeout, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT)}})
    t0 = time.perf_counter()
    try:
        client.execute()
    finally:
        if out is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            tmp = out.with_name(out.name + ".tmp")
            nbformat.write(nb, tmp)
            os.replace(tmp, out)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("notebook", type=Path)
    p.add_argument("--out", type=Path, default=None, help="where to write the executed .ipynb")
    p.add_argument("--timeout", type=int, default=3600, help="seconds per cell")
    args = p.parse_args(argv)
    if not args.notebook.exists():
        print(f"run_notebook: no such notebook {args.notebook}", file=sys.stderr)
        return 2
    try:
        secs = run(args.notebook, args.out, args.timeout)
    except CellExecutionError as e:
        print(f"run_notebook: {args.notebook} failed:\n{e}", file=sys.stderr)
        return 1
    print(f"{args.notebook}: ok in {secs:.1f} s (SCALE={os.environ.get('SCALE', 'cached')})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
