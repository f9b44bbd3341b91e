import numpy as np
import pytest

from sahorizon.timeline import (
    chunk_index_matrix,
    chunk_indices,
    chunk_indices_at,
    obs_index_matrix,
    obs_indices,
    obs_indices_at,
)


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


def test_matrices_stack_the_per_step_windows():
    for length, width in [(1, 1), (1, 4), (5, 2), (7, 16)]:
        np.testing.assert_array_equal(obs_index_matrix(length, width),
                                      np.stack([obs_indices(t, width, length) for t in range(length)]))
        np.testing.assert_array_equal(chunk_index_matrix(length, width),
                                      np.stack([chunk_indices(t, width, length) for t in range(length)]))


def test_batched_windows_take_one_length_per_step():
    t, lengths = np.array([0, 3, 1]), np.array([4, 4, 2])
    np.testing.assert_array_equal(obs_indices_at(t, 2, lengths), [[0, 0], [2, 3], [0, 1]])
    np.testing.assert_array_equal(chunk_indices_at(t, 3, lengths), [[0, 1, 2], [3, 3, 3], [1, 1, 1]])
    with pytest.raises(IndexError, match="step 2 outside episode of length 2"):
        chunk_indices_at(np.array([0, 2]), 3, np.array([4, 2]))
