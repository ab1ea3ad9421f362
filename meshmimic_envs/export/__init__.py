"""Export to LeRobot v3.0 datasets, written and read with pyarrow alone (no Hugging Face hub).

- :func:`export_lerobot` writes episodes (atomically; create, overwrite or append) and
  :func:`load_lerobot` reads a dataset back.
- :func:`export_clip` / :func:`export_scene_clip`: a reference :class:`~meshmimic_envs.clips.Clip`
as an episode.
- :func:`export_rollouts`: policy rollouts of a Gymnasium env (``MeshMimic-<Scene>-v0``) as
episodes.
"""

from meshmimic_envs.export.clip_dataset import (  # noqa: F401
    clip_episode,
    clip_features,
    export_clip,
    export_scene_clip,
)
from meshmimic_envs.export.features import Feature, aggregate_stats, feature_stats  # noqa: F401
from meshmimic_envs.export.lerobot_reader import LeRobotData, load_lerobot  # noqa: F401
from meshmimic_envs.export.lerobot_writer import (  # noqa: F401
    DatasetCard,
    DatasetExists,
    EpisodeData,
    export_lerobot,
)
from meshmimic_envs.export.rollouts import (  # noqa: F401
    export_rollouts,
    load_policy,
    record_rollouts,
    rollout_features,
)
