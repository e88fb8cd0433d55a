"""A vector env for training: SB3's ``DummyVecEnv`` without its per-step deep copy of the infos.

``DummyVecEnv.step_wait`` returns ``deepcopy(self.buf_infos)`` so that a caller can keep the info
dicts of an env that reuses them. The inspection envs build a new info dict (and new arrays in it)
at every step and never touch one again, so the copy (about a third of the vector step's cost
at 4 copies) buys nothing; nor does the deep copy of the observation buffers' dict where a
plain copy of the one array does. :class:`SerialVecEnv` steps the copies one after another exactly as
``DummyVecEnv`` does (same order, same auto-reset with ``terminal_observation`` and
``TimeLimit.truncated``, same seeding) and returns the list of those dicts itself;
``tests/test_ppo_fast.py`` checks it equals ``DummyVecEnv`` step for step.
"""

from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv


class SerialVecEnv(DummyVecEnv):
    """``DummyVecEnv`` for envs whose every ``step``/``reset`` returns a fresh info dict."""

    def step_wait(self):
        envs, actions, rews, dones, infos = self.envs, self.actions, self.buf_rews, self.buf_dones, self.buf_infos
        for i in range(self.num_envs):
            obs, rews[i], terminated, truncated, info = envs[i].step(actions[i])
            infos[i] = info
            done = dones[i] = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if done:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = envs[i].reset()
            self._save_obs(i, obs)
        return self._obs_from_buf(), np.copy(rews), np.copy(dones), list(infos)

    def _obs_from_buf(self):
        # DummyVecEnv deep-copies its dict of buffers; for a single (Box) buffer that is np.copy
        if self.keys == [None]:
            return np.copy(self.buf_obs[None])
        return super()._obs_from_buf()
