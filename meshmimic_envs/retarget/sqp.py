"""Per-frame SQP over ``q = (root pose, 29 joints)`` with hard constraints.

Each iteration linearises at the current ``q`` with MuJoCo Jacobians and solves, for the step ``dq``
(nv = 35, MuJoCo's velocity coordinates, applied with ``mj_integratePos``)::

    min   w_lap ||R + J_R dq||^2                   Laplacian energy (Gauss-Newton)
        + w_smooth ||(q - q_prev) + dq||^2          temporal smoothness
        + w_posture ||q_j + dq_j - q_default||^2    joints the keypoints leave free (wrists)
        + w_land (c_e + n_e^T J_e dq)^2 + w_flat    a landing end effector onto the surface
        + w_damp ||dq||^2
    s.t.  q_lo <= q_j + dq_j <= q_hi                joint position limits
          |q_j + dq_j - q_prev_j| <= s v_max dt     joint velocity limits w.r.t. the previous frame
          |x + dx - x_prev - s_prev| <= a dt^2      root acceleration bound (cfg.base_accel_limit;
                                                    s_prev the root's previous step, per axis)
          sdf(p) - r + grad^T J_p dq >= margin      non-penetration, collision spheres near terrain
                                                    and each capsule's axis point nearest it
                                                    (a swing foot's: margin + swing clearance)
          J_foot dq = (p*, log(R* R^T)) - (p, 0)    stance-foot anchoring (position, orientation)
          J_hand dq = p* - p                        supporting-hand anchoring (position only)
          |dq_i| <= trust_region                    trust region

``J_R = kron(L_K, I_3) J_X``. The QP goes to a maintained solver: Clarabel, called directly
(default), or any ``qpsolvers`` backend by name (``daqp`` is ~2x faster on these dense 35-variable
QPs). A penetrating sphere is asked to recover at most 5 cm per iteration so that the step stays
feasible within the trust region. :func:`build_frame_qp` returns the problem, :func:`solve_frame_qp`
solves it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import qpsolvers
from scipy.spatial.transform import Rotation

from meshmimic_envs.errors import RetargetFailed
from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.interaction_mesh import InteractionMesh
from meshmimic_envs.retarget.kinematics import G1Kinematics
from meshmimic_envs.robots import g1

_MAX_RECOVERY = 0.05  # m per iteration asked of a penetrating sphere


@dataclass
class FrameGoals:
    """What one frame asks of the robot besides the mesh energy."""

    anchors: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    """Foot body id -> (world position (3,), rotation (3, 3)) held fixed (hard equality)."""
    position_anchors: dict[int, np.ndarray] = field(default_factory=dict)
    """Hand body id -> world position (3,) of its origin held fixed (hard equality); the body may
    rotate about it."""
    landing: list[int] = field(default_factory=list)
    """End-effector indices (0, 1 feet; 2, 3 hands) to pull onto the surface (soft)."""
    swing: list[int] = field(default_factory=list)
    """Feet (0, 1) in swing: their collision spheres keep ``cfg.swing_clearance`` above the
    terrain (hard, like non-penetration)."""
    base_step: np.ndarray | None = None
    """The root's position step over the previous frame (3,), m, when ``cfg.base_accel_limit``
    bounds this frame's step to within ``base_accel_limit dt^2`` of it (per axis, a bound)."""


@dataclass
class FrameQP:
    """``min 1/2 x^T P x + c^T x  s.t.  G x <= h,  A x = b,  lb <= x <= ub`` with a name per row."""

    P: np.ndarray
    c: np.ndarray
    G: np.ndarray
    h: np.ndarray
    A: np.ndarray
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    g_names: list[str]
    a_names: list[str]
    bound_names: list[list[str]]
    """Per variable, what set its bounds (trust region, joint limit, velocity limit)."""

    def active_constraints(self, tol: float = 1e-6) -> list[str]:
        """Rows tight or violated at ``dq = 0`` (and every equality): those that can make the QP
        infeasible."""
        out = list(self.a_names)
        out += [n for n, hi in zip(self.g_names, self.h, strict=True) if hi <= tol]
        for i, names in enumerate(self.bound_names):
            if self.lb[i] > self.ub[i] - tol or self.lb[i] >= -tol or self.ub[i] <= tol:
                out += [f"{n} (dof {i})" for n in names if "trust" not in n]
        return out


_DOF_NAMES = ("root_x", "root_y", "root_z", "root_rx", "root_ry", "root_rz") + g1.JOINT_NAMES


