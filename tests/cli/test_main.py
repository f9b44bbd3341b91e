import subprocess
import sys

import pytest
from typer.testing import CliRunner

from sahorizon.cli.main import app

runner = CliRunner()


@pytest.mark.parametrize("command", ["collect", "inspect", "eval", "calibrate", "benchmark", "train policy",
                                     "train scores", "train forecaster", "attention label", "attention replay",
                                     "serve", "data convention", "data to-absolute", "data from-lerobot"])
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
    assert "action convention: absolute" in shown.output  # what training needs, said before it refuses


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


def test_delta_files_are_named_converted_and_then_train(lift_delta_demos, tmp_path):
    said = runner.invoke(app, ["data", "convention", str(lift_delta_demos)])
    assert said.exit_code == 0 and f"{lift_delta_demos}: delta" in said.output, said.output
    shown = runner.invoke(app, ["inspect", str(lift_delta_demos)])
    assert shown.exit_code == 0 and "action convention: delta" in shown.output, shown.output
    refused = runner.invoke(app, ["train", "policy", "--data", str(lift_delta_demos), "--out", str(tmp_path / "p")])
    assert refused.exit_code == 2, refused.output
    assert "holds delta OSC actions" in refused.output and "sahorizon data to-absolute" in refused.output
    assert "Traceback" not in refused.output
    out = tmp_path / "abs.hdf5"
    done = runner.invoke(app, ["data", "to-absolute", str(lift_delta_demos), str(out)])
    assert done.exit_code == 0, done.output
    assert "2 demos (2 converted now" in done.output and "position median" in done.output
    again = runner.invoke(app, ["data", "to-absolute", str(out), str(tmp_path / "again.hdf5")])
    assert again.exit_code == 2 and "already holds absolute actions" in again.output
    missing = runner.invoke(app, ["data", "to-absolute", str(tmp_path / "none.hdf5"), str(tmp_path / "o.hdf5")])
    assert missing.exit_code == 2 and "none.hdf5: no such file" in missing.output


def test_console_script_entry_point():
    out = subprocess.run([sys.executable, "-m", "sahorizon.cli.main", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "collect" in out.stdout
