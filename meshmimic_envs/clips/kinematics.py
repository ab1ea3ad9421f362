"""G1 forward kinematics through MuJoCo: a ``qpos`` trajectory -> a :class:`Clip` with every body's
state."""

from __future__ import annotations

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from meshmimic_envs.clips.clip import Clip
from meshmimic_envs.errors import InvalidClip
from meshmimic_envs.robots import g1


def g1_body_names(model: mujoco.MjModel | None = None) -> tuple[str, ...]:
    """Names of the G1's bodies in model order, without the world body (30 bodies, ``pelvis``
    first)."""
    model = model or g1.g1_model(actuators=False)
    return tuple(model.body(i).name for i in range(1, model.nbody))


def continuous_quat(quat: np.ndarray) -> np.ndarray:
    """Flip signs along axis 0 so consecutive quaternions (..., 4) lie in the same hemisphere."""
    q = np.array(quat, dtype=np.float64, copy=True)
    for t in range(1, len(q)):
        flip = np.sum(q[t] * q[t - 1], axis=-1) < 0
        q[t][flip] *= -1
    return q


def finite_difference(x: np.ndarray, dt: float) -> np.ndarray:
    """Time derivative along axis 0: central differences inside, one-sided at the ends (zeros if T
    == 1)."""
    if len(x) < 2:
        return np.zeros_like(x)
    return np.gradient(x, dt, axis=0)


def angular_velocity_w(quat_w: np.ndarray, dt: float) -> np.ndarray:
    """World-frame angular velocity (T, B, 3) rad/s from orientations (T, B, 4) wxyz, by rotation
    differences.

    Central: ``w_t = log(R_{t+1} R_{t-1}^T) / (2 dt)``; one-sided at the ends.
    """
    t_len, nb = quat_w.shape[:2]
    if t_len < 2:
        return np.zeros((t_len, nb, 3))
    rot = Rotation.from_quat(quat_w.reshape(-1, 4), scalar_first=True)
    mats = rot.as_matrix().reshape(t_len, nb, 3, 3)
    nxt = np.concatenate([mats[1:], mats[-1:]], axis=0)
    prv = np.concatenate([mats[:1], mats[:-1]], axis=0)
    span = np.full(t_len, 2.0 * dt)
    span[0] = span[-1] = dt
    rel = nxt @ np.swapaxes(prv, -1, -2)
    rotvec = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(t_len, nb, 3)
    return rotvec / span[:, None, None]


