"""The object-displacement Jacobian on real Lift states, and Att_obj from it."""

import numpy as np

from sahorizon.attention.estimator import EstimatorConfig
from sahorizon.data.hdf5 import DemoFile
from sahorizon.envs.robosuite_env import EnvConfig, RobosuiteEnv
from sahorizon.evaluation.directions import displacement_jacobian, object_attention
from sahorizon.training.scores import ScoreTrainConfig, train_scores


def test_jacobian_moves_exactly_the_object_position_features(lift_demos, tmp_path):
    cfg = EstimatorConfig(hidden=32, depth=1, steps=10, batch_size=64, threads=1)
    model = train_scores(ScoreTrainConfig(str(lift_demos), str(tmp_path / "s"), estimator=cfg))
    env = RobosuiteEnv(EnvConfig("lift"))
    try:
        with DemoFile(lift_demos) as f:
            episode = f.load(f.demo_names[0])
        jac = displacement_jacobian(env, episode, model)
    finally:
        env.close()
    assert jac.shape == (episode.length, model.features.dim, 2)
    # Lift's object vector: cube_pos (0:3), cube_quat (3:7), gripper_to_cube_pos (7:10, robosuite 1.5: cube - eef)
    frame = model.features.frame_dim
    lo, hi = (b.numpy() for b in model.estimator.normalizer.bounds("obs"))
    per_metre = 2.0 / (hi - lo)
    for f in range(2):
        base = f * frame
        for axis in range(2):
            np.testing.assert_allclose(jac[:, base + axis, axis], per_metre[base + axis], rtol=1e-3)  # cube_pos
            np.testing.assert_allclose(jac[:, base + 7 + axis, axis], per_metre[base + 7 + axis], rtol=1e-3)  # cube - eef
        moved = np.zeros(frame, dtype=bool)
        moved[[0, 1, 7, 8]] = True
        assert np.abs(jac[:, base:base + frame][:, ~moved]).max() < 1e-3 * per_metre.max()
    att = object_attention(model, episode, jac)
    assert att.shape == (episode.length,) and np.all(att >= 0) and np.all(np.isfinite(att))
