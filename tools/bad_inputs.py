"""Feed every subcommand bad files and impossible settings, and count what goes wrong.

Each case is one command line of the CLI run in-process (``softregen.cli.main``, stderr
captured) on a fresh copy of its inputs: an empty file, a file cut short at several lengths,
random bytes, or a valid file of another kind, in every place a command reads a file (its
arguments and the files of a run folder it resumes), and settings out of range. A case is
clean when the command exits non-zero with exactly one line on stderr, no traceback, and its
folder (inputs and outputs) exactly as before. Otherwise it counts as a traceback (an exception
out of ``main``, or "Traceback" on stderr), a silent success (exit 0), a leftover (a file
written, changed or removed) or a message that is not one line.

    python tools/bad_inputs.py [--work DIR] [--only SUBCOMMAND] [--list]

prints one row per subcommand. ``tests/test_bad_inputs.py`` runs the same cases. The fixtures
(a tiny trained model, evolution and regeneration runs) take about half a minute to build.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass(frozen=True)
class Case:
    """One bad input: a command line whose ``{}`` fields name files in the case's folder."""

    command: str  # the subcommand it exercises
    label: str  # what is bad, in words
    argv: tuple  # the command line; "{w}" is the case's folder, "{f}" the fixtures'
    files: dict = field(default_factory=dict)  # name in the case folder -> bytes, or a fixture folder to copy
    edits: dict = field(default_factory=dict)  # name (inside a copied folder) -> bytes written over it


@dataclass
class Outcome:
    case: Case
    rc: int | None
    stderr: str
    traceback: bool
    changed: list  # files new, changed or removed
    hung: bool = False  # stopped after the time limit

    @property
    def kind(self) -> str:
        if self.hung:
            return "hang"
        if self.traceback:
            return "traceback"
        if self.rc == 0:
            return "silent success"
        if self.changed:
            return "leftover"
        if len(self.stderr.strip().splitlines()) != 1:
            return "not one line"
        return "clean"


# --- fixtures: one valid file of each kind ----------------------------------------------------

def _body7() -> np.ndarray:
    """A 7x7x7 four-legged body of every material (regen-evolve needs 7x7x7)."""
    m = np.zeros((7, 7, 7), np.uint8)
    m[2:4, 1:6, 1:6] = 1
    m[3, 2:5, 2:5] = 2
    for y, x in ((1, 1), (1, 5), (5, 1), (5, 5)):
        m[0:2, y, x] = 3 if x == 1 else 4
    return m


def _npz(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)
    return buf.getvalue()


def _quiet_main(argv) -> int:
    from softregen import cli

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()) as err:
        rc = cli.main([str(a) for a in argv])
    if rc != 0:
        raise RuntimeError(f"fixture command {argv} failed ({rc}): {err.getvalue()[-500:]}")
    return rc