def _end_effector_points(kin: G1Kinematics, e: int) -> np.ndarray:
    return (list(kin.foot_points) + list(kin.hand_points))[e]


def build_frame_qp(
    kin: G1Kinematics,
    qpos: np.ndarray,
    qpos_prev: np.ndarray | None,
    mesh: InteractionMesh,
    terrain,
    cfg: RetargetCfg,
    *,
    goals: FrameGoals,
    trust_region: float,
    dt: float,
    soft_anchors: bool = False,
    relax_penetration: bool = False,
) -> FrameQP:
    """The QP of one SQP iteration at ``qpos`` (see the module docstring). Calls
    ``kin.set(qpos)``.

    ``relax_penetration``: a sphere already inside the terrain must only not go deeper
    (``grad . J dq >= 0``) instead of recovering this step; ``dq = 0`` is then feasible, so the QP
    always is (the last fallback of :func:`solve_frame`; the penetration correction runs after)."""
    nv = kin.nv
    kin.set(qpos)
    P = np.zeros((nv, nv))
    c = np.zeros(nv)

    def add_ls(jac: np.ndarray, res: np.ndarray, w: float) -> None:  # w ||res + jac dq||^2
        nonlocal c
        P[:] += 2.0 * w * jac.T @ jac
        c = c + 2.0 * w * jac.T @ res

    # interaction-mesh energy
    x = kin.keypoints()
    jx = kin.keypoint_jacobian(x).reshape(len(x), 3, nv)
    lk = mesh.laplacian[:, : mesh.num_keypoints]
    jr = np.einsum("nk,kav->nav", lk, jx).reshape(-1, nv)
    add_ls(jr, mesh.residual(x).ravel(), cfg.w_laplacian)
    # regularisers
    if qpos_prev is not None and cfg.w_smooth > 0:
        add_ls(np.eye(nv), kin.difference(qpos, qpos_prev), cfg.w_smooth)
    if cfg.w_posture > 0:
        sel = np.zeros((nv - 6, nv))
        sel[:, 6:] = np.eye(nv - 6)
        add_ls(sel, qpos[7:] - g1.DEFAULT_JOINT_POS, cfg.w_posture)
    P[:] += 2.0 * cfg.w_damping * np.eye(nv)

    # collision spheres
    pts = kin.collision_points()
    dist, grad = terrain.sdf(pts)
    clearance = np.asarray(dist) - kin.point_radius
    grad = np.asarray(grad)
    g_rows, h_rows, g_names = [], [], []
    margin = np.full(len(pts), cfg.collision_margin)
    for e in goals.swing:
        margin[kin.foot_points[e]] += cfg.swing_clearance
    for i in np.flatnonzero(clearance < cfg.activation_distance):
        jp = kin.point_jacobian(pts[i], kin.point_body[i])
        need = min(margin[i] - clearance[i], _MAX_RECOVERY)
        if relax_penetration:
            need = min(need, 0.0)
        g_rows.append(-(grad[i] @ jp))
        h_rows.append(-need)
        g_names.append(
            f"non-penetration {kin.point_names[i]} (clearance {clearance[i] * 100:.1f} cm)"
        )
    if cfg.capsule_closest_points:
        # a capsule's axis point nearest the terrain, where no sphere of the capsule lies
        sphere_min = np.array([clearance[ix].min() for ix in kin.capsule_points])
        near = np.flatnonzero(sphere_min < cfg.activation_distance + kin.capsule_gap)
        cpts, cdist, cgrad = kin.capsule_closest_points(terrain.sdf, near)
        swing_bodies = {kin.foot_bodies[e] for e in goals.swing}
        for j, cap in enumerate(near):
            clear = cdist[j] - kin.capsule_radius[cap]
            if clear >= cfg.activation_distance or clear >= sphere_min[cap] - 1e-4:
                continue  # far, or a sphere of the capsule holds it already
            body = kin.capsule_body[cap]
            want = cfg.collision_margin + (cfg.swing_clearance if body in swing_bodies else 0.0)
            need = min(want - clear, _MAX_RECOVERY)
            if relax_penetration:
                need = min(need, 0.0)
            g_rows.append(-(cgrad[j] @ kin.point_jacobian(cpts[j], body)))
            h_rows.append(-need)
            g_names.append(
                f"non-penetration {kin.capsule_names[cap]} nearest point (clearance "
                f"{clear * 100:.1f} cm)"
            )

    # landing end effectors
    for e in goals.landing:
        idx = _end_effector_points(kin, e)
        i = idx[np.argmin(clearance[idx])]
        jp = kin.point_jacobian(pts[i], kin.point_body[i])
        add_ls((grad[i] @ jp)[None], np.array([clearance[i] - cfg.collision_margin]), cfg.w_landing)
        if e < 2 and cfg.w_flat_foot > 0:
            body = kin.foot_bodies[e]
            _, rot = kin.body_pose(body)
            z = rot[:, 2]
            err = np.cross(z, grad[i])  # rotation taking the sole normal onto the surface normal
            proj = np.eye(3) - np.outer(z, z)
            _, jrot = kin.body_pose_jacobian(body)
            add_ls(proj @ jrot, -proj @ err, cfg.w_flat_foot)

    # stance anchors
    a_rows, b_rows, a_names = [], [], []
    for body, (pos_star, rot_star) in goals.anchors.items():
        pos, rot = kin.body_pose(body)
        jpos, jrot = kin.body_pose_jacobian(body)
        rot_err = Rotation.from_matrix(rot_star @ rot.T).as_rotvec()
        name = kin.model.body(body).name
        if soft_anchors:
            add_ls(np.concatenate([jpos, jrot]), -np.concatenate([pos_star - pos, rot_err]), 1e3)
        else:
            a_rows += [jpos, jrot]
            b_rows += [pos_star - pos, rot_err]
            a_names += [f"stance anchor {name} {k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    for body, pos_star in goals.position_anchors.items():
        pos, _ = kin.body_pose(body)
        jpos, _ = kin.body_pose_jacobian(body)
        name = kin.model.body(body).name
        if soft_anchors:
            add_ls(jpos, -(pos_star - pos), 1e3)
        else:
            a_rows.append(jpos)
            b_rows.append(pos_star - pos)
            a_names += [f"hand anchor {name} {k}" for k in ("x", "y", "z")]

    # bounds: trust region, joint limits, velocity limits
    lb = np.full(nv, -trust_region)
    ub = np.full(nv, trust_region)
    bound_names = [["trust region"] for _ in range(nv)]
    qj = qpos[7:]
    lo, hi = kin.joint_limits[:, 0] - qj, kin.joint_limits[:, 1] - qj
    for k in range(nv - 6):
        if lo[k] > lb[6 + k]:
            lb[6 + k] = lo[k]
            bound_names[6 + k].append(f"joint limit {_DOF_NAMES[6 + k]}")
        if hi[k] < ub[6 + k]:
            ub[6 + k] = hi[k]
            bound_names[6 + k].append(f"joint limit {_DOF_NAMES[6 + k]}")
    if qpos_prev is not None:
        vmax = cfg.velocity_limit_scale * kin.velocity_limits * dt
        d = qpos_prev[7:] - qj
        for k in range(nv - 6):
            if d[k] - vmax[k] > lb[6 + k]:
                lb[6 + k] = d[k] - vmax[k]
                bound_names[6 + k].append(f"velocity limit {_DOF_NAMES[6 + k]}")
            if d[k] + vmax[k] < ub[6 + k]:
                ub[6 + k] = d[k] + vmax[k]
                bound_names[6 + k].append(f"velocity limit {_DOF_NAMES[6 + k]}")
    if qpos_prev is not None and goals.base_step is not None and not relax_penetration:
        # the root's velocity changes by at most base_accel_limit dt per frame (no one-frame snap
        # when a hold is released); dropped with the last fallback
        reach = cfg.base_accel_limit * dt * dt
        aim = qpos_prev[:3] + goals.base_step - qpos[:3]
        for k in range(3):
            if aim[k] - reach > lb[k]:
                lb[k] = min(aim[k] - reach, ub[k])
                bound_names[k].append(f"base acceleration limit {'xyz'[k]}")
            if aim[k] + reach < ub[k]:
                ub[k] = max(aim[k] + reach, lb[k])
                bound_names[k].append(f"base acceleration limit {'xyz'[k]}")

    G = np.array(g_rows).reshape(-1, nv)
    A = np.concatenate(a_rows).reshape(-1, nv) if a_rows else np.zeros((0, nv))
    return FrameQP(
        P=0.5 * (P + P.T),
        c=c,
        G=G,
        h=np.array(h_rows),
        A=A,
        b=np.concatenate(b_rows) if b_rows else np.zeros(0),
        lb=lb,
        ub=ub,
        g_names=g_names,
        a_names=a_names,
        bound_names=bound_names,
    )


def _solve_clarabel(qp: FrameQP) -> np.ndarray | None:
    """Clarabel called directly: ``[A; G; I; -I] x + s = [b; h; ub; -lb]``, ``s`` in zero x
    nonnegative cones.

    Calling it directly skips qpsolvers' dense-to-sparse conversions, which cost ~5x the solve
    itself here.
    """
    import clarabel
    from scipy import sparse

    n = len(qp.c)
    eye = np.eye(n)
    con = sparse.csc_matrix(np.vstack([qp.A, qp.G, eye, -eye]))
    rhs = np.concatenate([qp.b, qp.h, qp.ub, -qp.lb])
    cones = ([clarabel.ZeroConeT(len(qp.b))] if len(qp.b) else []) + [
        clarabel.NonnegativeConeT(len(qp.h) + 2 * n)
    ]
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    sol = clarabel.DefaultSolver(
        sparse.csc_matrix(np.triu(qp.P)), qp.c, con, rhs, cones, settings
    ).solve()
    if sol.status not in (clarabel.SolverStatus.Solved, clarabel.SolverStatus.AlmostSolved):
        return None
    return np.asarray(sol.x)


def solve_frame_qp(qp: FrameQP, solver: str = "clarabel") -> np.ndarray | None:
    """The QP's minimiser, or None when the solver finds it infeasible (or bounds cross).

    ``solver="clarabel"`` calls Clarabel directly; any other name goes through
    ``qpsolvers.solve_qp``.
    """
    if np.any(qp.lb > qp.ub):
        return None
    if solver == "clarabel":
        x = _solve_clarabel(qp)
    else:
        kw = {}
        if len(qp.h):
            kw.update(G=qp.G, h=qp.h)
        if len(qp.b):
            kw.update(A=qp.A, b=qp.b)
        try:
            x = qpsolvers.solve_qp(qp.P, qp.c, lb=qp.lb, ub=qp.ub, solver=solver, **kw)
        except qpsolvers.SolverNotFound:
            raise
        except Exception:  # a solver that raises on infeasibility
            return None
    if x is None or not np.all(np.isfinite(x)):
        return None
    return x


def solve_frame(
    kin: G1Kinematics,
    qpos_init: np.ndarray,
    qpos_prev: np.ndarray | None,
    mesh: InteractionMesh,
    terrain,
    cfg: RetargetCfg,
    *,
    goals: FrameGoals,
    iters: int,
    trust_region: float,
    dt: float,
    frame: int,
) -> np.ndarray:
    """Run up to ``iters`` SQP iterations from ``qpos_init``; returns the new ``qpos`` (36,).

    Joint angles are clipped into their position and velocity limits after each step (removing the
    QP solver's tolerance-level overshoot).

    Raises:
        RetargetFailed: a QP is infeasible (after retries with soft foot and hand anchors, then
            also with penetrating spheres only kept from going deeper, if
            ``cfg.soften_on_infeasible``); the message names the frame and the active constraints.
    """
    q = np.array(qpos_init, dtype=float, copy=True)
    lim = kin.joint_limits

    def build(qpos: np.ndarray, **relax) -> FrameQP:
        return build_frame_qp(
            kin,
            qpos,
            qpos_prev,
            mesh,
            terrain,
            cfg,
            goals=goals,
            trust_region=trust_region,
            dt=dt,
            **relax,
        )

    for _ in range(iters):
        qp = build(q)
        dq = solve_frame_qp(qp, cfg.solver)
        # fallbacks, weakest relaxation first: soft foot and hand anchors, then also no-deeper
        # penetration
        fallbacks = [{"soft_anchors": True}] if goals.anchors or goals.position_anchors else []
        fallbacks.append({"soft_anchors": True, "relax_penetration": True})
        for relax in fallbacks if cfg.soften_on_infeasible else ():
            if dq is not None:
                break
            dq = solve_frame_qp(build(q, **relax), cfg.solver)
        if dq is None:
            active = qp.active_constraints()
            shown = "; ".join(active[:20]) + (
                f"; ... ({len(active)} in all)" if len(active) > 20 else ""
            )
            raise RetargetFailed(
                f"frame {frame}: the QP is infeasible ({cfg.solver}); active constraints: "
                f"{shown or 'none'}"
            )
        q = kin.integrate(q, dq)
        qj = np.clip(q[7:], lim[:, 0], lim[:, 1])
        if qpos_prev is not None:
            vmax = cfg.velocity_limit_scale * kin.velocity_limits * dt
            qj = np.clip(qj, qpos_prev[7:] - vmax, qpos_prev[7:] + vmax)
        q[7:] = qj
        if np.max(np.abs(dq)) < cfg.step_tol:
            break
    return q
