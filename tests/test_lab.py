"""The notebooks as a reader opens them: in JupyterLab (`make lab`) and as pages (`make`).

A Jupyter server from .venv, started headless on a free local port, must serve every
notebooks/*.py as a notebook (jupytext's contents manager) and save it back to the .py alone,
unchanged; the index of the pages must list every notebook, in the order of the paper.
"""

from __future__ import annotations

import copy
import html.parser
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path

import jupytext
import nbformat
import pytest
from jupytext.config import load_jupytext_config

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.py"))
LAB_INSTALL = "make lab-setup (or: pip install -e '.[lab]')"

sys.path.insert(0, str(ROOT / "tools"))
try:
    import pages
finally:
    sys.path.pop(0)


def _as_lab_saves_it(nb: dict) -> dict:
    """What JupyterLab sends back after a notebook was run: kernel and language metadata,
    execution counts, outputs, per-cell timing metadata, collapsed headings."""
    nb = copy.deepcopy(nb)
    nb["metadata"]["kernelspec"] = {"name": "softregen", "display_name": "Python 3 (softregen .venv)",
                                    "language": "python"}
    nb["metadata"]["language_info"] = {"name": "python", "version": "3.11.7"}
    for i, cell in enumerate(nb["cells"]):
        if cell["cell_type"] == "markdown":
            cell["metadata"]["jp-MarkdownHeadingCollapsed"] = True
        if cell["cell_type"] == "code":
            cell["execution_count"] = i + 1
            cell["outputs"] = [{"output_type": "stream", "name": "stdout", "text": "out\n"}]
            cell["metadata"]["execution"] = {"iopub.status.busy": "2026-01-01T00:00:00.000Z"}
            cell["metadata"]["scrolled"] = True
    return nb


def _cells(nb) -> list[tuple]:
    return [(c["cell_type"], c["source"], tuple(c.get("metadata", {}).get("tags", ()))) for c in nb["cells"]]


# --- the jupytext configuration (no server needed) -------------------------------------------

@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_saving_a_run_notebook_leaves_its_py_unchanged(path):
    """jupytext.toml: what JupyterLab saves after a run (kernel, outputs) writes the same .py."""
    config = load_jupytext_config(str(path.parent))
    assert config is not None, "jupytext.toml is not found from notebooks/"
    text = path.read_text()
    nb = _as_lab_saves_it(jupytext.reads(text, fmt="py:percent"))
    assert jupytext.writes(nbformat.from_dict(nb), fmt="py:percent", config=config) == text


def test_jupytext_config_pairs_nothing():
    """No paired format is configured, so saving never writes an .ipynb beside the .py."""
    config = load_jupytext_config(str(ROOT / "notebooks"))
    for path in NOTEBOOKS:
        assert config.default_formats(str(path)) is None


# --- a Jupyter server from .venv --------------------------------------------------------------

def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    def __init__(self, url: str, token: str, proc: subprocess.Popen, log: Path):
        self.url, self.token, self.proc, self.log = url, token, proc, log

    def request(self, path: str, method: str = "GET", body=None, timeout: float = 60):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path, data=data, method=method,
                                     headers={"Authorization": f"token {self.token}",
                                              "Content-Type": "application/json"})
        with urllib.request.urlopen(req, timeout=timeout) as r:
            text = r.read().decode()
            return r.status, (json.loads(text) if text else None)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    """`jupyter server` on the repository, bound to 127.0.0.1 on a free port, with a token, and
    with the user's own Jupyter config and runtime folders replaced by empty ones (the .venv's
    own config, where jupytext and lab-setup register themselves, still applies)."""
    pytest.importorskip("jupyterlab", reason=f"JupyterLab is not installed; install it with: {LAB_INSTALL}")
    home = tmp_path_factory.mktemp("jupyter")
    env = dict(os.environ, JUPYTER_CONFIG_DIR=str(home / "config"), JUPYTER_DATA_DIR=str(home / "data"),
               JUPYTER_RUNTIME_DIR=str(home / "runtime"), JUPYTER_PLATFORM_DIRS="1")
    port, token = _free_port(), secrets.token_hex(16)
    log = home / "server.log"
    cmd = [sys.executable, "-m", "jupyter_server", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
           "--ServerApp.port_retries=0", "--ServerApp.open_browser=False", "--ServerApp.allow_root=True",
           f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={ROOT}"]
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
    srv = Server(f"http://127.0.0.1:{port}", token, proc, log)
    try:
        deadline = time.monotonic() + 180
        while True:
            if proc.poll() is not None:
                pytest.fail(f"jupyter server exited with {proc.returncode}:\n{log.read_text()[-3000:]}")
            try:
                if srv.request("/api/status", timeout=5)[0] == 200:
                    break
            except (urllib.error.URLError, ConnectionError, TimeoutError):
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"jupyter server did not answer within 180 s:\n{log.read_text()[-3000:]}")
            time.sleep(0.5)
        yield srv
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=30)


