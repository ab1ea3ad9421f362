"""The compiled per-step kernel of :class:`~meshmimic_envs.envs.tracking.MeshMimicEnv`: everything
between MuJoCo's readout and the terms, in one numba function.

Why compiled: after a control step of physics, the ~20 small NumPy calls and ~150 Python float
operations of this stage ran cold (MuJoCo's step evicts the caches) and cost about 35 us a step,
an eighth of the physics. Compiled, the same arithmetic costs a few microseconds. numba is used
rather than a C extension so that the package stays pure Python to install; the function is
cached on disk (``cache=True``), so only the first process on a machine compiles it (a few
seconds).

What :func:`read_step` computes, from the readout block ``s`` (``envs/readout.py``) and the
current frame's row of the env's reference table (:data:`ROW_BLOCKS`), at the offsets of a
:class:`Layout`, into a :class:`StepQuantities` (named scalars) and the env's buffers:

- re-anchoring: ``dyaw`` is the yaw of ``R_a R^ref_a^T`` (its entries ``(0, 0)`` and ``(1, 0)``
  normalised), ``p^rel_b = Rz(dyaw) (p^ref_b - p^ref_a) + (x_a, y_a, z^ref_a)``, written into the
  row's body-position part (zeros in the reference), and ``<qz(dyaw) q^ref_b, q_b> = cos(dyaw/2)
  <q^ref_b, q_b> + sin(dyaw/2) <k q^ref_b, q_b>``;
- the torso-frame terms ``R_a^T (p^ref_a - p_a)``, ``6d(R_a^T R^ref_a)`` and ``R_p^T v_p``, and
  ``6d(R_a^T R_b)`` of each tracked body, into the env's buffers;
- the tracking errors (squared norms, means over the bodies or joints; ``angle(q1, q2) = 2 acos
  min(|<q1, q2>|, 1)``), the squared action change, the soft joint-limit excess ``sum_j max(|m_j
  - q_j| - h_j, 0)``, the number of undesired bodies in contact;
- for the terminations, ``|z^ref_a - z_a|``, ``|R^ref_a[2, 2] - R_a[2, 2]|`` and ``max_e
  |z^ref_e - z_e|``;
- the critic's height scan ``z_a - h(cell)`` over the grid's precomputed raster cells for the
  torso's yaw bin (see ``MeshMimicEnv.scan_heights``).

``tests/test_env_step.py`` checks every output against its NumPy definition.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba

ROW_BLOCKS = ("ref_anchor", "body_offset", "quat_basis", "ref_ee_z", "ref_termination", "diff_ref")
"""Blocks of a row of the env's per-frame reference table, in order: ``ref_anchor`` (16: torso
position, quaternion wxyz, row 0 and columns 0 and 1 of ``R^ref_a``), ``body_offset`` (B x 3:
``p^ref_b - p^ref_a``), ``quat_basis`` (B x 8: ``q^ref_b`` then ``k q^ref_b``), ``ref_ee_z`` (E:
end-effector heights), ``ref_termination`` (2: torso height and ``R^ref_a[2, 2]``), ``diff_ref``
(the reference side of the readout's difference blocks: soft-limit middles, joint positions and
velocities, ``p^rel_b`` (written each step), body linear and angular velocities)."""


class Layout(NamedTuple):
    """Sizes and offsets :func:`read_step` reads: sizes, then offsets in the readout block and in a
    reference row (:data:`ROW_BLOCKS`), then the height-scan grid's."""

    bodies: int
    """Tracked bodies ``B``."""
    joints: int
    """Joints ``J``."""
    end_effectors: int
    """End effectors ``E``."""
    contact_bodies: int
    """Bodies with a contact sensor ``C``."""
    root_axes_at: int
    """Readout offset of the pelvis axes (9)."""
    ee_pos_at: int
    """Readout offset of the end-effector positions (E x 3)."""
    differences_at: int
    """Readout offset of the difference blocks (``readout.DIFFERENCE_BLOCKS``)."""
    contact_at: int
    """Readout offset of the contact sensors (C x 4)."""
    body_quat_at: int
    """Readout offset of the doubled body quaternions (B x 8)."""
    row_body_offset_at: int
    """Row offset of ``body_offset``."""
    row_quat_basis_at: int
    """Row offset of ``quat_basis``."""
    row_ee_z_at: int
    """Row offset of ``ref_ee_z``."""
    row_termination_at: int
    """Row offset of ``ref_termination``."""
    row_diff_at: int
    """Row offset of ``diff_ref``."""
    scan_margin: int
    """Raster cells kept between the torso's cell and the raster's edge."""
    raster_nx: int
    """Raster cells along x."""
    raster_ny: int
    """Raster cells along y."""
    yaw_bins: int
    """Torso yaw bins of the precomputed scan cells."""


