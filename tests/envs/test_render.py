"""Image copies of demonstrations rendered from their states (real robosuite, off-screen, small frames)."""

from __future__ import annotations

import h5py
import numpy as np
import pytest
from typer.testing import CliRunner

from sahorizon.cli.main import app
from sahorizon.data.hdf5 import DemoFile, DemoFileError
from sahorizon.envs.render import check_frames, render_demos
from sahorizon.tasks import LOW_DIM_KEYS

from tests.conftest import IMAGE_KEYS as KEYS
from tests.conftest import IMAGE_SIZE as SIZE


def test_copy_keeps_the_demos_and_adds_frames(short_source, rendered) -> None:
    with DemoFile(short_source) as src, DemoFile(rendered, obs_keys=(*LOW_DIM_KEYS, *KEYS)) as img:
        assert img.demo_names == src.demo_names == ["demo_0", "demo_2"]
        assert img.split("train") == src.split("train") and img.split("valid") == src.split("valid")
        assert img.env_args["env_kwargs"]["camera_names"] == ["agentview", "robot0_eye_in_hand"]
        for name in src.demo_names:
            a, b = src.load(name), img.load(name)
            np.testing.assert_array_equal(a.states, b.states)
            np.testing.assert_array_equal(a.actions, b.actions)
            for k in LOW_DIM_KEYS:
                np.testing.assert_array_equal(a.obs[k], b.obs[k])
            for k in KEYS:
                frames = b.obs[k]
                assert frames.shape == (a.length, SIZE, SIZE, 3) and frames.dtype == np.uint8
                assert frames.std() > 5  # a picture, not a blank
        first = img.load("demo_0").obs
        assert not np.array_equal(first[KEYS[0]], first[KEYS[1]])  # two cameras, two views


def test_frames_match_their_states_and_a_changed_frame_is_found(rendered, tmp_path) -> None:
    assert check_frames(rendered, samples=3) == []
    tampered = tmp_path / "tampered.hdf5"
    tampered.write_bytes(rendered.read_bytes())
    with h5py.File(tampered, "a") as f:
        for name in ("demo_0", "demo_2"):
            ds = f[f"data/{name}/obs/robot0_eye_in_hand_image"]
            ds[...] = 255 - ds[()]
    bad = check_frames(tampered, samples=2)
    assert bad and all("obs/robot0_eye_in_hand_image[" in line and "differs from its state's rendering" in line
                       for line in bad)


def test_interrupted_rendering_resumes(short_source, rendered, tmp_path) -> None:
    out = tmp_path / "resumed.hdf5"
    out.write_bytes(rendered.read_bytes())
    with h5py.File(out, "a") as f:
        del f["data/demo_2"].attrs["num_samples"]  # as a kill mid-write leaves it
    summary = render_demos(short_source, out, image_size=SIZE)
    assert (summary.demos, summary.rendered) == (2, 1)
    with h5py.File(out, "r") as a, h5py.File(rendered, "r") as b:
        np.testing.assert_array_equal(a["data/demo_2/obs/agentview_image"][()], b["data/demo_2/obs/agentview_image"][()])
    with pytest.raises(ValueError, match=r"holds frames of cameras \['agentview', 'robot0_eye_in_hand'\] at 48 px"):
        render_demos(short_source, out, cameras=("agentview",), image_size=SIZE)


def test_bad_sources_and_keys_are_named(short_source, rendered, tmp_path) -> None:
    with pytest.raises(DemoFileError, match="already holds image observations"):
        render_demos(rendered, tmp_path / "again.hdf5", image_size=SIZE)
    with pytest.raises(ValueError, match=r"cannot render cameras \['no_such_camera'\] for lift"):
        render_demos(short_source, tmp_path / "x.hdf5", cameras=("no_such_camera",), image_size=SIZE)
    with pytest.raises(DemoFileError, match=r"short.hdf5: data/demo_0/obs/agentview_image: missing: a low-dim file"):
        DemoFile(short_source, obs_keys=(*LOW_DIM_KEYS, "agentview_image"))
    with pytest.raises(DemoFileError, match="holds no image observations"):
        check_frames(short_source)
    flat = tmp_path / "flat.hdf5"
    flat.write_bytes(rendered.read_bytes())
    with h5py.File(flat, "a") as f:
        frames = f["data/demo_0/obs/agentview_image"][()]
        del f["data/demo_0/obs/agentview_image"]
        f["data/demo_0/obs/agentview_image"] = frames[..., 0]  # (T, H, W): not HWC
    with pytest.raises(DemoFileError, match=r"demo_0/obs/agentview_image: has shape \(5, 48, 48\) and dtype uint8, "
                                            r"expected \(T, H, W, 3\) uint8 frames"):
        DemoFile(flat, obs_keys=("agentview_image",))


def test_cli_renders_and_inspects(short_source, tmp_path) -> None:
    out = tmp_path / "cli.hdf5"
    runner = CliRunner()
    result = runner.invoke(app, ["render-images", str(short_source), "--out", str(out), "--camera", "agentview",
                                 "--size", str(SIZE)])
    assert result.exit_code == 0, result.output
    assert "2 demos (2 rendered now: 8 frames" in result.output
    result = runner.invoke(app, ["inspect", str(out), "--check-frames", "2"])
    assert result.exit_code == 0, result.output
    assert f"images: agentview_image ({SIZE}, {SIZE}, 3) uint8" in result.output
    assert "2 re-rendered states match their stored frames" in result.output
    result = runner.invoke(app, ["render-images", str(short_source), "--out", str(short_source)])
    assert result.exit_code == 2 and "the output must be another file than the source" in result.output
