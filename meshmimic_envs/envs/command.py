"""The motion command of the tracking env: the reference at the current frame (per-frame tables
cut from the clip, ``envs/reference.py``), re-anchored to the robot, and the step's quantities
that the compiled kernel (``envs/kernel.py``) makes from it and the robot readout
(``envs/readout.py``) once per control step."""

from __future__ import annotations

import numpy as np

from meshmimic_envs.envs import kernel
from meshmimic_envs.envs.heightscan import SCAN_YAW_BINS
from meshmimic_envs.envs.readout import Readout
from meshmimic_envs.envs.terms import fused
from meshmimic_envs.robots import g1

_ORI_6D = np.array([0, 3, 1, 4, 2, 5])
"""Per body, the readout's columns ``(x0, x1, x2, y0, y1, y2)`` of ``R_a^T R_b`` in the 6D order
(first two columns, row-major: ``x0, y0, x1, y1, x2, y2``)."""

_as_quantities = tuple.__new__  # a NamedTuple of a plain tuple, without its checks

ERROR_NAMES = kernel.OUTPUTS[:8]
"""The eight tracking errors of ``env.errors`` (``info["error_<k>"]``), in order."""


class MotionCommand:
    """The motion-command part of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` (a mixin
    over its attributes): the per-frame reference rows and readout views the step kernel reads,
    its call (:meth:`_read_step`) and the quantities it leaves (``step_quantities``,
    ``errors``, the torso-frame terms), and the reference at ``frame``."""

    def _build_step_tables(self) -> None:
        """Views of the readout and of the ``MjData`` arrays the step reads (MuJoCo never moves
        them), work buffers, and the reference's per-frame Python floats."""
        d, ref, a, nb = self.data, self.ref, self.anchor, len(self.body_ids)
        r = self.readout = Readout(self.model, d, self._readout_spec)
        v, at = r.views, r.offsets
        # world poses and velocities of the tracked bodies: views, always the last readout
        self.body_pos_w = v["body_pos_w"]  # (B, 3)
        self._body_quat_w2 = v["body_quat_w2"].reshape(-1)  # (B*8,) each quaternion twice
        self.body_quat_w = v["body_quat_w2"][:, 0]  # (B, 4)
        self.body_lin_vel_w, self.body_ang_vel_w = v["body_lin_vel_w"], v["body_ang_vel_w"]
        self.body_pos_b = v["body_pos_b"]  # (B, 3) R_a^T (p_b - p_a)
        self.body_pos_b_flat = self.body_pos_b.reshape(-1)  # (B*3,) view
        self.anchor_pos_w = v["anchor_pos_w"]  # (3,)
        self.anchor_mat_w = d.xmat[self.body_ids[a]].reshape(3, 3)  # (3, 3) view
        self.joint_pos = d.qpos[self.joint_qpos]  # (29,) views: always the current state
        self.joint_vel = d.qvel[self.joint_qvel]
        root_v = d.qvel[self.root_qvel]
        self.root_ang_vel_b = root_v[3:]
        self._ctrl = d.ctrl if self.ctrl_index == slice(0, self.model.nu) else None
        self._root_vel = root_v
        self._block = r.block
        self._ee_z_at = slice(at["ee_pos_w"] + 2, at["ee_pos_w"] + 3 * len(self.ee_list), 3)
        # the compiled step (envs/kernel.py) reads the readout block and one row per frame of the
        # reference table (kernel.ROW_BLOCKS)
        nj, ne = len(g1.JOINT_NAMES), len(self.ee_list)
        p0 = r.difference_offsets["body_pos_w"]
        m = ref.anchor_mat
        mid = np.broadcast_to(self.soft_joint_mid, (ref.num_frames, nj))
        blocks = {
            "ref_anchor": np.concatenate(
                [ref.body_pos_w[:, a], ref.body_quat_w[:, a], m[:, 0], m[:, :, 0], m[:, :, 1]],
                axis=1,
            ),
            "body_offset": ref.body_offset_w.reshape(ref.num_frames, -1),
            "quat_basis": ref.body_quat_yaw_basis,
            "ref_ee_z": ref.body_pos_w[:, self.ee_list, 2],
            "ref_termination": np.stack([ref.body_pos_w[:, a, 2], m[:, 2, 2]], axis=1),
            "diff_ref": np.concatenate([mid, ref.error_ref], axis=1),
        }
        row_at, at_ = {}, 0
        for name in kernel.ROW_BLOCKS:
            row_at[name] = at_
            at_ += blocks[name].shape[1]
        table = np.ascontiguousarray(
            np.concatenate([blocks[b] for b in kernel.ROW_BLOCKS], axis=1), dtype=np.float64
        )
        # the body-position part of each frame's row (zeros in ref.error_ref): the kernel writes
        # the re-anchored reference positions p^rel_b there
        p0 += row_at["diff_ref"]
        rel_pos_rows = table[:, p0 : p0 + 3 * nb].reshape(-1, nb, 3)  # (T, B, 3) views
        self._ref_table = table  # (T, row) the compiled step reads by address (robot_step.py)
        self._ref_ee_z = blocks["ref_ee_z"]
        hr = self.height_raster
        x0, y0 = hr.corner.tolist()
        nx, ny = hr.shape
        layout = {
            "bodies": nb,
            "joints": nj,
            "end_effectors": ne,
            "contact_bodies": v["contact_found"].size,
            "root_axes_at": at["root_axes_w"],
            "ee_pos_at": at["ee_pos_w"],
            "differences_at": at["joint_pos_limit"],
            "contact_at": at["contact_found"],
            "body_quat_at": at["body_quat_w2"],
            "row_body_offset_at": row_at["body_offset"],
            "row_quat_basis_at": row_at["quat_basis"],
            "row_ee_z_at": row_at["ref_ee_z"],
            "row_termination_at": row_at["ref_termination"],
            "row_diff_at": row_at["diff_ref"],
            "scan_margin": hr.margin,
            "raster_nx": nx,
            "raster_ny": ny,
            "yaw_bins": SCAN_YAW_BINS,
        }
        self.kernel_layout = kernel.Layout(**{k: int(v) for k, v in layout.items()})
        self._kernel_layout = np.array(self.kernel_layout, dtype=np.int64)
        self._kernel_grid = np.array([x0, y0, hr.res])
        self._raster_flat, self._scan_cells = hr.flat, hr.cells  # the kernel's inputs
        self._ori_index = (
            (at["body_axes_b"] + 6 * np.arange(nb)[:, None] + _ORI_6D).ravel().astype(np.int64)
        )
        # ref_anchor_pos_b (3), ref_anchor_ori_b (6), base_lin_vel_b (3): one buffer
        self._torso_frame = np.zeros(12)
        self.ref_anchor_pos_b = self._torso_frame[0:3]
        self.ref_anchor_ori_b = self._torso_frame[3:9]
        self.root_lin_vel_b = self._torso_frame[9:12]
        self.body_ori_b = np.zeros(6 * nb)  # 6d(R_a^T R_b), filled each step
        self.height_scan_values = np.zeros(len(hr.scan_offsets))  # z_a - h, each step
        self._q = np.zeros(len(kernel.OUTPUTS))  # the step's quantities (a batch row in a batch)
        # the observation group the kernel writes (_plan_observation_groups; none until then)
        self._obs_plan = np.zeros((0, 3), np.int64)
        self._obs_buffer = np.zeros(0, np.float32)
        self._readout_offsets = at
        # per frame, the rows the step reads (a list index instead of four NumPy indexings)
        self._frame_rows = list(
            zip(
                ref.joint_pos_horizon,
                ref.joint_vel_horizon,
                table,
                rel_pos_rows,
                strict=True,
            )
        )

    def _read_step(self) -> None:
        """The quantities the terms share, from the readout and the reference at ``frame``: one
        call of the compiled :func:`~meshmimic_envs.envs.kernel.read_step` (re-anchoring, the
        torso-frame terms, the tracking errors, the termination heights and the height scan; see
        its module for the formulas)."""
        window_pos, window_vel, row, _ = self._frame_rows[self.frame]
        self._q[:] = kernel.read_step_raw(
            self._block,
            self._root_vel,
            row,
            self._kernel_layout,
            self.soft_joint_half,
            self.action,
            self.prev_action,
            self._ori_index,
            self._raster_flat,
            self._scan_cells,
            self._kernel_grid,
            self._torso_frame,
            self.body_ori_b,
            self.height_scan_values,
            window_pos,
            window_vel,
            self.default_joint_pos,
            self._obs_plan,
            self._obs_buffer,
        )

    def _mdp_step(self, critic_out, policy_out, values_out, hits_out) -> float:
        """The step's MDP in one compiled call (``terms/fused.step_mdp``: the step kernel, the
        default rewards and terminations, both observation groups) for the default config
        (``_fused_step``, ``envs/managers.py``): the policy group's noise drawn inside the call
        from the robot's generator (the same draws as the observation manager's), the
        quantities into ``self._q``, the weighted rewards into ``values_out (9,)``, the
        termination hits into ``hits_out (4,)`` and the groups into ``critic_out`` and
        ``policy_out``; returns the reward. What the batch's workers run for each robot right
        after its physics."""
        pad, at, twice, half, index, draw, rc, tc = self._fused_step
        rng_next = rng_state = 0
        if draw is not None:  # the kernel draws from the generator's bit generator itself
            rng = self.np_random
            if rng is not self._rng_bound:  # a new generator (a seeded reset, a restore)
                self._rng_pointers = fused.rng_pointers(rng)
                self._rng_bound = rng
            rng_next, rng_state, _ = self._rng_pointers
        f = self.frame
        window_pos, window_vel, row, _ = self._frame_rows[f]
        return fused.step_mdp(
            self._block,
            self._root_vel,
            row,
            self._kernel_layout,
            self.soft_joint_half,
            self.action,
            self.prev_action,
            self._ori_index,
            self._raster_flat,
            self._scan_cells,
            self._kernel_grid,
            self._torso_frame,
            self.body_ori_b,
            self.height_scan_values,
            window_pos,
            window_vel,
            self.default_joint_pos,
            self._obs_plan,
            self._obs_buffer,
            f >= self._last_frame,
            rc,
            tc,
            pad,
            at,
            twice,
            half,
            rng_next,
            rng_state,
            index,
            self._q,
            values_out,
            hits_out,
            critic_out,
            policy_out,
        )

    # the step's quantities, read from ``_q`` (the kernel's StepQuantities, kernel.OUTPUTS order)
    @property
    def step_quantities(self) -> kernel.StepQuantities:
        """The step kernel's named scalars (``kernel.StepQuantities``) of the last step."""
        return _as_quantities(kernel.StepQuantities, self._q.tolist())

    @property
    def errors(self) -> dict[str, float]:
        """The eight tracking errors of the last step (squared units), by name."""
        return dict(zip(ERROR_NAMES, self._q.tolist()[:8], strict=True))

    @property
    def action_rate_sq(self) -> float:
        """``||a_t - a_{t-1}||^2`` of the last step."""
        return self._q.item(8)

    @property
    def joint_limit_excess(self) -> float:
        """Soft joint-limit excess of the last step (rad)."""
        return self._q.item(9)

    @property
    def undesired_contact_count(self) -> int:
        """Undesired bodies in contact in the last step's last substep."""
        return int(self._q.item(10))

    @property
    def _ee_z_error(self) -> float:
        return self._q.item(11)

    @property
    def _anchor_z_error(self) -> float:
        return self._q.item(12)

    @property
    def _gravity_z_error(self) -> float:
        return self._q.item(13)

    @property
    def ref_joint_pos_window(self) -> np.ndarray:
        """Reference joint positions at ``frame - 5 .. frame + 5`` (a view)."""
        return self._frame_rows[self.frame][0]

    @property
    def ref_joint_vel_window(self) -> np.ndarray:
        """Reference joint velocities at ``frame - 5 .. frame + 5`` (a view)."""
        return self._frame_rows[self.frame][1]

    @property
    def ref_rel_body_pos_w(self) -> np.ndarray:
        """Re-anchored reference body positions ``(B, 3)`` of the last step (a view)."""
        return self._frame_rows[self.frame][3]

    @property
    def ref_body_pos_w(self) -> np.ndarray:
        """Reference positions of the tracked bodies at ``frame`` ``(B, 3)`` m (a view)."""
        return self.ref.body_pos_w[self.frame]

    @property
    def ref_body_quat_w(self) -> np.ndarray:
        """Reference orientations at ``frame`` ``(B, 4)`` wxyz (a view)."""
        return self.ref.body_quat_w[self.frame]

    @property
    def ref_body_lin_vel_w(self) -> np.ndarray:
        """Reference linear velocities at ``frame`` ``(B, 3)`` m/s (a view)."""
        return self.ref.body_lin_vel_w[self.frame]

    @property
    def ref_body_ang_vel_w(self) -> np.ndarray:
        """Reference angular velocities at ``frame`` ``(B, 3)`` rad/s (a view)."""
        return self.ref.body_ang_vel_w[self.frame]

    @property
    def anchor_z(self) -> float:
        """Torso height of the last readout, m (a Python float)."""
        return self._block.item(2)

    @property
    def ee_pos_z(self) -> list[float]:
        """End-effector heights of the last readout, m (Python floats)."""
        return self.readout.scalars[self._ee_z_at].tolist()

    @property
    def ref_ee_pos_z(self) -> list[float]:
        """Reference end-effector heights at ``frame``, m (Python floats)."""
        return self._ref_ee_z[self.frame].tolist()