LAYOUT = Layout._fields
"""The names of :class:`Layout`'s entries, in order."""
# the kernel takes the layout as an int64 array (a NamedTuple of 18 ints costs ~3 us a call to
# unbox) and reads it at these constant positions
(
    _BODIES,
    _JOINTS,
    _END_EFFECTORS,
    _CONTACT_BODIES,
    _ROOT_AXES_AT,
    _EE_POS_AT,
    _DIFFERENCES_AT,
    _CONTACT_AT,
    _BODY_QUAT_AT,
    _ROW_BODY_OFFSET_AT,
    _ROW_QUAT_BASIS_AT,
    _ROW_EE_Z_AT,
    _ROW_TERMINATION_AT,
    _ROW_DIFF_AT,
    _SCAN_MARGIN,
    _RASTER_NX,
    _RASTER_NY,
    _YAW_BINS,
) = range(len(LAYOUT))


class StepQuantities(NamedTuple):
    """The step's shared scalars, by name (what :func:`read_step` returns; the env keeps it as
    ``env.step_quantities`` and the terms read it through the env's attributes)."""

    anchor_pos: float
    """``||p^ref_a - p_a||^2`` (m^2)."""
    anchor_ori: float
    """``angle(q^ref_a, q_a)^2`` (rad^2)."""
    body_pos: float
    """``mean_b ||p^rel_b - p_b||^2`` over the tracked bodies, re-anchored (m^2)."""
    body_ori: float
    """``mean_b angle(q^rel_b, q_b)^2`` (rad^2)."""
    body_lin_vel: float
    """``mean_b ||v^ref_b - v_b||^2`` (m^2/s^2)."""
    body_ang_vel: float
    """``mean_b ||w^ref_b - w_b||^2`` (rad^2/s^2)."""
    joint_pos: float
    """``mean_j (q^ref_j - q_j)^2`` (rad^2)."""
    joint_vel: float
    """``mean_j (dq^ref_j - dq_j)^2`` (rad^2/s^2)."""
    action_rate: float
    """``||a_t - a_{t-1}||^2``."""
    joint_limit_excess: float
    """``sum_j max(|m_j - q_j| - h_j, 0)`` (rad)."""
    undesired_contacts: float
    """Bodies other than feet and hands in contact (count, as a float)."""
    ee_z_error: float
    """``max_e |z^ref_e - z_e|`` (m)."""
    anchor_z_error: float
    """``|z^ref_a - z_a|`` (m)."""
    gravity_z_error: float
    """``|R^ref_a[2, 2] - R_a[2, 2]|``."""


OBS_SOURCES = (
    "ref_joint_pos",
    "ref_joint_vel",
    "torso_out",
    "root_vel",
    "readout",
    "readout_minus_q0",
    "action",
    "body_ori_out",
    "scan_out",
)
"""The sources of an observation segment ``(source, offset, size)`` of :func:`read_step_raw`'s
``obs_plan``, by index: the frame's reference windows, the kernel's torso-frame buffer, the root
velocity ``qvel[0:6]``, the readout block, the readout minus ``q0`` (``q - q0`` from the joint
positions; ``offset`` in the readout), the action, the bodies' 6D buffer and the height scan."""

OUTPUTS = StepQuantities._fields
"""The names of :class:`StepQuantities`, in order (errors as in ``MeshMimicEnv.errors``)."""


_as_quantities = tuple.__new__  # StepQuantities of a plain tuple, without its checks


def read_step(*args) -> StepQuantities:
    """:func:`read_step_raw` with its scalars named (the arguments as there; ``layout`` the
    :class:`Layout` as an int64 array, ``np.array(layout)``)."""
    return _as_quantities(StepQuantities, read_step_raw(*args))


@numba.njit(cache=True, nogil=True)
def _copy_segment(out, at, src, off, size):
    """``out[at:at + size] = src[off:off + size]`` (cast to ``out``'s dtype)."""
    for i in range(size):
        out[at + i] = src[off + i]


