"""The simulation part of the tracking env: one compiled ``MjModel`` that several robots' ``MjData``
step on.

A compiled model of a scene is about 71 MB (CB2; 50 MB of it the bounding-volume hierarchies of the
G1's visual meshes), an ``MjData`` about 16 MB. Robots share a model through a :class:`ModelSlot`.
Two things in the model belong to the robot being stepped, so a slot serves one robot at a time:
the randomised fields (friction of the robot's colliders and the torso's centre of mass, written
per episode, ``envs/randomization.py``), which each robot writes into the model before MuJoCo runs
it when another robot ran there last (:meth:`ModelSlot.bind`: 33 + 3 numbers), and the sensor
flag the step toggles around its last substep (``MjOption.disableflags``). The batched env
(``envs/vector.py``) gives each of its worker threads one slot, robot ``i`` the slot of worker
``i % threads``, so a worker steps its robots one after another on its model and no two threads
touch one model: ``threads`` models for any number of robots (2 x 71 MB on two cores, where each
robot held its own before). Each robot's floats are those of a robot alone on its model
(``tests/test_vector.py``)."""

from __future__ import annotations

import mujoco


class ModelSlot:
    """A compiled model and the robot whose randomised fields it holds now (``owner``)."""

    __slots__ = ("model", "owner")

    def __init__(self, model: mujoco.MjModel):
        self.model = model
        self.owner = None

    def bind(self, robot) -> None:
        """Make the model hold ``robot``'s randomised fields (``robot.randomizer.apply()``)."""
        robot.randomizer.apply()
        self.owner = robot
