"""Policies and value functions, written in the book's notation.

A stochastic policy is a module whose ``forward(obs)`` returns the distribution pi_theta(. | s) as a
``torch.distributions`` object, so ``pi(obs).sample()``, ``.log_prob(a)`` and ``.entropy()`` are
all there is to learn.  A deterministic policy returns the action itself.  The MLP policies also
have ``act(obs) -> (action, log_prob)``, the same sampling without the distribution object, which
rollouts use because it is several times faster per step; any policy without it works too.

==============================  =========================================================
class                           pi_theta(a | s)
==============================  =========================================================
``BernoulliLogistic``           a ~ Bernoulli(sigmoid(theta^T x(s)))
``LinearSoftmax``               pi(a|s) proportional to exp(theta^T x(s, a))
``LinearGaussian``              a ~ N(theta^T x(s), sigma^2 I), sigma fixed
``CategoricalMLP``              softmax of the logits of a multilayer perceptron
``GaussianMLP``                 N(mu_theta(s), diag(sigma^2)), log sigma learned, state-free
``DeterministicMLP``            a = offset + scale * tanh(mlp(s)), within the action box
==============================  =========================================================
"""

import math

import gymnasium as gym
import numpy as np
import torch
from torch import nn
from torch.distributions import Bernoulli, Categorical, Independent, Normal

# Argument validation in torch.distributions costs more than the small networks of this course
# in a rollout loop. The distributions built here get valid parameters by construction, so each
# of them switches it off for itself (validate_args=False), and nothing else is affected.
_NO_CHECKS = {"validate_args": False}


def mlp(sizes, activation=nn.Tanh, output_activation=None):
    """A multilayer perceptron with layer widths ``sizes`` (input first, output last)."""
    layers = []
    for i, (n_in, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        layers.append(nn.Linear(n_in, n_out))
        last = i == len(sizes) - 2
        if not last:
            layers.append(activation())
        elif output_activation is not None:
            layers.append(output_activation())
    return nn.Sequential(*layers)


def _as_tensor(obs):
    return obs if isinstance(obs, torch.Tensor) else torch.as_tensor(np.asarray(obs), dtype=torch.float32)


class BernoulliLogistic(nn.Module):
    """pi(a=1 | s) = sigmoid(theta^T x(s)) for a binary action; ``obs`` is x(s)."""

    def __init__(self, n_features):
        super().__init__()
        self.theta = nn.Parameter(torch.zeros(n_features))

    def forward(self, obs):
        return Bernoulli(logits=_as_tensor(obs) @ self.theta, **_NO_CHECKS)


class LinearSoftmax(nn.Module):
    """pi(a | s) = exp(theta^T x(s, a)) / sum_b exp(theta^T x(s, b)).

    ``features`` is x(s, .), a tensor of shape (..., n_actions, n_features).
    """

    def __init__(self, n_features, n_actions):
        super().__init__()
        self.n_actions = n_actions
        self.theta = nn.Parameter(torch.zeros(n_features))

    def forward(self, features):
        return Categorical(logits=_as_tensor(features) @ self.theta, **_NO_CHECKS)


class LinearGaussian(nn.Module):
    """a ~ N(theta^T x(s), sigma^2 I) with a fixed standard deviation ``std``; ``obs`` is x(s)."""

    def __init__(self, obs_dim, act_dim, std=1.0):
        super().__init__()
        self.mean = nn.Linear(obs_dim, act_dim, bias=False)
        nn.init.zeros_(self.mean.weight)
        self.std = std

    def forward(self, obs):
        mu = self.mean(_as_tensor(obs))
        return Independent(Normal(mu, self.std * torch.ones_like(mu), **_NO_CHECKS), 1, **_NO_CHECKS)


class CategoricalMLP(nn.Module):
    """pi_theta(. | s) = Categorical(softmax(mlp_theta(s))) for a discrete action space."""

    def __init__(self, obs_dim, n_actions, hidden=(64, 64), activation=nn.Tanh):
        super().__init__()
        self.logits = mlp([obs_dim, *hidden, n_actions], activation)
        # A small last layer starts the policy near uniform, the usual choice for exploration.
        last = self.logits[-1]
        nn.init.orthogonal_(last.weight, gain=0.01)
        nn.init.zeros_(last.bias)

    def forward(self, obs):
        return Categorical(logits=self.logits(_as_tensor(obs)), **_NO_CHECKS)

    def act(self, obs):
        """Sample a ~ pi(.|s) and return (a, log pi(a|s)), as ``forward(obs)`` would, but faster.

        Rollouts call this once per step, where building a ``Categorical`` costs more than the
        network.  Gumbel-max sampling: argmax_a (log pi(a|s) + g_a) with g_a ~ Gumbel(0, 1)
        i.i.d. is distributed as pi(.|s).
        """
        log_pi = torch.log_softmax(self.logits(_as_tensor(obs)), -1)
        gumbel = -torch.empty_like(log_pi).exponential_().log()
        action = (log_pi + gumbel).argmax(-1)
        return action, log_pi.gather(-1, action.unsqueeze(-1)).squeeze(-1)


class GaussianMLP(nn.Module):
    """pi_theta(. | s) = N(mu_theta(s), diag(sigma^2)) with a learned, state-independent log sigma.

    ``log_prob`` of the returned distribution sums over action dimensions (one number per sample).
    """

    def __init__(self, obs_dim, act_dim, hidden=(64, 64), log_std_init=0.0, activation=nn.Tanh):
        super().__init__()
        self.mean = mlp([obs_dim, *hidden, act_dim], activation)
        last = self.mean[-1]
        nn.init.orthogonal_(last.weight, gain=0.01)
        nn.init.zeros_(last.bias)
        self.log_std = nn.Parameter(torch.full((act_dim,), float(log_std_init)))

    def forward(self, obs):
        mu = self.mean(_as_tensor(obs))
        return Independent(Normal(mu, self.log_std.exp().expand_as(mu), **_NO_CHECKS), 1, **_NO_CHECKS)

    def act(self, obs):
        """Sample a ~ pi(.|s) and return (a, log pi(a|s)) without building a distribution object.

        log N(a; mu, diag(sigma^2)) = -sum_i [ z_i^2 / 2 + log sigma_i + log(2 pi) / 2 ],
        with z = (a - mu) / sigma.
        """
        mu = self.mean(_as_tensor(obs))
        z = torch.randn_like(mu)
        action = mu + self.log_std.exp() * z
        log_prob = -(0.5 * z.pow(2) + self.log_std + 0.5 * math.log(2 * math.pi)).sum(-1)
        return action, log_prob


class DeterministicMLP(nn.Module):
    """a = mu_theta(s) = action_offset + action_scale * tanh(mlp_theta(s)), for deterministic
    policy gradients.

    With ``action_scale = (high - low) / 2`` and ``action_offset = (high + low) / 2`` (scalars or
    one entry per action dimension) the actions span the box [low, high] exactly.
    """

    def __init__(self, obs_dim, act_dim, hidden=(64, 64), action_scale=1.0, activation=nn.ReLU,
                 action_offset=0.0):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, act_dim], activation, output_activation=nn.Tanh)
        # buffers, not parameters: they follow .double() and deepcopy but get no gradient
        self.register_buffer("action_scale", torch.as_tensor(action_scale, dtype=torch.float32))
        self.register_buffer("action_offset", torch.as_tensor(action_offset, dtype=torch.float32))

    def forward(self, obs):
        return self.action_offset + self.action_scale * self.net(_as_tensor(obs))


