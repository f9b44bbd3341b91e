import pytest
from typer.testing import CliRunner

from sahorizon.cli.main import app
from sahorizon.labelling import LABEL_SOURCES, get_label_source


def test_label_sources_are_one_mapping():
    assert list(LABEL_SOURCES) == ["scores", "object", "expert"]
    assert all(spec.name == name and callable(spec.write) for name, spec in LABEL_SOURCES.items())
    assert "(lift, can)" in LABEL_SOURCES["expert"].summary  # from the task table's expert_truth


def test_unknown_source_suggests_the_closest():
    with pytest.raises(ValueError, match="did you mean 'expert'"):
        get_label_source("exprt")
    result = CliRunner().invoke(app, ["attention", "label", "--data", "d.hdf5", "--scores", "s", "--source", "objct"])
    assert result.exit_code == 2 and "did you mean 'object'" in result.output
