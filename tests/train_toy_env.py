"""A small real Gymnasium env with the MeshMimic observation contract, for the training tests.

A point mass on a plane tracks a reference circle (``T`` frames at 50 Hz) under a constant hidden
wind: ``v += dt (k a - c v + w)``, ``p += dt v``. ``policy`` = (reference - position, reference
velocity
- velocity, last action); ``critic`` = (wind, position), the privileged state. Reward terms: ``track
  = exp(-||p_ref - p||^2 / 0.1^2)`` and ``action = -0.01 ||a||^2``; ``terminated`` when the error
  exceeds 0.5 m, ``truncated`` at the clip's end. Three "bodies" (the mass and two offsets) stand in
  for the tracked bodies (``body_pos_w``, ``ref_body_pos_w``, ``anchor``, ``ee_index``), so the
  evaluation metrics run unchanged.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

TOY_ENV_ID = "train_toy_env:MeshMimicToy-v0"
_OFFSETS = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.0, 0.1, 0.0]])  # (3, 3) body offsets, m


class ToyTrackEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(
        self,
        *,
        num_frames: int = 100,
        play: bool = False,
        wind: float = 0.8,
        render_mode: str | None = None,
        width: int = 48,
        height: int = 48,
    ):
        self.dt, self.num_frames, self.play, self.wind_scale = 0.02, num_frames, play, wind
        self.render_mode, self.width, self.height = render_mode, width, height
        self.action_space = gym.spaces.Box(-5.0, 5.0, (2,), np.float32)
        self.observation_space = gym.spaces.Dict(
            {
                "policy": gym.spaces.Box(-np.inf, np.inf, (6,), np.float32),
                "critic": gym.spaces.Box(-np.inf, np.inf, (4,), np.float32),
            }
        )
        self.observation_structure = {
            "policy": {
                "ref_pos_rel": slice(0, 2),
                "ref_vel_rel": slice(2, 4),
                "last_action": slice(4, 6),
            },
            "critic": {"wind": slice(0, 2), "pos_w": slice(2, 4)},
        }
        t = np.arange(num_frames) * self.dt
        self.ref_pos = 0.5 * np.stack([np.cos(t), np.sin(t)], 1)  # (T, 2) m
        self.ref_vel = 0.5 * np.stack([-np.sin(t), np.cos(t)], 1)  # (T, 2) m/s
        self.anchor, self.ee_index = 0, np.array([1, 2])

    def _obs(self) -> dict[str, np.ndarray]:
        f = self.frame
        pol = np.concatenate([self.ref_pos[f] - self.pos, self.ref_vel[f] - self.vel, self.action])
        return {
            "policy": pol.astype(np.float32),
            "critic": np.concatenate([self.wind, self.pos]).astype(np.float32),
        }

    @property
    def body_pos_w(self) -> np.ndarray:
        return np.append(self.pos, 0.0) + _OFFSETS

    @property
    def ref_body_pos_w(self) -> np.ndarray:
        return np.append(self.ref_pos[self.frame], 0.0) + _OFFSETS

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.frame = 0 if self.play else int(self.np_random.integers(0, self.num_frames // 2))
        self.pos, self.vel = self.ref_pos[self.frame].copy(), self.ref_vel[self.frame].copy()
        self.wind = np.zeros(2) if self.play else self.np_random.uniform(-1, 1, 2) * self.wind_scale
        self.action = np.zeros(2)
        return self._obs(), {}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=float), -5, 5)
        self.vel = self.vel + self.dt * (
            2.0 * a - 0.5 * self.vel + self.wind + 0.5 * np.array([0, -1.0])
        )
        self.pos = self.pos + self.dt * self.vel
        self.frame += 1
        self.action = a
        err = float(np.linalg.norm(self.ref_pos[self.frame] - self.pos))
        terms = {
            "reward_track": float(np.exp(-(err**2) / 0.1**2)),
            "reward_action": -0.01 * float(a @ a),
        }
        terminated = err > 0.5
        truncated = self.frame >= self.num_frames - 1 and not terminated
        info = dict(terms, error_body_pos=err**2)
        return self._obs(), sum(terms.values()), terminated, truncated, info

    def render(self):
        img = np.zeros((self.height, self.width, 3), np.uint8)
        i, j = (np.clip((self.pos + 1) / 2 * [self.width, self.height], 0, 47)).astype(int)
        img[j, i] = 255
        return img


gym.register(id="MeshMimicToy-v0", entry_point=ToyTrackEnv, max_episode_steps=None)
# the same env under a scene-style id, so that scene-based configs (bench, pretrain) can name it
# "Toy"
for _name, _kw in (("Toy", {}), ("ToyWindy", {"wind": 1.5})):
    gym.register(id=f"MeshMimic-{_name}-v0", entry_point=ToyTrackEnv, kwargs=_kw)
