"""PolicySpec: what a policy reads, low-dim keys and a vision policy's camera frames."""

from __future__ import annotations

import pytest

from sahorizon.policies.base import PolicySpec


def test_a_low_dim_spec_reads_only_its_keys() -> None:
    spec = PolicySpec(("object", "robot0_eef_pos"), {"object": 10, "robot0_eef_pos": 3}, 2, 32)
    assert spec.cameras == () and spec.image_keys == () and spec.input_keys == ("object", "robot0_eef_pos")


def test_a_vision_spec_adds_its_cameras_frames() -> None:
    spec = PolicySpec(("robot0_eef_pos",), {"robot0_eef_pos": 3}, 2, 32, cameras=["agentview", "robot0_eye_in_hand"],
                      image_size=84)
    assert spec.cameras == ("agentview", "robot0_eye_in_hand")  # stored as a tuple: the spec stays hashable
    assert spec.input_keys == ("robot0_eef_pos", "agentview_image", "robot0_eye_in_hand_image")
    assert hash(spec) == hash(PolicySpec(("robot0_eef_pos",), {"robot0_eef_pos": 3}, 2, 32,
                                         cameras=("agentview", "robot0_eye_in_hand")))
    with pytest.raises(KeyError, match="takes no observation 'agentview_image'"):
        spec.obs_dim("agentview_image")  # frames have a shape, not a width