@numba.njit(cache=True, nogil=True)
def read_step_raw(
    s,
    root_vel,
    row,
    layout,
    soft_half,
    action,
    prev_action,
    ori_index,
    raster,
    scan_cells,
    grid,
    torso_out,
    body_ori_out,
    scan_out,
    ref_joint_pos,
    ref_joint_vel,
    default_joint_pos,
    obs_plan,
    obs_out,
):
    """One step's shared quantities (module docstring); writes ``p^rel_b`` into ``row``, the
    torso-frame terms into ``torso_out`` (12), ``6d(R_a^T R_b)`` into ``body_ori_out`` (B*6), the
    height scan into ``scan_out`` and, last, an observation group into ``obs_out`` (float32) by
    ``obs_plan`` (:data:`OBS_SOURCES`); returns the fields of :class:`StepQuantities` as a tuple.

    ``ori_index`` are the readout offsets of the bodies' 6D entries, ``grid`` is ``(x0, y0, res)``
    of the height raster, ``scan_cells`` ``(yaw_bins, N)`` the scan's flat cell offsets,
    ``ref_joint_pos`` and ``ref_joint_vel`` the reference windows of the frame and
    ``default_joint_pos`` ``q0``."""
    nb, nj = layout[_BODIES], layout[_JOINTS]
    ne, nc = layout[_END_EFFECTORS], layout[_CONTACT_BODIES]
    root_at, ee_at, d0 = layout[_ROOT_AXES_AT], layout[_EE_POS_AT], layout[_DIFFERENCES_AT]
    contact_at, quat_at = layout[_CONTACT_AT], layout[_BODY_QUAT_AT]
    r_off, r_qb = layout[_ROW_BODY_OFFSET_AT], layout[_ROW_QUAT_BASIS_AT]
    r_ee, r_term, r_diff = layout[_ROW_EE_Z_AT], layout[_ROW_TERMINATION_AT], layout[_ROW_DIFF_AT]
    margin, nx, ny = layout[_SCAN_MARGIN], layout[_RASTER_NX], layout[_RASTER_NY]
    bins = layout[_YAW_BINS]

    px, py, pz = s[0], s[1], s[2]
    qw, qx, qy, qz = s[3], s[4], s[5], s[6]
    x0, x1, x2, y0, y1, y2, z0, z1, z2 = s[7], s[8], s[9], s[10], s[11], s[12], s[13], s[14], s[15]
    rx, ry, rz = row[0], row[1], row[2]
    sw, sx, sy, sz = row[3], row[4], row[5], row[6]
    r0, r1, r2 = row[7], row[8], row[9]  # R^ref_a[0, :]
    a0, a1, a2, b0, b1, b2 = row[10], row[11], row[12], row[13], row[14], row[15]

    # dyaw: entries (0, 0) and (1, 0) of R_a R^ref_a^T, normalised
    c = x0 * r0 + y0 * r1 + z0 * r2
    sn = x1 * r0 + y1 * r1 + z1 * r2
    norm = math.hypot(c, sn)
    if norm > 1e-9:
        c, sn = c / norm, sn / norm
    else:
        c, sn = 1.0, 0.0
    ch = math.sqrt(max(0.0, 0.5 * (1.0 + c)))
    sh = math.copysign(math.sqrt(max(0.0, 0.5 * (1.0 - c))), sn)

    # torso frame: R_a^T (p^ref_a - p_a), 6d(R_a^T R^ref_a), R_p^T v_p
    dx, dy, dz = rx - px, ry - py, rz - pz
    torso_out[0] = x0 * dx + x1 * dy + x2 * dz
    torso_out[1] = y0 * dx + y1 * dy + y2 * dz
    torso_out[2] = z0 * dx + z1 * dy + z2 * dz
    torso_out[3] = x0 * a0 + x1 * a1 + x2 * a2
    torso_out[4] = x0 * b0 + x1 * b1 + x2 * b2
    torso_out[5] = y0 * a0 + y1 * a1 + y2 * a2
    torso_out[6] = y0 * b0 + y1 * b1 + y2 * b2
    torso_out[7] = z0 * a0 + z1 * a1 + z2 * a2
    torso_out[8] = z0 * b0 + z1 * b1 + z2 * b2
    vx, vy, vz = root_vel[0], root_vel[1], root_vel[2]
    for k in range(3):
        torso_out[9 + k] = (
            vx * s[root_at + 3 * k] + vy * s[root_at + 3 * k + 1] + vz * s[root_at + 3 * k + 2]
        )
    for i in range(6 * nb):
        body_ori_out[i] = s[ori_index[i]]

    # errors: soft-limit excess, joints, re-anchored body positions, velocities
    limit = 0.0
    for j in range(nj):
        e = abs(row[r_diff + j] - s[d0 + j]) - soft_half[j]
        if e > 0.0:
            limit += e
    jp = 0.0
    jv = 0.0
    for j in range(nj):
        e = row[r_diff + nj + j] - s[d0 + nj + j]
        jp += e * e
        e = row[r_diff + 2 * nj + j] - s[d0 + 2 * nj + j]
        jv += e * e
    p_at = 3 * nj
    bp = 0.0
    for b in range(nb):
        ox, oy, oz = row[r_off + 3 * b], row[r_off + 3 * b + 1], row[r_off + 3 * b + 2]
        rel_x = ox * c - oy * sn + px
        rel_y = ox * sn + oy * c + py
        rel_z = oz + rz
        at = r_diff + p_at + 3 * b
        row[at], row[at + 1], row[at + 2] = rel_x, rel_y, rel_z
        q = d0 + p_at + 3 * b
        ex, ey, ez = rel_x - s[q], rel_y - s[q + 1], rel_z - s[q + 2]
        bp += ex * ex + ey * ey + ez * ez
    lv = 0.0
    av = 0.0
    for i in range(3 * nb):
        e = row[r_diff + p_at + 3 * nb + i] - s[d0 + p_at + 3 * nb + i]
        lv += e * e
        e = row[r_diff + p_at + 6 * nb + i] - s[d0 + p_at + 6 * nb + i]
        av += e * e
    ar = 0.0
    for j in range(action.shape[0]):
        e = action[j] - prev_action[j]
        ar += e * e

    # orientations: angle(q^rel_b, q_b) from the two dot products of each body
    half_sq = 0.0
    for b in range(nb):
        u = 0.0
        w = 0.0
        for k in range(4):
            u += row[r_qb + 8 * b + k] * s[quat_at + 8 * b + k]
            w += row[r_qb + 8 * b + 4 + k] * s[quat_at + 8 * b + 4 + k]
        dot = abs(ch * u + sh * w)
        if dot < 1.0:
            half = math.acos(dot)
            half_sq += half * half
    anchor_dot = min(abs(sw * qw + sx * qx + sy * qy + sz * qz), 1.0)
    anchor_angle = 2.0 * math.acos(anchor_dot)

    contacts = 0
    for i in range(nc):
        if s[contact_at + 4 * i] != 0.0:
            contacts += 1
    ee_err = 0.0
    for e in range(ne):
        d = abs(row[r_ee + e] - s[ee_at + 3 * e + 2])
        if d > ee_err:
            ee_err = d

    # height scan: the yaw bin of R_a's first column, the torso's raster cell
    k = int(round(math.atan2(x1, x0) * (bins / (2.0 * math.pi)))) % bins
    ci = min(max(int((px - grid[0]) / grid[2]), margin), nx - 1 - margin)
    cj = min(max(int((py - grid[1]) / grid[2]), margin), ny - 1 - margin)
    cell = cj * nx + ci
    for i in range(scan_out.shape[0]):
        scan_out[i] = pz - raster[scan_cells[k, i] + cell]

    # the observation group: each segment (source, offset, size) cast to float32 as it is copied
    # (one plain loop per segment: the source picked once, not per element)
    at = 0
    for g in range(obs_plan.shape[0]):
        src, off, size = obs_plan[g, 0], obs_plan[g, 1], obs_plan[g, 2]
        if src == 0:
            _copy_segment(obs_out, at, ref_joint_pos, off, size)
        elif src == 1:
            _copy_segment(obs_out, at, ref_joint_vel, off, size)
        elif src == 2:
            _copy_segment(obs_out, at, torso_out, off, size)
        elif src == 3:
            _copy_segment(obs_out, at, root_vel, off, size)
        elif src == 4:
            _copy_segment(obs_out, at, s, off, size)
        elif src == 5:
            for i in range(size):
                obs_out[at + i] = s[off + i] - default_joint_pos[i]
        elif src == 6:
            _copy_segment(obs_out, at, action, off, size)
        elif src == 7:
            _copy_segment(obs_out, at, body_ori_out, off, size)
        else:
            _copy_segment(obs_out, at, scan_out, off, size)
        at += size

    return (  # the fields of StepQuantities, in order (read_step wraps them)
        dx * dx + dy * dy + dz * dz,
        anchor_angle * anchor_angle,
        bp / nb,
        4.0 * half_sq / nb,
        lv / nb,
        av / nb,
        jp / nj,
        jv / nj,
        ar,
        limit,
        float(contacts),
        ee_err,
        abs(row[r_term] - pz),
        abs(row[r_term + 1] - z2),
    )
