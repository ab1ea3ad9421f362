"""Asymmetric actor-critic policies: the actor reads ``policy``, the critic reads ``critic`` (the
default, as BeyondMimic's critic reads its privileged group alone: MeshMimic's ``critic`` group
holds every ``policy`` term without noise) or ``policy`` + ``critic`` (``TrainCfg.critic_obs``;
runs before 2026-12-19).

SB3's ``share_features_extractor=False`` only gives the actor and the critic two *copies* of the
same extractor over the whole observation dict, so the actor would still see the privileged terms.
Here each network gets a :class:`KeySelectExtractor` over its own keys (flattened and concatenated
in the given order), and the PPO policy's MLP extractor takes two input widths.

- :class:`AsymmetricActorCriticPolicy`: PPO (``MultiInputActorCriticPolicy``).
- :class:`AsymmetricSACPolicy`, :class:`AsymmetricTD3Policy`, :class:`AsymmetricTQCPolicy`
  (sb3-contrib): the off-policy actors read ``actor_keys``, the Q-networks (and their targets)
  ``critic_keys`` + action.
"""

from __future__ import annotations

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
import torch as th
from stable_baselines3.common.policies import MultiInputActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.sac.policies import MultiInputPolicy as SACMultiInputPolicy
from stable_baselines3.td3.policies import MultiInputPolicy as TD3MultiInputPolicy
from torch import nn

from meshmimic_envs.errors import NameNotFound

ACTOR_KEYS: tuple[str, ...] = ("policy",)
CRITIC_KEYS: tuple[str, ...] = ("policy", "critic")
"""The critic's keys of runs before 2026-12-19 (the classes' default, so that their saved models
load as they were)."""
CRITIC_OBS: dict[str, tuple[str, ...]] = {"critic": ("critic",), "policy+critic": CRITIC_KEYS}
"""The critic's keys of each ``TrainCfg.critic_obs``."""
ACTIVATIONS: dict[str, type[nn.Module]] = {"elu": nn.ELU, "relu": nn.ReLU, "tanh": nn.Tanh}


class KeySelectExtractor(BaseFeaturesExtractor):
    """``concat_k flatten(obs[k])`` over ``keys`` of a Dict observation; no parameters."""

    def __init__(self, observation_space: gym.spaces.Dict, keys: Sequence[str] = ACTOR_KEYS):
        keys = tuple(keys)
        for k in keys:
            if k not in observation_space.spaces:
                raise NameNotFound(
                    "observation key", k, observation_space.spaces, "the observation Dict"
                )
        dim = int(sum(np.prod(observation_space.spaces[k].shape) for k in keys))
        super().__init__(observation_space, features_dim=dim)
        self.keys = keys

    def forward(self, observations: dict[str, th.Tensor]) -> th.Tensor:
        return th.cat([th.flatten(observations[k], start_dim=1) for k in self.keys], dim=1)


def mlp(in_dim: int, widths: Sequence[int], activation: type[nn.Module]) -> nn.Sequential:
    """``Linear -> activation`` for each width."""
    layers: list[nn.Module] = []
    for w in widths:
        layers += [nn.Linear(in_dim, w), activation()]
        in_dim = w
    return nn.Sequential(*layers)