def build_fixtures(root) -> Path:
    """Valid files of every kind the package reads, and run folders to resume, under ``root``."""
    from softregen import evolve, growth, morphology, regen_evolve, train

    f = Path(root)
    f.mkdir(parents=True, exist_ok=True)
    body = _body7()
    morphology.save(body, f / "body.npy")
    morphology.write_vxa(body, f / "body.vxa")
    morphology.save(train.tiny_body(), f / "tiny.npy")
    np.save(f / "empty7.npy", np.zeros((7, 7, 7), np.uint8))
    gcfg = growth.GrowthConfig.paper(3, "ff")
    genome = np.random.default_rng(0).normal(0, 0.1, gcfg.num_params).astype(np.float32)
    evolve.save_genome(f / "genome.npz", genome, gcfg)
    np.save(f / "genome.npy", genome)
    (f / "traj.npz").write_bytes(_npz(t=np.linspace(0, 0.1, 3), pos=np.zeros((3, int((body > 0).sum()), 3)),
                                      morphology=body, settle_time=np.float64(0.0)))
    # a trained model (and its run folder, checkpoint.pt included)
    _quiet_main(["train-regen", f / "tiny.npy", "--out", f / "trained", "--tiny", "--steps", "3", "--quiet"])
    # evolution runs: one stopped after a generation (checkpoint.npz), one finished, one 2D
    cfg = evolve.EvolutionConfig.paper(3, "ff", population=8, generations=3, fitness="stand-in")
    evolve.run(cfg, 0, f / "evo_stopped", progress=False, stop_after=1)
    _quiet_main(["evolve", "--dim", "3", "--fitness", "stand-in", "--population", "8", "--generations", "3",
                 "--seed", "0", "--out", f / "evo_done", "--quiet"])
    _quiet_main(["evolve", "--dim", "2", "--fitness", "stand-in", "--population", "8", "--generations", "2",
                 "--seed", "0", "--out", f / "evo_2d", "--quiet"])
    # evolutionary regeneration runs: one stopped at a checkpoint, one finished
    rcfg = regen_evolve.RegenEvolutionConfig.tiny("ff", damage="left", dim=3)
    regen_evolve.run(rcfg, regen_evolve.start_from_body(body, "left"), 0, f / "regen_stopped", progress=False,
                     stop_after=2, target_name=str(f / "body.npy"))
    _quiet_main(["regen-evolve", f / "body.npy", "--out", f / "regen_done", "--tiny", "--quiet"])
    (f / "config.json").write_bytes((f / "evo_done" / "config.json").read_bytes())
    # a campaign's data folder: a run folder under a campaign run's name (of another config)
    shutil.copytree(f / "evo_2d", f / "camp" / "2d_ff_p300_g500_s0")
    return f


# --- bad variants of a file ------------------------------------------------------------------

OTHER_KINDS = {  # a valid file of each kind, given where another kind belongs
    "a .npy body": "body.npy", "a .vxa body": "body.vxa", "a genome .npz": "genome.npz",
    "a trajectory .npz": "traj.npz", "a model.pt": "trained/model.pt", "a config.json": "config.json",
}


TEXT = (".json", ".vxa", ".csv")


