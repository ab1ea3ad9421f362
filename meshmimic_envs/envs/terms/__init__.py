"""The tracking MDP as data: observation, reward and termination terms.

Each term is a small function ``(env, **params) -> np.ndarray`` whose docstring states its formula;
a config (:mod:`meshmimic_envs.envs.config`) keeps them in name-keyed dicts, so a variant changes
one entry by key and the ``info`` names come from the keys. Terms read the quantities
:class:`~meshmimic_envs.envs.tracking.MeshMimicEnv` updates once per control step (robot
``body_*_w`` of the tracked bodies, the reference ``ref_*`` at the current frame, ``anchor``), so no
term runs MuJoCo itself."""
