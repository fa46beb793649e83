import json
import subprocess
import sys

import numpy as np
import pytest

from softregen import cli, morphology


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "info" in out and "convert" in out


def test_python_dash_m_runs_the_cli():
    r = subprocess.run([sys.executable, "-m", "softregen", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and "softregen" in r.stdout


def test_convert_and_info_round_trip(tmp_path, l_shape, capsys):
    src = morphology.save(l_shape, tmp_path / "a.npy")
    assert cli.main(["convert", str(src), str(tmp_path / "a.vxa")]) == 0
    assert np.array_equal(morphology.load(tmp_path / "a.vxa"), l_shape)
    capsys.readouterr()
    assert cli.main(["info", "--json", str(tmp_path / "a.vxa")]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["voxels"] == morphology.num_voxels(l_shape) and row["pieces"] == 1


def test_user_errors_are_one_line_not_tracebacks(tmp_path, capsys):
    assert cli.main(["info", str(tmp_path / "missing.vxa")]) == 2
    err = capsys.readouterr().err
    assert "no such file" in err and "Traceback" not in err


def test_no_command_prints_help(capsys):
    assert cli.main([]) == 2
    assert "usage" in capsys.readouterr().out
