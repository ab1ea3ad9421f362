"""The MuJoCo world in viser, its converted geometry cached on disk and sent once.

mjviser's :class:`~mjviser.ViserMujocoScene` turns each body's geoms into a trimesh, then into a
GLB, every time a viewer starts (about 1 s of CPU for the G1 on these cores), and sends what it
does not show too: the G1's collision capsules (group 3, hidden) and a convex hull of every
mesh body (hidden). :class:`ViewScene` keeps mjviser's batching, camera tracking, GUI and
per-frame updates (:meth:`update_from_arrays` sends only the bodies' positions and
orientations), and changes what is sent at the start:

- the geometry comes from a :class:`ScenePayload`: the GLB bytes of each batched body group and of
  each fixed (terrain) group, built once and cached under ``<cache>/view/scene-<key>.npz``
  (``$MESHMIMIC_CACHE`` or ``~/.cache/meshmimic``), ``<key>`` a sha256 of the compiled model's
  bytes (``mj_saveModel``: its meshes, colours, sizes and names) and of the converters' versions,
  written atomically; a changed scene, robot or colour gives a new key;
- geoms of groups 3-5 (hidden by default: the G1's collision capsules) are not sent, nor the
  convex hulls, which are built when "Convex hull" is first switched on;
- no level-of-detail meshes: viser's client would compute them in JavaScript
  (meshoptimizer) for every mesh of more than 2,000 vertices before its first frame.
"""

from __future__ import annotations

import io

import mujoco
import numpy as np
from mjviser import ViserMujocoScene
from mjviser import conversions as mjv_conversions
from mjviser.conversions import (
    get_body_name,
    group_geoms_by_visual_compat,
    is_fixed_body,
    merge_geoms,
)
from mjviser.scene import _MeshGroup

from meshmimic_envs.view.payload import (
    DRAWN_GROUPS,
    PAYLOAD_VERSION,
    MeshGroup,
    ScenePayload,
    add_floor_grid,
    payload_key,
    payload_path,
)

__all__ = [
    "DRAWN_GROUPS",
    "PAYLOAD_VERSION",
    "MeshGroup",
    "ScenePayload",
    "ViewScene",
    "build_payload",
    "payload_key",
    "payload_path",
    "scene_payload",
    "view_scene",
]


def scene_payload(model: mujoco.MjModel, *, cache: bool = True) -> ScenePayload:
    """The model's payload: read from the cache when its key is there, else built (and written
    there with ``cache``)."""
    key = payload_key(model)
    path = payload_path(key)
    if cache and path.is_file():
        try:
            return ScenePayload.load(path)
        except (OSError, ValueError, KeyError):  # a damaged file is rebuilt
            pass
    payload = build_payload(model, key)
    if cache:
        payload.save(path)
    return payload


def _glb(mesh) -> bytes:
    with io.BytesIO() as buf:
        mesh.export(buf, file_type="glb")
        return buf.getvalue()


