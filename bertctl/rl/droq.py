"""DroQ's regularised critics for sb3-contrib's TQC: dropout and layer normalisation after each
hidden layer of every quantile critic (Hiraoka et al. 2022, "Dropout Q-Functions for Doubly
Efficient Reinforcement Learning"; Smith et al. 2022 trained a quadruped from scratch with it at
a high update-to-data ratio).

sb3-contrib's ``TQCPolicy`` takes no dropout or normalisation in ``policy_kwargs`` (its
``Critic`` builds plain MLPs), so ``DroQPolicy`` is a ``TQCPolicy`` whose critics are
``DroQCritic``: the same quantile networks, each hidden layer ``Linear -> Dropout -> LayerNorm
-> ReLU`` (SB3's ``create_mlp`` with post-linear modules). The actor is TQC's own. Dropout acts
while training (SB3 switches the policy to training mode for its gradient steps, and back for
acting); the target critics stay in evaluation mode, as SB3 keeps every target network. A model
saved with it loads with ``TQC.load`` wherever bertctl is importable (SB3 stores the class and
its ``policy_kwargs``).

This module imports torch: import it only where a model is built (``RlPreset.policy``).
"""

from __future__ import annotations

from functools import partial
from typing import Any

from sb3_contrib.tqc.policies import Critic, TQCPolicy
from stable_baselines3.common.preprocessing import get_action_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, create_mlp
from torch import nn

__all__ = ["DroQCritic", "DroQPolicy"]


class _Dropout(nn.Dropout):
    """``nn.Dropout`` built as ``create_mlp`` builds a post-linear module, from the layer's width
    (unused): ``partial(_Dropout, p=rate)``."""

    def __init__(self, features: int, p: float) -> None:
        del features
        super().__init__(p=p)


class DroQCritic(Critic):
    """TQC's quantile critics with DroQ's dropout and layer normalisation after each hidden layer.

    Args:
        dropout_rate: the dropout probability (DroQ: 0.01); 0 for none.
        layer_norm: layer normalisation after each hidden layer (before the activation).
        **kwargs: ``sb3_contrib.tqc.policies.Critic``'s arguments.
    """

    def __init__(self, *, dropout_rate: float = 0.01, layer_norm: bool = True, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        post: list[Any] = []  # create_mlp calls each with the layer's width
        if dropout_rate > 0:
            post.append(partial(_Dropout, p=dropout_rate))
        if layer_norm:
            post.append(nn.LayerNorm)
        inputs = kwargs["features_dim"] + get_action_dim(self.action_space)
        activation = kwargs.get("activation_fn", nn.ReLU)
        self.q_networks = []
        for i in range(self.n_critics):
            layers = create_mlp(inputs, self.n_quantiles, kwargs["net_arch"], activation, post_linear_modules=post)
            network = nn.Sequential(*layers)
            self.add_module(f"qf{i}", network)  # replaces TQC's plain network of the same name
            self.q_networks.append(network)


class DroQPolicy(TQCPolicy):
    """``TQCPolicy`` with ``DroQCritic`` critics (and target critics).

    Args:
        dropout_rate: the critics' dropout probability (DroQ: 0.01).
        layer_norm: layer normalisation in the critics.
        *args, **kwargs: ``TQCPolicy``'s arguments.
    """

    def __init__(self, *args: Any, dropout_rate: float = 0.01, layer_norm: bool = True, **kwargs: Any) -> None:
        self.dropout_rate = dropout_rate  # read by make_critic, which TQCPolicy's constructor calls
        self.layer_norm = layer_norm
        super().__init__(*args, **kwargs)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> DroQCritic:
        critic_kwargs = self._update_features_extractor(self.critic_kwargs, features_extractor)
        critic = DroQCritic(**critic_kwargs, dropout_rate=self.dropout_rate, layer_norm=self.layer_norm)
        return critic.to(self.device)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(dropout_rate=self.dropout_rate, layer_norm=self.layer_norm)
        return data
