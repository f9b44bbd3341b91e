"""Cross-fitted score models on real scripted demos: each demo is labelled by the fold model that
did not train on it, all folds share one normalised space and one read-out σ."""

import json

import numpy as np
import pytest
import torch

from sahorizon.attention.estimator import EstimatorConfig
from sahorizon.attention.labels import CrossFitScores, label_demos, load_scores, read_labels
from sahorizon.data.hdf5 import DemoFile
from sahorizon.training.scores import ScoreTrainConfig, fit_estimator, train_scores

TINY = EstimatorConfig(hidden=32, depth=1, steps=20, batch_size=64, threads=1)


def test_crossfit_labels_are_out_of_fold(lift_demos, tmp_path):
    out = tmp_path / "cv"
    cfg = ScoreTrainConfig(str(lift_demos), str(out), estimator=TINY, folds=3)
    steps = []
    result = train_scores(cfg, progress=lambda event: steps.append((event.done, event.total)))
    assert isinstance(result, CrossFitScores) and max(steps) == (3 * TINY.steps, 3 * TINY.steps)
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


def test_fit_resumes_bit_for_bit_after_ctrl_c(tmp_path):
    rng = np.random.default_rng(5)
    o = rng.uniform(-1, 1, (500, 2))
    a = np.sin(2 * o[:, :1]) + 0.2 * rng.normal(size=(500, 1))
    cfg = EstimatorConfig(hidden=16, depth=1, steps=120, batch_size=32, warmup_steps=2, threads=1)
    whole = fit_estimator(o, a, config=cfg, seed=3)

    def interrupt(event):
        if event.done - 1 >= 60:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        fit_estimator(o, a, config=cfg, seed=3, state_dir=tmp_path / "s", save_every=40, progress=interrupt)
    # progress comes every 50 steps (0-based 0, 50, 100): the interrupt at 100 is saved, after 101 updates
    assert json.loads((tmp_path / "s" / "state.json").read_text())["step"] == 101
    with pytest.raises(ValueError, match="another fit"):
        fit_estimator(o, a, config=cfg, seed=4, state_dir=tmp_path / "s")
    resumed = fit_estimator(o, a, config=cfg, seed=3, state_dir=tmp_path / "s", save_every=40)
    for (k, v), (_, w) in zip(whole.net.state_dict().items(), resumed.net.state_dict().items()):
        assert torch.equal(v, w), k
    assert resumed.report.final_loss == whole.report.final_loss
    np.testing.assert_array_equal(whole.attention(o[:5], a[:5]), resumed.attention(o[:5], a[:5]))


def test_filter_key_and_delta_actions(lift_demos, lift_delta_demos, tmp_path):
    """``filter_key`` keeps only its mask's demos (held out: those of them in mask/valid); a file of delta
    actions is refused before any training, naming the conversion."""
    import shutil

    import h5py

    from sahorizon.data.hdf5 import DemoFileError
    from sahorizon.training.scores import load_demos

    path = tmp_path / "mh.hdf5"
    shutil.copy(lift_demos, path)
    with DemoFile(path) as f:
        valid = f.split("valid")
        train = f.split("train")
    with h5py.File(path, "a") as f:
        f.create_dataset("mask/better", data=np.array([train[0], *valid], dtype="S"))
    _, kept, held = load_demos([path], ("object",), filter_key="better")
    assert (len(kept), len(held)) == (1, len(valid))
    with pytest.raises(ValueError, match=r"no mask/okay for --filter-key \(masks: better, train, valid\)"):
        load_demos([path], ("object",), filter_key="okay")
    with pytest.raises(DemoFileError, match="sahorizon data to-absolute"):
        train_scores(ScoreTrainConfig(str(lift_delta_demos), str(tmp_path / "s"), estimator=TINY))