def build_payload(
    model: mujoco.MjModel, key: str = "", groups: tuple[int, ...] = tuple(range(DRAWN_GROUPS))
) -> ScenePayload:
    """Convert the model's geoms of ``groups`` (default: the drawn ones) as mjviser does (the
    same grouping, merging and colours)."""
    speed_up_mjviser()
    m = model
    by_body: dict[tuple[bool, int, int], list[int]] = {}
    for g in range(m.ngeom):
        if m.geom_rgba[g, 3] == 0 or int(m.geom_group[g]) not in groups:
            continue
        b = int(m.geom_bodyid[g])
        fixed = is_fixed_body(m, b)
        if fixed and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE:
            continue  # drawn as a grid
        by_body.setdefault((fixed, b, int(m.geom_group[g])), []).append(g)

    def group(name, geom_ids, **kw) -> MeshGroup:
        mesh = merge_geoms(m, geom_ids)
        return MeshGroup(
            name=name,
            glb=_glb(mesh),
            vertices=np.asarray(mesh.vertices, np.float32),
            faces=np.asarray(mesh.faces, np.int32),
            **kw,
        )

    fixed, batched = [], {}
    for (is_fixed, b, gid), geoms in by_body.items():
        subgroups = group_geoms_by_visual_compat(m, geoms)
        for sub, ids in enumerate(subgroups):
            if is_fixed:
                suffix = f"/sub{sub}" if len(subgroups) > 1 else ""
                name = f"/fixed_bodies/{get_body_name(m, b)}/group{gid}{suffix}"
                fixed.append(group(name, ids, body_ids=[b], group_id=gid))
                continue
            mocap = bool(m.body_mocapid[b] >= 0)
            fp = (ViserMujocoScene._geom_subgroup_fingerprint(m, ids, mocap), gid, sub)
            if fp in batched:  # identical geometry on another body: one more instance
                batched[fp].body_ids.append(b)
                continue
            suffix = f"/sub{sub}" if sub > 0 else ""
            name = f"/bodies/{get_body_name(m, b)}/group{gid}{suffix}"
            batched[fp] = group(name, ids, body_ids=[b], group_id=gid, mocap=mocap)
    return ScenePayload(key=key, bodies=list(batched.values()), fixed=fixed)


class ViewScene(ViserMujocoScene):
    """mjviser's scene with its geometry from a :class:`ScenePayload` (see the module)."""

    def __init__(
        self, server, model, num_envs: int, *, payload: ScenePayload, adopt: dict | None = None
    ):
        self.payload = payload
        self.grids: list = []
        self._late_groups: set[int] = set()
        # handles already on the page (:mod:`.first`, by scene-tree name) are taken over, not
        # sent again; mjviser's constructor adds the "/fixed_bodies" frame itself
        self._adopt = dict(adopt or {})
        scene_api = server.scene
        if "/fixed_bodies" in self._adopt:
            add_frame, frame = scene_api.add_frame, self._adopt["/fixed_bodies"]
            scene_api.add_frame = lambda name, **kw: (
                frame if name == "/fixed_bodies" else add_frame(name, **kw)
            )
        try:
            super().__init__(server, model, num_envs)
        finally:
            scene_api.__dict__.pop("add_frame", None)

    def _add_fixed_geometry(self) -> None:
        m = self.mj_model
        for g in range(m.ngeom):
            b = int(m.geom_bodyid[g])
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE and is_fixed_body(m, b):
                name = f"/fixed_bodies/{get_body_name(m, b)}/"
                name += mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom{g}"
                grid = self._adopt.get(name)
                if grid is None:
                    grid = add_floor_grid(
                        self.server.scene, name, position=m.geom_pos[g], wxyz=m.geom_quat[g]
                    )
                self.grids.append(grid)
        for k, fg in enumerate(self.payload.fixed):
            b = fg.body_ids[0]
            handle = self._adopt.get(fg.name)
            if handle is None:
                handle = self.server.scene.add_glb(
                    fg.name,
                    fg.glb,
                    cast_shadow=False,
                    receive_shadow=0.2,
                    position=self.mj_data.xpos[b],
                    wxyz=self.mj_data.xquat[b],
                    visible=self.geom_groups_visible[fg.group_id],
                )
            self._fixed_geom_handles[(b, fg.group_id, k)] = handle

    def _create_mesh_handles_by_group(self) -> None:
        m = self.mj_model
        with self.server.atomic():
            for bg in self.payload.bodies:
                n = len(bg.body_ids) * self.num_envs
                handle = self._adopt.get(bg.name)
                if handle is None:
                    handle = self.server.scene.add_batched_glb(
                        bg.name,
                        bg.glb,
                        batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                        batched_positions=np.zeros((n, 3)),
                        lod="off",
                        visible=self.geom_groups_visible[bg.group_id],
                    )
                ids = np.array(bg.body_ids, dtype=np.int32)
                mocap = (
                    np.array([m.body_mocapid[b] for b in bg.body_ids], dtype=np.int32)
                    if bg.mocap
                    else None
                )
                self._mesh_groups.append(_MeshGroup(handle, ids, bg.group_id, mocap))

    def _sync_visibilities(self) -> None:
        """mjviser's, after sending the geoms of a group that was not sent at the start (3-5,
        the G1's collision capsules) the first time its "Groups" checkbox is ticked."""
        for gid in range(DRAWN_GROUPS, len(self.geom_groups_visible)):
            if self.geom_groups_visible[gid] and gid not in self._late_groups:
                self._late_groups.add(gid)
                self._add_group(gid)
        super()._sync_visibilities()

    def _add_group(self, gid: int) -> None:
        """Convert and send the geoms of group ``gid`` (batched and fixed, as at the start)."""
        m = self.mj_model
        extra = build_payload(m, groups=(gid,))
        with self.server.atomic():
            for fg in extra.fixed:
                b = fg.body_ids[0]
                self._fixed_geom_handles[(b, gid, len(self._fixed_geom_handles))] = (
                    self.server.scene.add_glb(
                        fg.name,
                        fg.glb,
                        cast_shadow=False,
                        receive_shadow=0.2,
                        position=self.mj_data.xpos[b],
                        wxyz=self.mj_data.xquat[b],
                    )
                )
            for bg in extra.bodies:
                n = len(bg.body_ids) * self.num_envs
                handle = self.server.scene.add_batched_glb(
                    bg.name,
                    bg.glb,
                    batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)),
                    batched_positions=np.zeros((n, 3)),
                    lod="off",
                )
                ids = np.array(bg.body_ids, dtype=np.int32)
                mocap = (
                    np.array([m.body_mocapid[b] for b in bg.body_ids], dtype=np.int32)
                    if bg.mocap
                    else None
                )
                self._mesh_groups.append(_MeshGroup(handle, ids, gid, mocap))

    def _compute_hull_body_meshes(self) -> None:
        """Deferred: built when "Convex hull" is first switched on."""

    @property
    def show_convex_hull(self) -> bool:
        return self._show_convex_hull

    @show_convex_hull.setter
    def show_convex_hull(self, value: bool) -> None:
        with self._update_lock:
            if value and not self._hull_body_meshes:
                ViserMujocoScene._compute_hull_body_meshes(self)
                self._build_hull_handles()
            ViserMujocoScene.show_convex_hull.fset(self, value)