class AsymmetricMlpExtractor(nn.Module):
    """Two separate MLPs with their own input widths (SB3's ``MlpExtractor`` takes one width for
    both)."""

    def __init__(
        self,
        pi_dim: int,
        vf_dim: int,
        net_arch: dict[str, list[int]] | list[int],
        activation_fn: type[nn.Module],
        device: th.device | str = "cpu",
    ):
        super().__init__()
        pi = net_arch.get("pi", []) if isinstance(net_arch, dict) else net_arch
        vf = net_arch.get("vf", []) if isinstance(net_arch, dict) else net_arch
        self.policy_net = mlp(pi_dim, pi, activation_fn).to(device)
        self.value_net = mlp(vf_dim, vf, activation_fn).to(device)
        self.latent_dim_pi = pi[-1] if pi else pi_dim
        self.latent_dim_vf = vf[-1] if vf else vf_dim

    def forward(self, features: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        raise RuntimeError(
            "the asymmetric extractor has no shared features: use forward_actor/forward_critic"
        )

    def forward_actor(self, features: th.Tensor) -> th.Tensor:
        return self.policy_net(features)

    def forward_critic(self, features: th.Tensor) -> th.Tensor:
        return self.value_net(features)


def _with_keys(policy, data: dict) -> dict:
    """The constructor parameters SB3 saves with a policy: the actor's and critic's observation
    keys instead of the feature-extractor arguments they replace."""
    data.update(actor_keys=policy.actor_keys, critic_keys=policy.critic_keys)
    for k in ("share_features_extractor", "features_extractor_class", "features_extractor_kwargs"):
        data.pop(k, None)
    return data


class AsymmetricActorCriticPolicy(MultiInputActorCriticPolicy):
    """PPO policy whose actor reads ``actor_keys`` and whose critic reads ``critic_keys`` of a Dict
    observation.

    Built as SB3 builds its own (Gaussian head on the actor latent, linear value head, orthogonal
    init); only the two features extractors and the MLP extractor differ. Saved and loaded by SB3 as
    usual.
    """

    def __init__(
        self,
        observation_space: gym.spaces.Dict,
        action_space: gym.spaces.Space,
        lr_schedule,
        *args,
        actor_keys: Sequence[str] = ACTOR_KEYS,
        critic_keys: Sequence[str] = CRITIC_KEYS,
        **kwargs,
    ):
        self.actor_keys, self.critic_keys = tuple(actor_keys), tuple(critic_keys)
        kwargs["share_features_extractor"] = False
        kwargs["features_extractor_class"] = KeySelectExtractor
        kwargs["features_extractor_kwargs"] = {"keys": self.actor_keys}
        super().__init__(observation_space, action_space, lr_schedule, *args, **kwargs)

    def _build(self, lr_schedule) -> None:
        # SB3 made both extractors from one class and kwargs; the critic's reads its own keys
        self.vf_features_extractor = KeySelectExtractor(self.observation_space, self.critic_keys)
        super()._build(lr_schedule)

    def _build_mlp_extractor(self) -> None:
        self.mlp_extractor = AsymmetricMlpExtractor(
            self.pi_features_extractor.features_dim,
            self.vf_features_extractor.features_dim,
            self.net_arch,
            self.activation_fn,
            device=self.device,
        )

    def _get_constructor_parameters(self) -> dict:
        return _with_keys(self, super()._get_constructor_parameters())


class _AsymmetricOffPolicyMixin:
    """Actor over ``actor_keys``, Q-networks over ``critic_keys`` (SAC, TD3, TQC policies)."""

    def __init__(
        self,
        *args,
        actor_keys: Sequence[str] = ACTOR_KEYS,
        critic_keys: Sequence[str] = CRITIC_KEYS,
        **kwargs,
    ):
        self._set_keys(actor_keys, critic_keys, kwargs)
        super().__init__(*args, **kwargs)

    def _set_keys(
        self, actor_keys: Sequence[str], critic_keys: Sequence[str], kwargs: dict
    ) -> None:
        self.actor_keys, self.critic_keys = tuple(actor_keys), tuple(critic_keys)
        kwargs["share_features_extractor"] = False
        kwargs["features_extractor_class"] = KeySelectExtractor
        kwargs["features_extractor_kwargs"] = {"keys": self.actor_keys}

    def make_actor(self, features_extractor=None):
        return super().make_actor(KeySelectExtractor(self.observation_space, self.actor_keys))

    def make_critic(self, features_extractor=None):
        return super().make_critic(KeySelectExtractor(self.observation_space, self.critic_keys))

    def _get_constructor_parameters(self) -> dict:
        return _with_keys(self, super()._get_constructor_parameters())


class AsymmetricSACPolicy(_AsymmetricOffPolicyMixin, SACMultiInputPolicy):
    """SAC with an actor over ``actor_keys`` and twin Q-networks over ``critic_keys`` + action."""


class AsymmetricTD3Policy(_AsymmetricOffPolicyMixin, TD3MultiInputPolicy):
    """TD3 with an actor over ``actor_keys`` and twin Q-networks over ``critic_keys`` + action."""


try:  # sb3-contrib is optional (TQC, RecurrentPPO)
    from sb3_contrib.tqc.policies import MultiInputPolicy as TQCMultiInputPolicy
except ImportError:  # pragma: no cover
    AsymmetricTQCPolicy = None
else:

    class AsymmetricTQCPolicy(_AsymmetricOffPolicyMixin, TQCMultiInputPolicy):
        """TQC: an actor over ``actor_keys``, quantile critics over ``critic_keys`` + action."""
