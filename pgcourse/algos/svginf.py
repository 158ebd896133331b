r"""SVG(inf) (Heess et al. 2015, Algorithm 1): backpropagation through whole episodes of a model.

The policy is a = mu_theta(s) + sigma z, z ~ N(0, I).  The model is a differentiable version
of the environment (here the exact one, :func:`pgcourse.envs.pointmass.model_step`), s_{t+1} =
f(s_t, a_t) + zeta_t with reward r(s_t, a_t).  The noise of a real episode is inferred,
z_t = (a_t - mu_theta(s_t)) / sigma and zeta_t = s_{t+1} - f(s_t, a_t), frozen, and the episode
is replayed in the model from its real s_0 with the current policy, so that its return
sum_t r(s_t, a_t) (undiscounted, the objective of the point mass) is a differentiable function of
theta; no critic at all.

Pseudocode::

    repeat until total_steps environment steps:
        run pi(., z; theta) for episodes_per_iteration episodes; store them
        for each of them: infer z_t and zeta_t (constants)
        for updates_per_iteration times:
            s_0 <- the real first state;  for t = 0..T-1:
                a_t = mu_theta(s_t) + sigma z_t;  s_{t+1}, r_t = model(s_t, a_t, zeta_t)
            one Adam step on -mean over episodes of sum_t r_t

The episodes are replayed with the actions as drawn, before the environment clipped them (the
point mass's model clips them as the environment does).  Departure from Algorithm 1: each batch of
episodes is reused for ``updates_per_iteration`` gradient steps, with the noise inferred once
under the parameters that drew it (so that the first replay is the real episode exactly).
"""

import dataclasses
from collections.abc import Callable

import torch

from pgcourse.algos.offpolicy import GaussianBehaviour, OffPolicyRun
from pgcourse.algos.run import RunConfig
from pgcourse.algos.svg import infer_policy_noise, rollout_return

DEFAULT_ENV = "pgcourse/PointMass-v0"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of SVG(inf); the defaults are for ``pgcourse/PointMass-v0``."""

    total_steps: int = 20_000
    """Environment steps to train for."""
    lr: float = 1e-2
    """Adam step size of the policy mean."""
    noise_sigma: float = 0.1
    """The policy's sigma, as a fraction of half the action range."""
    episodes_per_iteration: int = 4
    """Real episodes per iteration, whose noise is inferred and replayed."""
    updates_per_iteration: int = 20
    """Gradient steps on the same frozen noise (the model re-simulates the episodes each time)."""
    hidden: tuple = (32, 32)
    """Hidden layer widths of the policy mean."""
    model: Callable | None = None
    """Replaces the environment's ``model_step`` (e.g. a wrong model, to measure the bias it causes)."""


def train(env_id, config=Config(), seed=0):
    """Train SVG(inf) through the environment's torch model; return ``(mean, history)``.

    The environment must expose ``model_step(state, action, noise) -> (next_state, reward)`` on
    its unwrapped instance (``pgcourse/PointMass-v0`` does), unless ``config.model`` replaces it.
    ``history`` has one row per iteration: ``step``, ``mean_return`` (of the real episodes),
    ``model_return`` (the mean replayed return at the last update), ``episodes``, ``wall_time`` and
    ``eval_return`` when an evaluation was due.
    """
    with OffPolicyRun("svginf", env_id, config, seed) as run:
        model_step = config.model or getattr(run.env.unwrapped, "model_step", None)
        if model_step is None:
            raise ValueError(f"{env_id} has no differentiable model_step; SVG(inf) needs one")
        mean = run.make_actor(config.hidden)
        sigma = config.noise_sigma * run.action_scale
        optimizer = torch.optim.Adam(mean.parameters(), lr=config.lr)
        behaviour = GaussianBehaviour(mean, sigma, run.generator)

        while not run.done():
            episodes = run.collect_episodes(config.episodes_per_iteration, behaviour)
            obs, actions, next_obs = (torch.stack([getattr(e, key) for e in episodes], 1)  # (T, E, ...)
                                      for key in ("obs", "drawn_actions", "next_obs"))
            z = infer_policy_noise(mean, obs, actions, sigma)
            with torch.no_grad():
                zeta = next_obs - model_step(obs, actions)[0]
            for _ in range(config.updates_per_iteration):
                model_return = rollout_return(mean, model_step, obs[0], z, zeta, sigma).mean()
                optimizer.zero_grad()
                (-model_return).backward()
                optimizer.step()
            run.log({"model_return": model_return.item()}, mean)
        return mean, run.table()
