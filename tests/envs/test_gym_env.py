import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import torchrl_vaenav
from torchrl_vaenav.envs import CorridorGymEnv


def test_registered_and_checked():
    env = gymnasium.make(torchrl_vaenav.GYM_ID, render_mode="rgb_array", width=32, height=16)
    check_env(env.unwrapped, skip_render_check=False)
    env.close()


def test_spaces_and_render():
    env = CorridorGymEnv(render_mode="rgb_array", width=32, height=16, layout="rearranged")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert obs["pixels"].shape == (16, 32, 3)
    assert info["collided_obstacle"] == -1
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
    assert reward == pytest.approx(0.2) and not terminated and not truncated
    assert set(info) >= {"distance", "obstacles_passed", "collision", "side_collision", "success"}
    env.close()
    env.close()


def test_step_after_the_end_raises():
    env = CorridorGymEnv(width=32, height=16, layout=[1], start_jitter=0.0)
    env.reset(seed=0)
    terminated = False
    while not terminated:
        _, _, terminated, _, info = env.step(np.zeros(2, dtype=np.float32))
    assert info["collision"]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))
    env.close()


def test_bad_render_mode():
    with pytest.raises(ValueError, match="render_mode must be None or one of \\['rgb_array'\\]"):
        CorridorGymEnv(render_mode="human")
