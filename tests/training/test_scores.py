"""Cross-fitted score models on real scripted demos: each demo is labelled by the fold model that
did not train on it, all folds share one normalised space and one read-out σ."""

import numpy as np
import pytest

from sahorizon.attention.estimator import EstimatorConfig
from sahorizon.attention.labels import CrossFitScores, label_demos, load_scores, read_labels
from sahorizon.data.hdf5 import DemoFile
from sahorizon.training.scores import ScoreTrainConfig, train_scores

TINY = EstimatorConfig(hidden=32, depth=1, steps=20, batch_size=64, threads=1)


def test_crossfit_labels_are_out_of_fold(lift_demos, tmp_path):
    out = tmp_path / "cv"
    cfg = ScoreTrainConfig(str(lift_demos), str(out), estimator=TINY, folds=3)
    steps = []
    result = train_scores(cfg, progress=lambda step, loss: steps.append(step))
    assert isinstance(result, CrossFitScores) and max(steps) == 3 * TINY.steps - 1
    with DemoFile(lift_demos) as f:
        names, lengths = f.demo_names, f.lengths
    assert result.fold_of == {name: i for i, name in enumerate(names)}
    for k, model in enumerate(result.models):
        # fold k held out exactly demo k's rows
        assert model.estimator.report.valid_rows == lengths[names[k]]
        assert model.estimator.report.train_rows == sum(lengths.values()) - lengths[names[k]]
        assert model.estimator.label_sigma == result.models[0].estimator.label_sigma
        for a, b in zip(model.estimator.normalizer.bounds("obs"), result.estimator.normalizer.bounds("obs")):
            assert np.array_equal(a.numpy(), b.numpy())

    loaded = load_scores(out)
    assert isinstance(loaded, CrossFitScores) and loaded.fold_of == result.fold_of
    path = label_demos(lift_demos, out, tmp_path / "cv.sa.hdf5")
    labels = read_labels(path)
    with DemoFile(lift_demos, obs_keys=loaded.features.config.keys) as f:
        for name in names:
            x, c = loaded.for_demo(name).pairs(f.load(name))
            want = loaded.for_demo(name).estimator.attention(x, c, space="normalized")
            np.testing.assert_allclose(labels[name], want)
            other = loaded.models[(loaded.fold_of[name] + 1) % 3].estimator.attention(x, c, space="normalized")
            assert not np.allclose(labels[name], other)

    with pytest.raises(FileExistsError, match="--resume"):
        train_scores(cfg)
    again = train_scores(cfg, resume=True)  # finished folds are loaded, not retrained
    assert again.models[2].estimator.label_sigma == result.models[2].estimator.label_sigma
    with pytest.raises(KeyError, match="demo_9"):
        loaded.for_demo("demo_9")
