import numpy as np
import pytest

from sahorizon.timeline import chunk_indices, obs_indices


def test_obs_history_is_oldest_first_and_pads_with_first_frame():
    np.testing.assert_array_equal(obs_indices(5, 2, 10), [4, 5])
    np.testing.assert_array_equal(obs_indices(0, 2, 10), [0, 0])
    np.testing.assert_array_equal(obs_indices(1, 3, 10), [0, 0, 1])


def test_chunk_starts_at_current_step_and_pads_with_last_frame():
    np.testing.assert_array_equal(chunk_indices(0, 4, 10), [0, 1, 2, 3])
    np.testing.assert_array_equal(chunk_indices(8, 4, 10), [8, 9, 9, 9])


@pytest.mark.parametrize("t", [-1, 10])
def test_step_outside_episode_is_refused(t):
    with pytest.raises(IndexError, match="outside episode"):
        obs_indices(t, 2, 10)
