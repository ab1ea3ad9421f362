"""Domain randomisation of the tracking env (BeyondMimic's events): friction, torso centre of mass,
joint offsets at each reset, and velocity pushes at random intervals."""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.envs.config import RandomizationCfg


class Randomizer:
    """Writes randomised values into a compiled model; :meth:`reset` restores the nominal ones
    first."""

    def __init__(
        self,
        model: mujoco.MjModel,
        cfg: RandomizationCfg,
        *,
        robot_geoms: np.ndarray,
        torso_body: int,
        num_joints: int,
    ):
        self.model, self.cfg = model, cfg
        self.robot_geoms = robot_geoms  # (G,) collision geom ids of the robot
        self.torso_body = torso_body
        self.num_joints = num_joints
        self.nominal_friction = model.geom_friction[robot_geoms, 0].copy()
        self.nominal_torso_ipos = model.body_ipos[torso_body].copy()
        self.next_push_time = np.inf

    def reset(self, rng: np.random.Generator, time: float) -> np.ndarray:
        """Draw the episode's model parameters; returns the joint offsets ``(29,)`` rad (zeros if
        disabled)."""
        m, cfg = self.model, self.cfg
        m.geom_friction[self.robot_geoms, 0] = self.nominal_friction
        m.body_ipos[self.torso_body] = self.nominal_torso_ipos
        if not cfg.enabled:
            self.next_push_time = np.inf
            return np.zeros(self.num_joints)
        m.geom_friction[self.robot_geoms, 0] = rng.uniform(*cfg.friction_range)
        m.body_ipos[self.torso_body] = (
            self.nominal_torso_ipos + rng.uniform(-1, 1, 3) * cfg.torso_com_offset
        )
        self.next_push_time = time + rng.uniform(*cfg.push_interval_s)
        return rng.uniform(-cfg.joint_offset, cfg.joint_offset, self.num_joints)

    def maybe_push(self, data: mujoco.MjData, rng: np.random.Generator, root_dof: slice) -> bool:
        """Add a random pelvis velocity when the push time has come (``qvel[root_dof] +=
        U(+-...)``)."""
        if data.time < self.next_push_time:
            return False
        cfg = self.cfg
        dv = rng.uniform(-1, 1, 6) * np.concatenate([cfg.push_lin_vel, cfg.push_ang_vel])
        data.qvel[root_dof] += dv
        self.next_push_time = data.time + rng.uniform(*cfg.push_interval_s)
        return True
