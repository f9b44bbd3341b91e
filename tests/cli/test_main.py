import subprocess
import sys

import pytest
from typer.testing import CliRunner

from sahorizon.cli.main import app

runner = CliRunner()


@pytest.mark.parametrize("command", ["collect", "inspect", "eval", "calibrate", "benchmark", "train policy",
                                     "train scores", "train forecaster", "attention label", "attention replay",
                                     "serve"])
def test_every_command_has_help(command):
    result = runner.invoke(app, [*command.split(), "--help"])
    assert result.exit_code == 0, result.output
    assert "Usage" in result.output


def test_collect_then_inspect(tmp_path):
    out = tmp_path / "lift.hdf5"
    result = runner.invoke(app, ["collect", "--task", "lift", "--episodes", "1", "--out", str(out)])
    assert result.exit_code == 0, result.output
    assert "1 demos" in result.output
    shown = runner.invoke(app, ["inspect", str(out)])
    assert shown.exit_code == 0, shown.output
    assert "Lift" in shown.output and "demos: 1" in shown.output


def test_bad_task_is_a_usage_error(tmp_path):
    result = runner.invoke(app, ["collect", "--task", "lfit", "--out", str(tmp_path / "x.hdf5")])
    assert result.exit_code == 2
    assert "did you mean 'lift'" in result.output


def test_inspect_reports_a_bad_file(tmp_path):
    bad = tmp_path / "bad.hdf5"
    bad.write_bytes(b"not hdf5")
    result = runner.invoke(app, ["inspect", str(bad)])
    assert result.exit_code == 2
    assert str(bad) in result.output


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "sahorizon.cli.main", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "collect" in out.stdout
