"""What the viewer draws over mjviser's world: the reference ghost, the terrain's copies under the
robots drawn aside, the contact labels, the termination labels and the human stick figure.

Each overlay is added once (its geometry sent once) and then moved: :meth:`Overlays.draw` sets
only positions, orientations, visibility and the stick figure's points for a frame, inside the
caller's ``server.atomic()`` block, so that one frame's updates reach the browser together.
"""

from __future__ import annotations

import mujoco
import numpy as np

from meshmimic_envs.view.playback import CONTACT_BODIES, Playback

GHOST_RGB, GHOST_OPACITY = (60, 200, 90), 0.35
"""The reference ghost (see-through green)."""
HUMAN_RGB = (220, 50, 190)
"""The human stick figure (magenta)."""
CONTACT_RGB = (230, 30, 30)
"""A contact label's marker (red)."""


class Overlays:
    """The overlays of ``playback`` on ``server`` (``xpos`` ``(N, T, nbody, 3)``: the robots'
    body positions as drawn; ``root``: the body the termination label floats over)."""

    def __init__(
        self, server, playback: Playback, xpos: np.ndarray, root: int, *, terrain_rgb, bodies=()
    ):
        self.server, self.playback, self._xpos, self._root = server, playback, xpos, root
        self.human_offset = np.zeros(3)
        self._ghost = self._add_ghost(bodies) if playback.ghost_qpos is not None else None
        self.copies: dict[str, np.ndarray] = {}
        """The terrain copies' names and positions (with :attr:`copy_mesh`, see :mod:`.first`)."""
        self.copy_mesh = None
        self._add_terrain_copies(terrain_rgb)
        self._human = None
        self._contacts: dict[tuple[int, int], object] = {}
        self._ended: dict[int, object] = {}

    def add_labels(self) -> None:
        """The contact and termination labels (deferred: not needed for the first frame)."""
        self._contacts = self._add_contact_marks()
        self._ended = self._add_termination_marks()

    def add_human(self, frame: int) -> None:
        """The human stick figure (once ``playback.human`` is filled)."""
        if self.playback.human is None or self._human is not None:
            return
        self._human = self.server.scene.add_line_segments(
            "/fixed_bodies/human",
            points=self._human_segments(frame),
            colors=HUMAN_RGB,
            thickness=0.025,
        )

    def draw(self, i: int) -> None:
        """Move every overlay to frame ``i``."""
        pb = self.playback
        if self._ghost is not None:
            for b, handle in self._ghost.items():
                handle.batched_positions = self._gxpos[:, i, b].astype(np.float32)
                handle.batched_wxyzs = self._gquat[:, i, b].astype(np.float32)
        if self._human is not None:
            self._human.points = self._human_segments(i)
        if self._contacts:
            state = pb.contact_state(i)
            for (k, c), handle in self._contacts.items():
                holds = bool(state[k, c])
                if holds:
                    handle.position = self._contact_position(k, c, i)
                if handle.visible != holds:
                    handle.visible = holds
        for k, handle in self._ended.items():
            end = pb.terminal_frame(k)
            shown = i >= end
            if handle.visible != shown:
                handle.visible = shown

    # -- the ghost and the terrain copies -----------------------------------------------------

    def _add_ghost(self, bodies) -> dict[int, object]:
        """One see-through batched mesh per body (one instance per robot), from the same
        geometry the robot is drawn with (``bodies``: the scene payload's
        :class:`~.scene.MeshGroup` list; nothing is converted again)."""
        from mjviser.conversions import get_body_name
        from viser import transforms as vtf

        pb = self.playback
        gx, gm = pb.body_poses("ghost")
        self._gxpos = gx + pb.offsets[:, None, None, :]
        self._gquat = vtf.SO3.from_matrix(gm).wxyz  # (N, T, nbody, 4)
        meshes: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}
        for g in bodies:
            for b in g.body_ids:
                meshes.setdefault(b, []).append((g.vertices, g.faces))
        handles = {}
        n = pb.num_robots
        for b, parts in meshes.items():
            vertices, faces, base = [], [], 0
            for v, f in parts:
                vertices.append(v)
                faces.append(f + base)
                base += len(v)
            handles[b] = self.server.scene.add_batched_meshes_simple(
                f"/fixed_bodies/ghost/{get_body_name(pb.model, b)}",
                np.concatenate(vertices),
                np.concatenate(faces),
                batched_wxyzs=np.tile([1.0, 0, 0, 0], (n, 1)),
                batched_positions=np.zeros((n, 3)),
                batched_colors=GHOST_RGB,
                opacity=GHOST_OPACITY,
                cast_shadow=False,
                receive_shadow=False,
                lod="off",
            )
        return handles

    def _add_terrain_copies(self, rgb) -> None:
        """The terrain again under each robot drawn shifted (robot 0 stands on the world's)."""
        pb = self.playback
        folder = pb.scene_folder
        if pb.num_robots < 2 or folder is None or not (folder / "terrain.obj").is_file():
            return
        import trimesh

        mesh = trimesh.load(folder / "terrain.obj", force="mesh")
        if len(mesh.faces) == 0:
            return
        vertices = np.asarray(mesh.vertices, np.float32)
        faces = np.asarray(mesh.faces, np.int32)
        self.copy_mesh = (vertices, faces, tuple(int(c) for c in rgb))
        for k in range(1, pb.num_robots):
            name = f"/fixed_bodies/terrain_copy_{k}"
            self.copies[name] = np.asarray(pb.offsets[k], float)
            self.server.scene.add_mesh_simple(
                name, vertices, faces, color=rgb, position=pb.offsets[k]
            )

    # -- labels -------------------------------------------------------------------------------

    def _body_id(self, name: str) -> int:
        m = self.playback.model
        for prefix in ("robot/", ""):
            b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, prefix + name)
            if b >= 0:
                return b
        return -1

    def _add_contact_marks(self) -> dict[tuple[int, int], object]:
        pb = self.playback
        self._contact_body = [self._body_id(CONTACT_BODIES.get(c, "")) for c in pb.contact_names]
        marks = {}
        for k in range(pb.num_robots):
            for c, name in enumerate(pb.contact_names):
                if self._contact_body[c] < 0:
                    continue
                frame = self.server.scene.add_frame(
                    f"/fixed_bodies/contact_{k}_{name}", show_axes=False, visible=False
                )
                self.server.scene.add_icosphere(
                    f"/fixed_bodies/contact_{k}_{name}/mark", radius=0.045, color=CONTACT_RGB
                )
                self.server.scene.add_label(
                    f"/fixed_bodies/contact_{k}_{name}/label",
                    name.replace("_", " "),
                    position=(0.0, 0.0, 0.08),
                    font_screen_scale=0.8,
                )
                marks[(k, c)] = frame
        return marks

    def _contact_position(self, k: int, c: int, i: int) -> np.ndarray:
        b = self._contact_body[c]
        xpos = self._gxpos if self._ghost is not None else self._xpos
        return xpos[k, i, b]

    def _add_termination_marks(self) -> dict[int, object]:
        pb = self.playback
        marks = {}
        for k in range(pb.num_robots):
            if pb.terminated[k] is None:
                continue
            end = pb.terminal_frame(k)
            marks[k] = self.server.scene.add_label(
                f"/fixed_bodies/terminated_{k}",
                f"robot {k} terminated at frame {end}: {pb.terminated[k]}",
                visible=False,
                anchor="bottom-center",
                position=self._xpos[k, end, self._root] + (0.0, 0.0, 0.55),
            )
        return marks

    def _human_segments(self, i: int) -> np.ndarray:
        h = self.playback.human  # at clip frames: follow robot 0's reference
        p = h.positions[min(int(self.playback.ref_frame[0, i]), len(h.positions) - 1)]
        return p[h.bones] + self.human_offset + self.playback.offsets[0]
