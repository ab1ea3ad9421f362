"""Retargeting of human motion to the G1 on terrain: interaction mesh, SQP with hard constraints,
metrics.

Public API::

    from meshmimic_envs.retarget import retarget, retarget_detailed, RetargetCfg, retarget_metrics
"""

from meshmimic_envs.retarget.config import RetargetCfg
from meshmimic_envs.retarget.metrics import retarget_metrics
from meshmimic_envs.retarget.retarget import RetargetResult, retarget, retarget_detailed

__all__ = ["RetargetCfg", "RetargetResult", "retarget", "retarget_detailed", "retarget_metrics"]