def test_contents_api_serves_a_py_notebook_as_a_notebook(server):
    status, model = server.request("/api/contents/notebooks/fig_cell_types.py?type=notebook&content=1")
    assert status == 200
    assert model["type"] == "notebook" and model["format"] == "json"
    nb = nbformat.from_dict(model["content"])
    nbformat.validate(nb)
    expected = jupytext.read(ROOT / "notebooks" / "fig_cell_types.py")
    assert _cells(nb) == _cells(expected)
    assert any("parameters" in tags for _, _, tags in _cells(nb)), "the parameters cell lost its tag"


def test_saving_through_the_server_writes_the_py_alone(server):
    """A notebook opened and saved after a run writes one .py, byte for byte the original."""
    src = ROOT / "notebooks" / "fig_cell_types.py"
    _, model = server.request("/api/contents/notebooks/fig_cell_types.py?type=notebook&content=1")
    folder = ROOT / "build" / f"test_lab_{secrets.token_hex(4)}"  # under the repository's jupytext.toml
    folder.mkdir(parents=True)
    try:
        rel = folder.relative_to(ROOT).as_posix()
        status, _ = server.request(f"/api/contents/{rel}/fig_cell_types.py", method="PUT",
                                   body={"type": "notebook", "format": "json",
                                         "content": _as_lab_saves_it(model["content"])})
        assert status in (200, 201)
        assert sorted(p.name for p in folder.iterdir()) == ["fig_cell_types.py"]
        assert (folder / "fig_cell_types.py").read_text() == src.read_text()
    finally:
        shutil.rmtree(folder, ignore_errors=True)


def _lab_setup_done() -> bool:
    return (Path(sys.prefix) / "share" / "jupyter" / "kernels" / "softregen" / "kernel.json").exists()


def test_lab_setup_kernel_is_the_default_and_runs_the_venv_python(server):
    if not _lab_setup_done():
        pytest.skip(f"the softregen kernel is not registered; run: {LAB_INSTALL.split(' (')[0]}")
    _, specs = server.request("/api/kernelspecs")
    assert specs["default"] == "softregen"
    argv = specs["kernelspecs"]["softregen"]["spec"]["argv"]
    assert Path(argv[0]).resolve() == Path(sys.executable).resolve()


def test_lab_opens_py_files_as_notebooks(server):
    if not _lab_setup_done():
        pytest.skip(f"JupyterLab's settings are not installed; run: {LAB_INSTALL.split(' (')[0]}")
    # tools/lab/overrides.json changes the defaults in the schemas that JupyterLab is served
    def default(plugin, key):
        return server.request(f"/lab/api/settings/@jupyterlab/{plugin}")[1]["schema"]["properties"][key]["default"]

    assert default("docmanager-extension:plugin", "defaultViewers")["python"] == "Jupytext Notebook"
    assert default("notebook-extension:tracker", "autoStartDefaultKernel") is True


# --- the pages and their index ------------------------------------------------------------------

_PNG = ("iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mP8z8DwHwAFBQIAX8jx0gAAAABJRU5ErkJggg==")


def _executed(folder: Path, name: str, heading: str | None, about: str = "") -> Path:
    """A small executed notebook: a markdown heading and a code cell with a PNG output."""
    cells = []
    if heading is not None:
        cells.append(nbformat.v4.new_markdown_cell(f"# {heading}\n\n{about}\n\n## A section"))
    code = nbformat.v4.new_code_cell("plot()", execution_count=1)
    code.outputs = [nbformat.v4.new_output("display_data", data={"image/png": _PNG, "text/plain": "<Figure>"})]
    cells.append(code)
    path = folder / f"{name}.ipynb"
    nbformat.write(nbformat.v4.new_notebook(cells=cells), path)
    return path


class _Links(html.parser.HTMLParser):
    def __init__(self):
        super().__init__()
        self.links, self._href = [], None

    def handle_starttag(self, tag, attrs):
        if tag == "a":
            self._href = dict(attrs).get("href")
            self.links.append([self._href, ""])

    def handle_data(self, data):
        if self._href is not None:
            self.links[-1][1] += data

    def handle_endtag(self, tag):
        if tag == "a":
            self._href = None


