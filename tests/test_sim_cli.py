"""`softregen simulate` and the locomotion pictures drawn from simulator trajectories."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from softregen import cli, morphology, render  # noqa: E402
from softregen.sim import SimConfig, simulate  # noqa: E402


@pytest.fixture
def robot_files(tmp_path, l_shape):
    sheet = np.full((1, 3, 3), 3, np.uint8)
    a = morphology.save(l_shape, tmp_path / "l.npy")
    b = morphology.save(sheet, tmp_path / "sheet.vxa")
    return a, b


def test_simulate_prints_one_json_line_per_robot(robot_files, capsys):
    a, b = robot_files
    assert cli.main(["simulate", str(a), str(b), "--sim-time", "0.03", "--json"]) == 0
    rows = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [r["file"] for r in rows] == [str(a), str(b)]
    assert [r["preset"] for r in rows] == ["paper-3d", "paper-2d"]  # auto: sheets are 2D
    for r in rows:
        assert {"file", "distance", "fitness", "diverged", "voxels"} <= set(r)
        assert np.isfinite(r["distance"]) and not r["diverged"]
    assert rows[0]["voxels"] == int(np.count_nonzero(morphology.load(a)))


def test_simulate_matches_the_library_and_writes_gifs(robot_files, tmp_path, capsys):
    a, _ = robot_files
    assert cli.main(["simulate", str(a), "--preset", "paper-3d", "--sim-time", "0.03", "--json",
                     "--gif", str(tmp_path / "gifs")]) == 0
    row = json.loads(capsys.readouterr().out)
    res = simulate([morphology.load(a)], SimConfig.paper_3d(sim_time=0.03))
    assert row["distance"] == pytest.approx(res.distance[0], rel=1e-12)
    import imageio.v2 as imageio

    frames = imageio.mimread(tmp_path / "gifs" / "l.gif")  # the skin renderer's animation
    assert len(frames) > 2 and row["gif"].endswith("l.gif")
    assert any(not np.array_equal(frames[0], f) for f in frames[1:])


def test_simulate_reports_bad_robots_without_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.npy"
    np.save(bad, np.zeros((7, 7), np.uint8))
    assert cli.main(["simulate", str(bad)]) == 2
    assert "error" in capsys.readouterr().err
    assert cli.main(["simulate", str(tmp_path / "missing.vxa")]) == 2


def test_locomotion_strip_from_a_trajectory(tmp_path, l_shape):
    res = simulate([l_shape], SimConfig.paper_3d(sim_time=0.03, settle_time=0.01, record_every=100))
    tr = res.trajectory[0]
    fig = plt.figure(figsize=(8, 2))
    axes = render.locomotion_strip(fig, tr["pos"], l_shape[l_shape > 0], times=tr["t"], n=4)
    assert len(axes) == 4
    plt.close(fig)


def test_asking_for_a_gpu_that_is_not_there_is_one_clear_error(robot_files):
    import os
    import subprocess
    import sys

    a, _ = robot_files
    env = {**os.environ, "SOFTREGEN_ARCH": "cuda"}
    p = subprocess.run([sys.executable, "-m", "softregen", "simulate", str(a), "--sim-time", "0.01", "--quiet"],
                       capture_output=True, text=True, env=env, timeout=300)
    if p.returncode == 0:
        pytest.skip("this machine has a GPU taichi can use")
    assert p.returncode == 2 and p.stdout == ""
    assert p.stderr.strip().splitlines()[-1] == (
        "softregen simulate: error: SOFTREGEN_ARCH=cuda: taichi found no usable GPU on this machine (it would run "
        "on the CPU instead); unset SOFTREGEN_ARCH to use the CPU")
    assert "Traceback" not in p.stderr


def test_a_bad_compile_setting_is_one_clear_error(robot_files):
    import os
    import subprocess
    import sys

    a, _ = robot_files
    env = {**os.environ, "SOFTREGEN_COMPILE": "quick"}
    p = subprocess.run([sys.executable, "-m", "softregen", "simulate", str(a), "--sim-time", "0.01", "--quiet"],
                       capture_output=True, text=True, env=env, timeout=300)
    assert p.returncode == 2 and p.stdout == "" and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == (
        "softregen simulate: error: SOFTREGEN_COMPILE='quick'; use one of ('fast', 'full')")


@pytest.mark.parametrize("setting", ["SOFTREGEN_THREADS=0", "SOFTREGEN_THREADS=two"])
def test_a_bad_thread_count_is_one_clear_error(robot_files, setting):
    import os
    import subprocess
    import sys

    a, _ = robot_files
    key, value = setting.split("=")
    p = subprocess.run([sys.executable, "-m", "softregen", "simulate", str(a), "--sim-time", "0.01", "--quiet"],
                       capture_output=True, text=True, env={**os.environ, key: value}, timeout=300)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == (
        f"softregen simulate: error: SOFTREGEN_THREADS={value!r}; use a whole number of CPU threads >= 1")


def test_both_compile_modes_and_one_thread_give_the_same_bits(tmp_path):
    """SOFTREGEN_COMPILE=full (taichi's advanced_optimization on), the default fast compile and
    the fast compile on one thread run the same physics: every distance and step count equal,
    in both precisions."""
    import os
    import subprocess
    import sys

    script = (
        "import sys, json, numpy as np\n"
        "from softregen.sim import SimConfig, simulate\n"
        "from softregen.materials import SOFT, MUSCLE, MUSCLE_COUNTER, BONE\n"
        "rng = np.random.default_rng(3)\n"
        "ms = [rng.choice([0, SOFT, BONE, MUSCLE, MUSCLE_COUNTER], size=(4, 4, 4)).astype(np.uint8) for _ in range(6)]\n"
        "out = {}\n"
        "for prec in ('f64', 'f32'):\n"
        "    r = simulate(ms, SimConfig.paper_3d(sim_time=0.06, settle_time=0.02, precision=prec))\n"
        "    out[prec] = [r.distance.tolist(), r.steps.tolist()]\n"
        "print(json.dumps(out))\n")
    got = {}
    for mode, threads in (("fast", ""), ("full", ""), ("fast", "1")):
        env = {**os.environ, "SOFTREGEN_COMPILE": mode, "SOFTREGEN_THREADS": threads,
               "TI_OFFLINE_CACHE_FILE_PATH": str(tmp_path / mode)}
        p = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=600)
        assert p.returncode == 0, p.stderr[-2000:]
        got[mode + threads] = json.loads(p.stdout.strip().splitlines()[-1])
    assert got["fast"] == got["full"] == got["fast1"]
    assert any(d > 0 for d in got["fast"]["f64"][0])  # the bodies moved