def forward_kinematics(
    qpos: np.ndarray, model: mujoco.MjModel | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Body positions (T, B, 3) and wxyz orientations (T, B, 4) in the world for each row of
    ``qpos`` (T, nq)."""
    model = model or g1.g1_model(actuators=False)
    data = mujoco.MjData(model)
    qpos = np.asarray(qpos, dtype=np.float64)
    pos = np.empty((len(qpos), model.nbody - 1, 3))
    quat = np.empty((len(qpos), model.nbody - 1, 4))
    for t, q in enumerate(qpos):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pos[t] = data.xpos[1:]
        quat[t] = data.xquat[1:]
    return pos, continuous_quat(quat)


def generalized_velocity(qpos: np.ndarray, fps: float, model: mujoco.MjModel) -> np.ndarray:
    """``qvel`` (T, nv) from a ``qpos`` trajectory by ``mj_differentiatePos``: central differences
    inside (``(q_{t+1} - q_{t-1}) / 2dt`` on the configuration manifold, so the free joint's angular
    velocity comes out in its body frame as MuJoCo defines it), one-sided at the ends."""
    t_len = len(qpos)
    qvel = np.zeros((t_len, model.nv))
    if t_len < 2:
        return qvel
    dt = 1.0 / fps
    for t in range(t_len):
        lo, hi = max(t - 1, 0), min(t + 1, t_len - 1)
        mujoco.mj_differentiatePos(model, qvel[t], (hi - lo) * dt, qpos[lo], qpos[hi])
    return qvel


def body_velocities(
    qpos: np.ndarray, qvel: np.ndarray, model: mujoco.MjModel
) -> tuple[np.ndarray, np.ndarray]:
    """World-frame linear velocity of each body frame's origin (``xpos``) and angular velocity,
    (T, B, 3) each, from MuJoCo's velocity kinematics (``mj_objectVelocity``): the quantities the
    simulator reports for the robot, so a kinematic replay matches the clip exactly."""
    data = mujoco.MjData(model)
    nb = model.nbody - 1
    lin, ang = np.empty((len(qpos), nb, 3)), np.empty((len(qpos), nb, 3))
    vel6 = np.empty(6)
    for t in range(len(qpos)):
        data.qpos[:], data.qvel[:] = qpos[t], qvel[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        mujoco.mj_comVel(model, data)
        for b in range(1, model.nbody):
            mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_XBODY, b, vel6, 0)
            ang[t, b - 1], lin[t, b - 1] = vel6[:3], vel6[3:]
    return lin, ang


def clip_from_qpos(
    qpos: np.ndarray,
    fps: float,
    *,
    contacts: np.ndarray | None = None,
    contact_names: tuple[str, ...] = g1.CONTACT_NAMES,
    terrain_id: str = "",
    source: str = "",
    extras: dict | None = None,
) -> Clip:
    """A G1 :class:`Clip` from a ``qpos`` trajectory by MuJoCo forward kinematics.

    Args:
        qpos: ``(T, 36)``: root position (m, world), root orientation (wxyz), 29 joint angles (rad)
            in :data:`g1.JOINT_NAMES` order.
        fps: frame rate of ``qpos``, Hz.
        contacts: ``(T, C)`` bool end-effector contact labels (default: all False).

    Velocities: ``qvel`` by central differences of ``qpos`` on the configuration manifold, then
    MuJoCo's velocity kinematics for every body (see :func:`body_velocities`).

    Raises:
        InvalidClip: wrong ``qpos`` shape, non-finite values, non-unit root quaternion or fps <= 0.
    """
    qpos = np.asarray(qpos, dtype=np.float64)
    model = g1.g1_model(actuators=False)
    if qpos.ndim != 2 or qpos.shape[1] != model.nq:
        raise InvalidClip(
            f"qpos has shape {qpos.shape}, expected (T, {model.nq}) "
            "(root xyz, root quat wxyz, 29 joints)"
        )
    if not np.all(np.isfinite(qpos)):
        raise InvalidClip(
            f"qpos has non-finite values (first at frame {np.argwhere(~np.isfinite(qpos))[0][0]})"
        )
    if not fps > 0:
        raise InvalidClip(f"fps must be > 0, got {fps}")
    norms = np.linalg.norm(qpos[:, 3:7], axis=1)
    if np.any(np.abs(norms - 1) > 1e-3):
        raise InvalidClip(
            f"qpos root quaternion (wxyz, columns 3:7) is not unit at frame "
            f"{int(np.argmax(np.abs(norms - 1)))}"
        )
    qpos = qpos.copy()
    qpos[:, 3:7] /= norms[:, None]
    body_pos, body_quat = forward_kinematics(qpos, model)
    t_len = len(qpos)
    if contacts is None:
        contacts = np.zeros((t_len, len(contact_names)), dtype=bool)
    qvel = generalized_velocity(qpos, fps, model)
    body_lin_vel, body_ang_vel = body_velocities(qpos, qvel, model)
    clip = Clip(
        fps=fps,
        joint_pos=qpos[:, 7:],
        joint_vel=qvel[:, 6:],
        body_pos_w=body_pos,
        body_quat_w=body_quat,
        body_lin_vel_w=body_lin_vel,
        body_ang_vel_w=body_ang_vel,
        joint_names=g1.JOINT_NAMES,
        body_names=g1_body_names(model),
        contacts=contacts,
        contact_names=contact_names,
        terrain_id=terrain_id,
        source=source,
        extras=dict(extras or {}),
    )
    return clip.validate()


def _check_g1_order(clip: Clip) -> None:
    if tuple(clip.joint_names) != g1.JOINT_NAMES:
        raise InvalidClip(f"clip joint_names differ from the G1 order {list(g1.JOINT_NAMES)}")


def qpos_from_clip(clip: Clip) -> np.ndarray:
    """``(T, 36)`` qpos of a G1 clip: the ``pelvis`` pose as the root, then the joint angles."""
    _check_g1_order(clip)
    i = clip.body_index(g1.ROOT_BODY)
    return np.concatenate([clip.body_pos_w[:, i], clip.body_quat_w[:, i], clip.joint_pos], axis=1)


def qvel_from_clip(clip: Clip) -> np.ndarray:
    """``(T, 35)`` MuJoCo qvel of a G1 clip: the ``pelvis`` linear velocity (world), its angular
    velocity (pelvis frame, MuJoCo's free-joint convention), then the joint velocities; m/s, rad/s.

    The same state the env's reference-state initialisation starts from."""
    _check_g1_order(clip)
    i = clip.body_index(g1.ROOT_BODY)
    quat = clip.body_quat_w[:, i]
    ang_b = Rotation.from_quat(quat[:, [1, 2, 3, 0]]).inv().apply(clip.body_ang_vel_w[:, i])
    return np.concatenate([clip.body_lin_vel_w[:, i], ang_b, clip.joint_vel], axis=1)
