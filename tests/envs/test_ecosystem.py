"""The single envs as outside libraries take them: the Python scalars Gymnasium's own envs
return, and Stable-Baselines3's env checker (and a few PPO steps) on every port, where SB3 is
installed."""

from __future__ import annotations

import re
import warnings

import numpy as np
import pytest

from tests.envs.helpers import ALL_TASKS, make, make_vec, random_actions

# SB3's checker also gives advice about its default policies, which a port cannot follow without
# leaving Gymnax's observations (float32 grids of MinAtar's 10x10 size, bsuite's 2-D boards):
# use uint8 images of at least 36x36 for CnnPolicy, flatten other 2-D observations. These are
# warnings by design; anything else it warns about is a defect.
SB3_POLICY_ADVICE = re.compile(
    r"is an image but its `dtype`|is an image but the upper and lower bounds|minimal resolution for an image"
    r"|unconventional shape"
)


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_single_env_returns_python_scalars_and_vector_env_arrays(gymnax_id):
    env = make(gymnax_id)  # through gymnasium.make, so with its checking wrappers
    vec = make_vec(gymnax_id, 2)
    task = env.unwrapped.task
    env.reset(seed=1)
    vec.reset(seed=1)
    for actions in random_actions(3, 50, 2, task.num_actions):
        _, reward, terminated, truncated, _ = env.step(int(actions[0]))
        _, vreward, vterminated, vtruncated, _ = vec.step(actions)
        assert type(reward) is float and type(terminated) is bool and type(truncated) is bool
        assert reward == vreward[0] and terminated == vterminated[0] and truncated == vtruncated[0]
        assert vreward.dtype == task.reward_dtype and vterminated.dtype == vtruncated.dtype == np.bool_
        if terminated or truncated:
            break


@pytest.mark.parametrize("gymnax_id", ALL_TASKS)
def test_stable_baselines3_check_env_passes(gymnax_id):
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = make(gymnax_id).unwrapped  # MNISTBandit with its Gymnax default of one step per episode
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_checker.check_env(env, warn=True)
    unexpected = [str(w.message) for w in caught if not SB3_POLICY_ADVICE.search(str(w.message))]
    assert not unexpected, unexpected


def test_stable_baselines3_ppo_trains_on_a_port():
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    model = PPO("MlpPolicy", make("CartPole-v1"), n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=128)
    assert model.num_timesteps == 128
