"""The masking benchmark's tasks and the count of invalid actions: TicTacToe's rules, the validity flag, the logged share."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from sb3_pg import TRPO, MaskableTRPO
from sb3_pg.envs.invalid_actions import InvalidActionCounter, InvalidActionShare, action_is_valid
from sb3_pg.envs.masked import MASKED_TASKS, KnapsackEnv, TicTacToeEnv
from sb3_pg.zoo import register
from tests.helpers import recording_logger


def _board(env, marks):
    env.reset(seed=0)
    env.board[:] = np.array(marks, dtype=np.int8)


def test_tictactoe_opponent_wins_where_it_can_else_blocks():
    env = TicTacToeEnv()
    # O (-1) has 3 and 4: it completes the middle row at 5 rather than block X's 0-1-2
    _board(env, [1, 1, 0, -1, -1, 0, 0, 0, 1])
    assert env._opponent_cell() == 5
    # X threatens 0-1-2; O has no win: it blocks at 2
    _board(env, [1, 1, 0, -1, 0, 0, 0, 0, 0])
    assert env._opponent_cell() == 2


def test_tictactoe_rules_rewards_and_masks():
    env = TicTacToeEnv(opponent="random")
    obs, _ = env.reset(seed=3)
    assert obs.shape == (18,) and not obs.any() and env.action_masks().all()
    obs, reward, terminated, _, _ = env.step(4)
    assert reward == 0 and not terminated
    assert obs[4] == 1 and obs[9:].sum() == 1 and env.action_masks().sum() == 7 and not env.action_masks()[4]
    # Playing an occupied cell loses at once
    occupied = int(np.flatnonzero(~env.action_masks())[1])
    _, reward, terminated, _, info = env.step(occupied)
    assert (reward, terminated, info["result"]) == (-1.0, True, "invalid")
    # A win: X completes the top row
    _board(env, [1, 1, 0, -1, -1, 0, 0, 0, 0])
    _, reward, terminated, _, info = env.step(2)
    assert (reward, terminated, info["result"]) == (1.0, True, "win")
    with pytest.raises(ValueError, match="opponent"):
        TicTacToeEnv(opponent="perfect")


def _knapsack():
    env = KnapsackEnv(n_items=4, capacity_share=0.5)
    env.reset(seed=0)
    env.weights[:] = [0.5, 0.4, 0.3, 0.8]
    env.values[:] = [0.5, 0.8, 0.3, 0.9]
    env.room = 1.0
    return env


def test_knapsack_masks_rewards_and_the_greedy_scale():
    env = _knapsack()
    # Greedy, best value per weight first: item 1 (2.0), item 0 (1.0), item 2 (1.0) no longer fits (0.1 left), 3 no
    assert env.greedy_packing() == pytest.approx(1.3)
    env.greedy_value = 1.3
    _, reward, terminated, _, _ = env.step(1)
    assert reward == pytest.approx(0.8 / 1.3) and not terminated
    assert env.action_masks().tolist() == [True, False, True, False]  # 0.6 left: 0 and 2 fit, 3 does not
    # An invalid pick (already packed, or too heavy) ends the episode without reward
    _, reward, terminated, _, info = env.step(3)
    assert (reward, terminated, info["result"]) == (0.0, True, "invalid")
    # Nothing left that fits ends the episode
    env = _knapsack()
    _, _, terminated, _, _ = env.step(3)
    assert terminated and not env.action_masks().any()


def test_knapsack_greedy_play_scores_one_and_random_play_less():
    env = KnapsackEnv()
    rng = np.random.default_rng(0)
    for episode in range(20):
        for greedy in (True, False):
            env.reset(seed=episode)
            total, done = 0.0, False
            while not done:
                masks = env.action_masks()
                best = int(np.argmax(np.where(masks, env.values / env.weights, -1)))
                item = best if greedy else int(rng.choice(np.flatnonzero(masks)))
                _, reward, done, _, _ = env.step(item)
                total += reward
            assert (total == pytest.approx(1.0)) if greedy else total <= 1.0 + 1e-9


def test_validity_against_the_board_and_sb3_contribs_mask_layout():
    multi = spaces.MultiDiscrete([3, 2])
    masks = np.array([True, False, True, False, True])
    assert action_is_valid(multi, masks, [0, 1]) and action_is_valid(multi, masks, [2, 1])
    assert not action_is_valid(multi, masks, [1, 1]) and not action_is_valid(multi, masks, [0, 0])
    binary = spaces.MultiBinary(2)
    binary_masks = [False, True, True, False]  # bit 0 must be 1, bit 1 must be 0
    assert action_is_valid(binary, binary_masks, [1, 0]) and not action_is_valid(binary, binary_masks, [0, 0])
    # The counter's flag is "the cell was occupied", on random play
    env = InvalidActionCounter(TicTacToeEnv(opponent="random"))
    rng = np.random.default_rng(0)
    flags = []
    env.reset(seed=1)
    for _ in range(300):
        cell = int(rng.integers(9))
        occupied = env.unwrapped.board[cell] != 0
        _, _, terminated, _, info = env.step(cell)
        assert info["invalid_action"] == occupied
        flags.append(occupied)
        if terminated:
            env.reset()
    assert any(flags) and not all(flags)


def test_registered_tasks_count_invalid_actions():
    register()
    for env_id in MASKED_TASKS:
        env = gym.make(env_id)
        env.reset(seed=0)
        _, _, _, _, info = env.step(env.action_space.sample())
        assert "invalid_action" in info, env_id
        assert hasattr(env.unwrapped, "action_masks")


@pytest.mark.parametrize("algo, expect_invalid", [(TRPO, True), (MaskableTRPO, False)])
def test_invalid_action_share_is_logged(algo, expect_invalid):
    register()
    logger, output = recording_logger()
    model = algo("MlpPolicy", "TicTacToe-v0", n_steps=128, seed=0)
    model.set_logger(logger)
    callback = InvalidActionShare()
    model.learn(256, callback=callback)
    shares = [row["rollout/invalid_action_share"] for row in output.rows if "rollout/invalid_action_share" in row]
    assert len(shares) == 2 and callback.n_actions == 256
    assert shares[-1] == pytest.approx(callback.n_invalid / 256)
    assert (callback.n_invalid > 0) == expect_invalid