def view_scene(server, model: mujoco.MjModel, num_envs: int, *, cache: bool = True) -> ViewScene:
    """A :class:`ViewScene` of ``model`` on ``server`` (its payload from the cache)."""
    return ViewScene(server, model, num_envs, payload=scene_payload(model, cache=cache))


def speed_up_mjviser() -> None:
    """mjviser's ``_can_merge_vertices`` builds a Python set of every vertex colour of every body
    mesh (60 % of converting the G1, about 5 s on a loaded 2-core machine). When all colours
    are equal (every body here, after :func:`.app.recolour`) its answer is True: say so without
    the set, and leave any other mesh to the original."""
    original = mjv_conversions._can_merge_vertices
    if getattr(original, "_meshmimic_fast", False):
        return

    def can_merge_vertices(mesh) -> bool:
        import trimesh

        if isinstance(mesh.visual, trimesh.visual.ColorVisuals):
            vc = mesh.visual.vertex_colors
            if vc is not None and len(vc) and bool((vc == vc[0]).all()):
                return True
        return original(mesh)

    can_merge_vertices._meshmimic_fast = True
    mjv_conversions._can_merge_vertices = can_merge_vertices


def send_pose(handle, positions: np.ndarray, wxyzs: np.ndarray) -> bool:
    """Set a batched mesh's instance positions and orientations in **one** scene message
    (viser's property setters send one message each), skipping what did not change; returns
    whether a message was queued. The handle's server-side state is updated as viser's setter
    would (in place, the wire gets private copies)."""
    from viser import _messages

    impl = handle._impl
    if impl.removed:
        return False
    props, updates = impl.props, {}
    for name, value in (("batched_positions", positions), ("batched_wxyzs", wxyzs)):
        current = getattr(props, name)
        if value.dtype != current.dtype:
            value = value.astype(current.dtype)
        if value.shape == current.shape:
            if np.array_equal(current, value):
                continue
            current[...] = value
        else:
            setattr(props, name, value.copy())
        updates[name] = value.copy()
    if not updates:
        return False
    impl.api._queue_scene_message(_messages.SceneNodeUpdateMessage(impl.name, updates))
    return True