class ValueMLP(nn.Module):
    """V_phi(s): a multilayer perceptron with one output, returned with shape (...,)."""

    def __init__(self, obs_dim, hidden=(64, 64), activation=nn.Tanh):
        super().__init__()
        self.net = mlp([obs_dim, *hidden, 1], activation)

    def forward(self, obs):
        return self.net(_as_tensor(obs)).squeeze(-1)


def _with_parameters(dist, fn):
    """The same kind of distribution as ``dist`` with ``fn`` applied to each of its parameter
    tensors: categorical, Bernoulli, normal, and independent (diagonal) normal, the distributions
    the policies above return."""
    if isinstance(dist, Independent):
        return Independent(_with_parameters(dist.base_dist, fn), dist.reinterpreted_batch_ndims, **_NO_CHECKS)
    if isinstance(dist, Normal):
        return Normal(fn(dist.loc), fn(dist.scale), **_NO_CHECKS)
    if isinstance(dist, Categorical):
        return Categorical(logits=fn(dist.logits), **_NO_CHECKS)
    if isinstance(dist, Bernoulli):
        return Bernoulli(logits=fn(dist.logits), **_NO_CHECKS)
    raise TypeError(f"not a distribution of pgcourse.policies: {type(dist).__name__}")


def detached(dist):
    """A copy of the distribution ``dist`` whose parameters are constants: pi_theta_old, for a
    KL divergence or a ratio whose gradient must reach only the new policy (Chapter 8)."""
    return _with_parameters(dist, torch.Tensor.detach)


def select(dist, idx):
    """The distributions of the states ``idx`` of a batched ``dist`` (a minibatch of pi_old)."""
    return _with_parameters(dist, lambda param: param[idx])


def make_policy(observation_space, action_space, hidden=(64, 64), **kwargs):
    """A categorical MLP for a ``Discrete`` action space, a Gaussian MLP for a ``Box`` one."""
    if not isinstance(observation_space, gym.spaces.Box) or len(observation_space.shape) != 1:
        raise ValueError(f"observation_space must be a flat Box, got {observation_space}")
    obs_dim = observation_space.shape[0]
    if isinstance(action_space, gym.spaces.Discrete):
        return CategoricalMLP(obs_dim, int(action_space.n), hidden, **kwargs)
    if isinstance(action_space, gym.spaces.Box) and len(action_space.shape) == 1:
        return GaussianMLP(obs_dim, action_space.shape[0], hidden, **kwargs)
    raise ValueError(f"action_space must be Discrete or a flat Box, got {action_space}")


class QMLP(nn.Module):
    """Q_phi(s, a): a multilayer perceptron of the concatenated (s, a), returned with shape (...,).

    The critic of the deterministic policy gradient (Chapter 9): the actor follows dQ/da, so Q
    must be a smooth function of the action, hence ReLU layers on [s, a] rather than one output
    per discrete action.
    """

    def __init__(self, obs_dim, act_dim, hidden=(64, 64), activation=nn.ReLU):
        super().__init__()
        self.net = mlp([obs_dim + act_dim, *hidden, 1], activation)

    def forward(self, obs, action):
        return self.net(torch.cat([_as_tensor(obs), _as_tensor(action)], dim=-1)).squeeze(-1)


@torch.no_grad()
def polyak_update(target, source, xi):
    """Soft target update phi' <- (1 - xi) phi' + xi phi, parameter by parameter, in place.

    ``xi`` = 1 copies ``source`` into ``target``; a small xi (DDPG: 0.005) makes the target a
    slowly moving average, so the TD target does not chase the critic it trains.
    """
    for p_target, p in zip(target.parameters(), source.parameters()):
        p_target.lerp_(p, xi)