def test_every_notebook_is_in_the_paper_order():
    names = {p.stem for p in NOTEBOOKS}
    missing = sorted(names - set(pages.PAPER_ORDER))
    assert not missing, f"add {missing} to PAPER_ORDER in tools/pages.py"
    assert len(set(pages.PAPER_ORDER)) == len(pages.PAPER_ORDER)


def test_index_lists_every_notebook_with_its_title_in_paper_order(tmp_path):
    first, last = pages.PAPER_ORDER[0], pages.PAPER_ORDER[-1]
    nbs = [_executed(tmp_path, last, "The last one"),
           _executed(tmp_path, "fig_zz_new", "A notebook not in the list", about="Its *own* text."),
           _executed(tmp_path, first, "Cell types & <materials>", about="About `data/`."),
           _executed(tmp_path, "fig_aa_untitled", None)]
    out = pages.write_index(nbs, tmp_path / "index.html")
    parser = _Links()
    parser.feed(out.read_text())
    assert parser.links == [
        [f"{first}.html", "Cell types & <materials>"],
        [f"{last}.html", "The last one"],
        ["fig_aa_untitled.html", "fig_aa_untitled"],      # no heading: its name
        ["fig_zz_new.html", "A notebook not in the list"],
    ]
    text = out.read_text()
    assert "<code>data/</code>" in text and "<em>own</em>" in text  # the paragraph, as Markdown
    assert "A section" not in text


def test_index_of_every_notebook_lists_them_all(tmp_path):
    nbs = [_executed(tmp_path, p.stem, p.stem.replace("_", " ")) for p in NOTEBOOKS]
    parser = _Links()
    parser.feed(pages.write_index(nbs, tmp_path / "index.html").read_text())
    listed = [href for href, _ in parser.links]
    assert sorted(listed) == sorted(f"{p.stem}.html" for p in NOTEBOOKS)
    assert listed == [f"{n}.html" for n in pages.PAPER_ORDER if n in {p.stem for p in NOTEBOOKS}] + \
        [f"{n}.html" for n in sorted({p.stem for p in NOTEBOOKS} - set(pages.PAPER_ORDER))]


def test_page_embeds_its_figures_and_loads_nothing(tmp_path):
    nb = _executed(tmp_path, "fig_x", "A figure")
    text = pages.write_page(nb, tmp_path / "fig_x.html").read_text()
    assert f"data:image/png;base64,{_PNG}" in text
    assert "<title>A figure</title>" in text
    assert 'href="index.html"' in text
    parser = html.parser.HTMLParser()
    srcs = []
    parser.handle_starttag = lambda tag, attrs: srcs.extend(
        v for k, v in attrs if k in ("src",) or (tag == "link" and k == "href"))
    parser.feed(text)
    assert all(s.startswith("data:") for s in srcs), srcs


def test_build_writes_only_the_pages_that_are_out_of_date(tmp_path):
    nbs = [_executed(tmp_path, name, name) for name in ("fig_a", "fig_b", "table_c")]
    index, template = tmp_path / "index.html", tmp_path / "page.html.j2"
    template.write_text("")
    build = lambda: sorted(p.name for p in pages.build(nbs, index, tools=[template]))  # noqa: E731

    def age(path, seconds):
        t = time.time() - seconds
        os.utime(path, (t, t))

    for p in [template, *nbs]:
        age(p, 300)
    assert build() == ["fig_a.html", "fig_b.html", "index.html", "table_c.html"]
    assert build() == []                                  # nothing changed: nothing written
    for p in tmp_path.glob("*.html"):
        age(p, 200)
    age(nbs[1], 100)                                      # fig_b re-executed since its page
    assert build() == ["fig_b.html", "index.html"]
    (tmp_path / "table_c.html").unlink()
    assert build() == ["index.html", "table_c.html"]
    for p in tmp_path.glob("*.html"):
        age(p, 50)
    age(template, 0)                                      # the template changed: every page
    assert build() == ["fig_a.html", "fig_b.html", "index.html", "table_c.html"]
    assert build() == []


def test_pages_cli_reports_a_missing_notebook(tmp_path, capsys):
    assert pages.main(["page", str(tmp_path / "nope.ipynb"), "--out", str(tmp_path / "x.html")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("pages: no such executed notebook") and "\n" not in err
    assert not (tmp_path / "x.html").exists()


def test_pages_cli_reports_a_broken_notebook(tmp_path, capsys):
    bad = tmp_path / "fig_bad.ipynb"
    bad.write_text("{ not json")
    assert pages.main(["index", str(bad), "--out", str(tmp_path / "index.html")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"pages: cannot read {bad}") and "\n" not in err