class ClipPoses:
    """A clip's robot poses ready to send: per mesh group of a :class:`ViewScene`, its instances'
    positions ``(T, n, 3)`` and orientations ``(T, n, 4)`` as float32 (what the wire carries),
    converted once for the whole clip instead of at every frame (mjviser's
    ``update_from_arrays`` turns every body's rotation matrix into a quaternion and gathers each
    group's bodies at each frame). ``xpos (N, T, nbody, 3)``, ``xmat (N, T, nbody, 3, 3)``:
    the robots as drawn. Groups are converted when first shown (the collision capsules only
    once ticked)."""

    def __init__(self, scene: ViewScene, xpos: np.ndarray, xmat: np.ndarray):
        from viser import transforms as vtf

        self.scene, self.xpos, self.xmat = scene, xpos, xmat
        self.quat = vtf.SO3.from_matrix(xmat).wxyz  # (N, T, nbody, 4)
        self._groups: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        n = xpos.shape[0]
        self._mocap = (
            np.zeros((n, scene.mj_model.nmocap, 3)),
            np.zeros((n, scene.mj_model.nmocap, 4)),
        )

    def group(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Group ``k``'s ``(positions (T, n, 3), wxyzs (T, n, 4))``, instances robot-major as
        mjviser orders them."""
        got = self._groups.get(k)
        if got is None:
            ids = self.scene._mesh_groups[k].body_ids
            t = self.xpos.shape[1]

            def gather(a: np.ndarray, width: int) -> np.ndarray:
                return np.ascontiguousarray(
                    a[:, :, ids].transpose(1, 0, 2, 3).reshape(t, -1, width), dtype=np.float32
                )

            got = self._groups[k] = (gather(self.xpos, 3), gather(self.quat, 4))
        return got

    def simple(self) -> bool:
        """Whether frame poses can go the fast way: nothing shown that mjviser computes per
        frame (contact/force decor, visible sites, convex hulls, one selected robot only, mocap
        bodies)."""
        s = self.scene
        return not (
            s._show_convex_hull
            or s._any_decor_visible()
            or (s.show_only_selected and s.num_envs > 1)
            or any(h.visible for h in s.site_handles_by_group.values())
            or any(mg.mocap_ids is not None for mg in s._mesh_groups)
        )

    def show(self, i: int) -> int:
        """Send frame ``i``'s poses; the number of scene messages queued (for the tests)."""
        s = self.scene
        if not self.simple():  # mjviser's own path
            s.update_from_arrays(self.xpos[:, i], self.xmat[:, i])
            return -1
        offset = np.zeros(3)
        if s.camera_tracking_enabled and s._tracked_body_id is not None:
            offset = -self.xpos[s.env_idx, i, s._tracked_body_id].astype(float)
        sent = 0
        with s._update_lock:
            # mjviser re-draws from these when a GUI setting changes
            s._last_body_xpos, s._last_body_xmat = self.xpos[:, i], self.xmat[:, i]
            s._last_mocap_pos, s._last_mocap_quat = self._mocap
            s._last_env_idx, s._scene_offset = s.env_idx, offset
            s.fixed_bodies_frame.position = offset
            off32 = offset.astype(np.float32) if offset.any() else None
            with s.server.atomic():
                for k, mg in enumerate(s._mesh_groups):
                    if not mg.handle.visible:
                        continue
                    pos, quat = self.group(k)
                    sent += send_pose(
                        mg.handle, pos[i] if off32 is None else pos[i] + off32, quat[i]
                    )
        return sent