def variants(fx: Path, good: str, *, others: bool = True):
    """(label, bytes) of the bad versions of fixture file ``good``: empty, cut short at several
    lengths, random bytes, and (``others``) the valid files of other kinds."""
    data = (fx / good).read_bytes()
    yield "empty", b""
    # The last cut leaves out the final byte that matters: a text file's last character before
    # its closing newline, which alone is no damage. A CSV table is not cut there: without its
    # last digit it is another valid table.
    end = len(data.rstrip() if good.endswith(TEXT) else data) - 1
    for n in sorted({1, 16, len(data) // 2} | (set() if good.endswith(".csv") else {end})):
        yield f"cut to {n} of {len(data)} bytes", data[:n]
    yield "random bytes", np.random.default_rng(len(data)).bytes(512)
    if others:
        for label, name in OTHER_KINDS.items():
            if (fx / name).read_bytes() != data:
                yield label, (fx / name).read_bytes()


def _file_cases(fx, command, argv, slot, good, *, others=True):
    """Cases putting each bad version of ``good`` in place of the file ``slot`` of ``argv``."""
    for label, data in variants(fx, good, others=others):
        yield Case(command, f"{slot}: {label}", tuple(argv), files={slot: data})


def _folder_cases(fx, command, argv, folder, names, *, others=True):
    """Cases resuming a copy of fixture run folder ``folder`` with each of ``names`` made bad."""
    for name in names:
        for label, data in variants(fx, f"{folder}/{name}", others=others):
            yield Case(command, f"{folder}/{name}: {label}", tuple(argv), files={folder: folder},
                       edits={f"{folder}/{name}": data})


def _setting_cases(command, base, settings, files=None, what=""):
    for extra in settings:
        yield Case(command, " ".join([what] * bool(what) + list(extra)), tuple(base) + tuple(extra),
                   files=dict(files or {}))


def cases(fx: Path) -> list[Case]:
    """Every bad input, over every subcommand."""
    fx = Path(fx)
    body = lambda name: {name: (fx / "body.npy").read_bytes()}  # noqa: E731
    out = []
    # files given on the command line
    for suffix in ("npy", "vxa"):
        good = f"body.{suffix}"
        out += _file_cases(fx, "info", ["info", f"{{w}}/r.{suffix}"], f"r.{suffix}", good)
        out += _file_cases(fx, "convert", ["convert", f"{{w}}/r.{suffix}", "{w}/out.npy"], f"r.{suffix}", good)
        out += _file_cases(fx, "simulate", ["simulate", f"{{w}}/r.{suffix}", "--quiet"], f"r.{suffix}", good)
        out += _file_cases(fx, "view", ["view", f"{{w}}/r.{suffix}", "--out", "{w}/v.html", "--quiet"],
                           f"r.{suffix}", good)
        out += _file_cases(fx, "train-regen", ["train-regen", f"{{w}}/r.{suffix}", "--out", "{w}/run", "--tiny",
                                               "--steps", "1", "--quiet"], f"r.{suffix}", good)
        out += _file_cases(fx, "regen-evolve", ["regen-evolve", f"{{w}}/r.{suffix}", "--out", "{w}/run", "--tiny",
                                                "--quiet"], f"r.{suffix}", good)
    out += _file_cases(fx, "view", ["view", "{w}/t.npz", "--out", "{w}/v.html", "--quiet"], "t.npz", "traj.npz")
    out += _file_cases(fx, "view", ["view", "{w}/m.pt", "--out", "{w}/v.html", "--quiet"], "m.pt",
                       "trained/model.pt")
    out += _file_cases(fx, "regrow", ["regrow", "{w}/m.pt", "--damage", "left", "--quiet"], "m.pt",
                       "trained/model.pt")
    out += [Case(c.command, c.label, c.argv, files={**c.files, **body("b.npy")})
            for c in _file_cases(fx, "regen-evolve", ["regen-evolve", "{w}/b.npy", "--grown-by", "{w}/g.npz",
                                                      "--out", "{w}/run", "--tiny", "--quiet"], "g.npz", "genome.npz")]
    out += _file_cases(fx, "grow", ["grow", "{w}/g.npz", "--out", "{w}/b.npy"], "g.npz", "genome.npz")
    out += _file_cases(fx, "grow", ["grow", "{w}/g.npy", "--dim", "3", "--network", "ff", "--out", "{w}/b.npy"],
                       "g.npy", "genome.npy")
    # the files of run folders, resumed or read
    evolve_args = ["evolve", "--dim", "3", "--fitness", "stand-in", "--population", "8", "--generations", "3",
                   "--seed", "0", "--quiet", "--out"]
    out += _folder_cases(fx, "evolve", evolve_args + ["{w}/evo_stopped"], "evo_stopped",
                         ["checkpoint.npz", "config.json", "provenance.json"])
    out += _folder_cases(fx, "evolve", evolve_args + ["{w}/evo_done"], "evo_done",
                         ["generations.csv", "best.npz"], others=False)
    out += _folder_cases(fx, "grow", ["grow", "{w}/evo_done", "--out", "{w}/b.npy"], "evo_done",
                         ["config.json", "best.npz"])
    out += _folder_cases(fx, "pick-targets", ["pick-targets", "{w}/evo_done", "--per-run", "1", "--out", "{w}/t"],
                         "evo_done", ["config.json", "best.npz"])
    out += _folder_cases(fx, "pick-targets", ["pick-targets", "{w}/evo_stopped", "--per-run", "1", "--final", "1",
                                              "--out", "{w}/t"], "evo_stopped", ["checkpoint.npz"])
    regen_args = lambda d: ["regen-evolve", str(fx / "body.npy"), "--out", f"{{w}}/{d}", "--tiny", "--quiet"]  # noqa: E731
    out += _folder_cases(fx, "regen-evolve", regen_args("regen_stopped"), "regen_stopped",
                         ["checkpoint.npz", "config.json", "provenance.json"])
    out += _folder_cases(fx, "regen-evolve", regen_args("regen_done"), "regen_done", ["result.npz"])
    out += _folder_cases(fx, "train-regen", ["train-regen", str(fx / "tiny.npy"), "--out", "{w}/trained", "--tiny",
                                             "--steps", "4", "--quiet"], "trained", ["checkpoint.pt", "loss.csv"],
                         others=False)
    # impossible settings
    ev = ["evolve", "--dim", "2", "--population", "4", "--generations", "1", "--seed", "0", "--quiet",
          "--out", "{w}/run"]
    out += _setting_cases("evolve", ev, [["--sim-time", "0"], ["--sim-time", "-1"], ["--sim-time", "nan"],
                                         ["--settle-time", "-0.5"], ["--sim-time", "0.02", "--settle-time", "0.05"],
                                         ["--fitness-ensemble", "0"], ["--fitness-rescore", "1.5"],
                                         ["--fitness-rescore", "-0.1"]])
    ev_stand_in = [a for a in ev if a != "{w}/run"][:-1] + ["--fitness", "stand-in", "--out"]
    out += _setting_cases("evolve", ev_stand_in, [["{w}/run", "--generations", "0"],
                                                  ["{w}/run", "--generations", "-1"],
                                                  ["{w}/run", "--population", "0"],
                                                  ["{w}/a_file"]], files={"a_file": b"not a folder\n"})
    sim = ["simulate", str(fx / "body.npy"), "--quiet"]
    out += _setting_cases("simulate", sim, [["--sim-time", "0"], ["--sim-time", "-1"], ["--sim-time", "nan"],
                                            ["--sim-time", "inf"], ["--sim-time", "0.002", "--gif", "{w}/a_file/x.gif"]],
                          files={"a_file": b"not a folder\n"})
    vw = ["view", str(fx / "body.npy"), "--out", "{w}/v.html", "--quiet"]
    out += _setting_cases("view", vw, [["--max-frames", "1"], ["--simulate", "--sim-time", "0"],
                                       ["--simulate", "--sim-time", "-1"], ["--simulate", "--record-every", "0"]])
    rg = ["regrow", str(fx / "trained" / "model.pt"), "--quiet"]
    out += _setting_cases("regrow", rg, [["--damage", "all", "--trials", "0"], ["--damage", "left", "--steps", "-1"],
                                         ["--damage", "left", "--threads", "0"],
                                         ["--damage", "left", "--grow-steps", "-1"],
                                         ["--damage", "all", "--trials", "1", "--stability-steps", "-1",
                                          "--out", "{w}/e.json"]])
    tr = ["train-regen", str(fx / "tiny.npy"), "--out", "{w}/run", "--tiny", "--quiet"]
    out += _setting_cases("train-regen", tr, [["--steps", "-1"], ["--window", "0"], ["--lr", "0"], ["--lr", "-1"],
                                              ["--stop-similarity", "1.5"], ["--threads", "0"],
                                              ["--checkpoint-every", "0"], ["--max-restarts", "-1"],
                                              ["--dead-patience", "-1"], ["--lr", "nan"]])
    out += _setting_cases("train-regen", ["train-regen", str(fx / "empty7.npy"), "--out", "{w}/run", "--tiny",
                                          "--quiet"], [[]], what="a target with no voxels")
    re = ["regen-evolve", str(fx / "body.npy"), "--out", "{w}/run", "--quiet"]
    out += _setting_cases("regen-evolve", re, [["--generations", "0"], ["--generations", "-1"],
                                               ["--population", "0"],
                                               ["--damage", "sideways", "--tiny"]])
    out += _setting_cases("regen-evolve", ["regen-evolve", str(fx / "empty7.npy"), "--out", "{w}/run", "--quiet"],
                          [["--tiny"]], what="a target with no voxels")
    out += _setting_cases("regen-evolve", ["regen-evolve", str(fx / "body.npy"), "--tiny", "--quiet", "--out"],
                          [["{w}/a_file"]], files={"a_file": b"not a folder\n"}, what="--out naming a file")
    pt = ["pick-targets", str(fx / "evo_done"), "--out", "{w}/t"]
    out += _setting_cases("pick-targets", pt, [["--per-run", "0"], ["--final", "-1"], ["--min-distance", "nan"],
                                               ["--min-distance", "-1"]])
    out += _setting_cases("pick-targets", ["pick-targets", str(fx / "evo_2d"), "--per-run", "1", "--out", "{w}/t"],
                          [[]], what="a 2D run")
    gr = ["grow", str(fx / "genome.npz")]
    out += _setting_cases("grow", gr, [["--out", "{w}/b.npy", "--trajectory", "{w}/t.npz", "--record-every", "0"],
                                       ["--out", "{w}/b.txt"], ["--out", "{w}/a_file/b.npy"]],
                          files={"a_file": b"not a folder\n"})
    out += _setting_cases("grow", ["grow", str(fx / "evo_done"), "--out", "{w}/b.npy"], [["--generation", "99"]])
    # damage sweeps: the model they read, and their settings
    sw = ["sweep-damage", "{w}/m.pt", "--tiny", "--no-locomotion", "--quiet", "--out", "{w}/sweep"]
    out += _file_cases(fx, "sweep-damage", sw, "m.pt", "trained/model.pt")
    sw_ok = ["sweep-damage", str(fx / "trained" / "model.pt"), "--tiny", "--no-locomotion", "--quiet", "--out",
             "{w}/sweep"]
    out += _setting_cases("sweep-damage", sw_ok, [["--trials", "0"], ["--fractions", "1.5"], ["--fractions", "abc"],
                                                  ["--repeat", "repeat:0:sphere:3"], ["--repeat", "bogus"],
                                                  ["--threads", "0"], ["--locomotion-trials", "-1"]])
    # regrowth while walking: the model it reads, and its settings
    wr = ["walk-regrow", "{w}/m.pt", "--damage", "left", "--tiny"]
    out += _file_cases(fx, "walk-regrow", wr, "m.pt", "trained/model.pt")
    wr_ok = ["walk-regrow", str(fx / "trained" / "model.pt"), "--tiny"]
    out += _setting_cases("walk-regrow", wr_ok, [["--damage", "left", "--at", "0"], ["--damage", "left", "--at", "nan"],
                                                 ["--damage", "repeat:2:left"], ["--damage", "bogus"],
                                                 ["--damage", "cut:left:9"], ["--damage", "left", "--gif", "{w}/x.png"],
                                                 ["--damage", "left", "--gif", "{w}/none/x.gif"],
                                                 ["--damage", "left", "--out", "{w}/x.txt"],
                                                 ["--damage", "left", "--nca-per-cycle", "0"],
                                                 ["--damage", "left", "--regrow-time", "0"]])
    out += _setting_cases("regrow", rg, [["--damage", "random:1.5"], ["--damage", "sphere:0"],
                                         ["--damage", "cut:middle:3"], ["--damage", "bogus"]])
    # campaigns: the run folders' records they read, and their settings
    for action in ("--status", "--pending"):
        out += _folder_cases(fx, "campaign", ["campaign", "fig3b", "--data", "{w}/camp", action], "camp",
                             ["2d_ff_p300_g500_s0/provenance.json", "2d_ff_p300_g500_s0/generations.csv"])
    cp = ["campaign", "fig3b", "--data", "{w}/camp"]
    out += _setting_cases("campaign", cp, [["--jobs", "0"], ["--runs-per-network", "0"], ["--session-generations", "0"],
                                           ["--only", "2d_ff_p30_g20_s0"], ["--only", "2d_ff_p300_g500_s0"]],
                          files={"camp": "camp"}, what="")
    out += _setting_cases("campaign", ["campaign", "fig3b", "--pending", "--data"], [["{w}/a_file"]],
                          files={"a_file": b"not a folder\n"}, what="--data naming a file")
    return out


# --- running a case ------------------------------------------------------------------------

def _snapshot(*roots) -> dict:
    return {str(p): (p.stat().st_size, p.stat().st_mtime_ns, p.read_bytes() if p.stat().st_size < 1 << 16 else b"")
            for root in roots for p in sorted(Path(root).rglob("*")) if p.is_file()}


def materialise(case: Case, fx: Path, work: Path) -> list[str]:
    """The case's folder ``work`` with its files, and its command line."""
    work.mkdir(parents=True)
    for name, src in case.files.items():
        if isinstance(src, bytes):
            (work / name).write_bytes(src)
        else:
            shutil.copytree(fx / src, work / name)
    for name, data in case.edits.items():
        (work / name).write_bytes(data)
    return [a.format(w=work, f=fx) for a in case.argv]


class _Hung(BaseException):
    """A case still running at its time limit (e.g. an endless simulation)."""


def run_case(case: Case, fx: Path, work: Path, limit_s: int = 60) -> Outcome:
    """Run ``case`` in-process in a fresh folder ``work``; the fixtures must stay untouched too.
    A case still running after ``limit_s`` seconds is stopped and counts as a hang."""
    import signal

    from softregen import cli

    argv = materialise(case, fx, work)
    before = _snapshot(work, fx)
    err, tb, rc, hung = io.StringIO(), False, None, False

    def stop(*_):
        raise _Hung()

    previous = signal.signal(signal.SIGALRM, stop)
    signal.alarm(limit_s)
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        try:
            rc = cli.main(argv)
        except SystemExit as e:
            rc = e.code if isinstance(e.code, int) else 2
        except _Hung:
            hung = True
        except Exception:  # noqa: BLE001 (a traceback is what is counted)
            tb = True
            traceback.print_exc()
        finally:
            signal.alarm(0)
            signal.signal(signal.SIGALRM, previous)
    after = _snapshot(work, fx)
    changed = sorted(k for k in before.keys() | after.keys() if before.get(k) != after.get(k))
    stderr = err.getvalue()
    return Outcome(case, rc, stderr, tb or "Traceback" in stderr, changed, hung)


KINDS = ("hang", "traceback", "silent success", "leftover", "not one line", "clean")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--work", default=None, help="folder for the fixtures and cases (default: a temporary one)")
    ap.add_argument("--only", default=None, help="only this subcommand's cases")
    ap.add_argument("--limit", type=int, default=60, help="seconds a case may run before it counts as a hang")
    ap.add_argument("--list", action="store_true", help="print every case that is not clean, with its stderr")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="bad_inputs_"))
    t0 = time.perf_counter()
    fx = build_fixtures(work / "fixtures")
    t_fx = time.perf_counter() - t0
    todo = [c for c in cases(fx) if args.only in (None, c.command)]
    results = []
    for i, case in enumerate(todo):
        results.append(run_case(case, fx, work / "cases" / f"{i:04d}", args.limit))
        shutil.rmtree(work / "cases" / f"{i:04d}", ignore_errors=True)
    secs = time.perf_counter() - t0 - t_fx
    commands = sorted({c.command for c in todo})
    # "files touched": cases of any kind that wrote, changed or removed a file
    print(f"{'subcommand':14s} {'cases':>5s} " + " ".join(f"{k:>14s}" for k in KINDS) + "  files touched")
    for cmd in commands + ["all"]:
        rows = [r for r in results if cmd in ("all", r.case.command)]
        print(f"{cmd:14s} {len(rows):5d} " + " ".join(f"{sum(r.kind == k for r in rows):14d}" for k in KINDS)
              + f" {sum(bool(r.changed) for r in rows):14d}")
    print(f"fixtures {t_fx:.1f} s, {len(results)} cases {secs:.1f} s (in-process, one core; the machine is shared)")
    if args.list:
        for r in results:
            if r.kind != "clean":
                last = r.stderr.strip().splitlines()[-1:] or [""]
                print(f"[{r.kind}] {r.case.command} {r.case.label} (rc {r.rc}; {len(r.changed)} files changed): "
                      f"{last[0][:200]}")
    if not args.work:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
