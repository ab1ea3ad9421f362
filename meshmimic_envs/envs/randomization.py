"""Domain randomisation of the tracking env (BeyondMimic's events): friction, torso centre of mass,
joint offsets at each reset, and velocity pushes at random intervals."""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.envs.config import RandomizationCfg


class Randomizer:
    """One robot's randomised model fields: :meth:`reset` draws the episode's values and
    :meth:`apply` writes them into a compiled model.

    The values are the robot's own (``friction`` of its colliders, ``torso_ipos``), not the
    model's: robots that share one ``MjModel`` (the batched env) each write theirs into it before
    MuJoCo steps them (``MeshMimicEnv._bind_model``)."""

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
        self.friction = self.nominal_friction.copy()  # (G,) sliding friction of the episode
        self.torso_ipos = self.nominal_torso_ipos.copy()  # (3,) torso CoM of the episode, m
        self._friction_column = model.geom_friction[:, 0]  # (ngeom,) a view
        self.next_push_time = np.inf

    def reset(self, rng: np.random.Generator, time: float) -> np.ndarray:
        """Draw the episode's model parameters (``friction``, ``torso_ipos``; the nominal ones
        when disabled) and :meth:`apply` them; returns the joint offsets ``(29,)`` rad (zeros if
        disabled)."""
        cfg = self.cfg
        if not cfg.enabled:
            self.friction[:] = self.nominal_friction
            self.torso_ipos[:] = self.nominal_torso_ipos
            self.apply()
            self.next_push_time = np.inf
            return np.zeros(self.num_joints)
        self.friction[:] = rng.uniform(*cfg.friction_range)
        self.torso_ipos[:] = self.nominal_torso_ipos + rng.uniform(-1, 1, 3) * cfg.torso_com_offset
        self.apply()
        self.next_push_time = time + rng.uniform(*cfg.push_interval_s)
        return rng.uniform(-cfg.joint_offset, cfg.joint_offset, self.num_joints)

    def apply(self) -> None:
        """Write this robot's ``friction`` and ``torso_ipos`` into the model."""
        self._friction_column[self.robot_geoms] = self.friction
        self.model.body_ipos[self.torso_body] = self.torso_ipos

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
