"""Every subcommand, fed bad files and impossible settings, refuses in one line and leaves nothing.

The cases are ``tools/bad_inputs.py``'s (which prints their counts before and after a change):
for each place a command reads a file (its arguments, and the files of a run folder it resumes)
an empty file, the file cut short at several lengths, random bytes and valid files of other
kinds; and option values out of range. Each runs in-process on a fresh copy of its inputs; a
few run as real processes too.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from softregen import cli

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import bad_inputs  # noqa: E402


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    return bad_inputs.build_fixtures(tmp_path_factory.mktemp("fixtures"))


@pytest.fixture(scope="module")
def catalogue(fixtures):
    return bad_inputs.cases(fixtures)


def _subcommands() -> list[str]:
    return sorted(cli.build_parser()._subparsers._group_actions[0].choices)


def test_the_catalogue_covers_every_subcommand(catalogue):
    missing = set(_subcommands()) - {c.command for c in catalogue}
    assert not missing, f"add bad-input cases for {sorted(missing)} to tools/bad_inputs.py"
    labels = {c.label.split(": ")[-1].split(" of ")[0] for c in catalogue}
    assert {"empty", "cut to 1", "random bytes", "a model.pt", "a .npy body"} <= labels


@pytest.mark.parametrize("command", _subcommands())
def test_bad_inputs_exit_2_with_one_line_and_leave_nothing(command, fixtures, catalogue, tmp_path):
    todo = [c for c in catalogue if c.command == command]
    assert todo
    bad = []
    for i, case in enumerate(todo):
        r = bad_inputs.run_case(case, fixtures, tmp_path / f"{i:03d}")
        lines = r.stderr.strip().splitlines()
        ok = (r.rc == 2 and not r.traceback and not r.hung and not r.changed and len(lines) == 1
              and lines[0].startswith(f"softregen {command}: error: "))
        if ok and (case.files or case.edits) and ": " in case.label:  # a bad file is named
            ok = Path(case.label.split(": ")[0]).name in lines[0]
        if not ok:
            bad.append(f"{case.label}: rc {r.rc}, changed {r.changed}, stderr {r.stderr[-300:]!r}")
    assert not bad, f"{len(bad)} of {len(todo)} cases:\n" + "\n".join(bad)


def test_a_bad_file_message_names_it_and_says_what_to_do(fixtures, tmp_path):
    case = next(c for c in bad_inputs.cases(fixtures)
                if c.command == "evolve" and c.label.startswith("evo_stopped/checkpoint.npz: cut to 16"))
    r = bad_inputs.run_case(case, fixtures, tmp_path / "w")
    assert str(tmp_path / "w" / "evo_stopped" / "checkpoint.npz") in r.stderr
    assert "truncated" in r.stderr and "delete it to restart the run from generation 0" in r.stderr


def _run(*args, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "SOFTREGEN_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, "-m", "softregen", *map(str, args)], capture_output=True, text=True,
                          cwd=cwd, env=env, timeout=300)


def test_real_processes_refuse_in_one_line(fixtures, tmp_path):
    import shutil

    (tmp_path / "empty.npy").write_bytes(b"")
    run = shutil.copytree(fixtures / "evo_stopped", tmp_path / "run")
    good = (run / "checkpoint.npz").read_bytes()
    (run / "checkpoint.npz").write_bytes(good[: len(good) // 2])  # a copy killed half-way
    before = sorted((p.name, p.stat().st_mtime_ns) for p in run.iterdir())
    results = [
        _run("simulate", tmp_path / "empty.npy", "--quiet", cwd=tmp_path),
        _run("evolve", "--dim", "3", "--fitness", "stand-in", "--population", "8", "--generations", "3",
             "--seed", "0", "--quiet", "--out", run, cwd=tmp_path),
        _run("evolve", "--dim", "2", "--seed", "0", "--sim-time", "0", "--out", tmp_path / "new", cwd=tmp_path),
    ]
    for r in results:
        assert r.returncode == 2 and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert "empty" in results[0].stderr and "truncated" in results[1].stderr and "--sim-time" in results[2].stderr
    assert sorted((p.name, p.stat().st_mtime_ns) for p in run.iterdir()) == before  # the run keeps its files
    assert not (tmp_path / "new").exists()


def test_a_command_failing_late_removes_what_it_wrote(fixtures, tmp_path, monkeypatch, capsys):
    from softregen import view

    def half_written(fig, path, **kw):
        Path(path).parent.mkdir(parents=True)
        Path(path).write_text("<html>")
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(view, "write_html", half_written)
    out = tmp_path / "new" / "deeper" / "v.html"
    assert cli.main(["view", str(fixtures / "body.npy"), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.strip() == f"softregen view: error: {out}: No space left on device"
    assert not (tmp_path / "new").exists()  # the folders made for it go too


def test_a_new_run_folder_that_reached_a_checkpoint_is_kept(tmp_path):
    made = tmp_path / "run"
    made.mkdir()
    (made / "checkpoint.npz").write_bytes(b"x")
    other = tmp_path / "out.json"
    other.write_text("{}")
    cli._remove_new([made, other])
    assert (made / "checkpoint.npz").exists() and not other.exists()


def _refused(argv, capsys) -> str:
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1
    return lines[0]


def test_option_values_out_of_range_name_the_range(capsys):
    assert _refused(["regrow", "m.pt", "--damage", "left", "--threads", "0"], capsys) == \
        "softregen regrow: error: argument --threads: must be >= 1, got 0 (see softregen regrow --help)"
    assert "must be in [0, 1], got 1.5" in _refused(["train-regen", "t.npy", "--out", "o", "--stop-similarity",
                                                     "1.5"], capsys)
    assert "must be > 0 s, got inf" in _refused(["simulate", "r.npy", "--sim-time", "inf"], capsys)
    assert "'x' is not a whole number" in _refused(["evolve", "--dim", "2", "--seed", "0", "--out", "o",
                                                    "--generations", "x"], capsys)
    assert "invalid choice" in _refused(["evolve", "--dim", "4", "--seed", "0", "--out", "o"], capsys)
