r"""The "vanilla" policy gradient: REINFORCE with a fitted state-value baseline.

Book: Chapter 4, section baselines-vpg (Algorithm 5); the GAE variant is Chapter 6's, and
Chapter 8's step-size sweep (section tr-step-size) runs this module.

Pseudocode (one iteration = one policy step)::

    initialise the policy parameters theta and the value parameters phi
    while fewer than total_steps environment steps have been taken:
        run pi_theta for m whole episodes (num_envs copies in parallel)
        for every step t:
            G^gamma_t = sum_{t' >= t} gamma^(t'-t) r_t'             (discounted reward-to-go;
                    + gamma^(k) V_phi(final obs) if a time limit cut the episode k steps on)
            A_t   = G^gamma_t - V_phi(s_t)                          (lam = None: Algorithm 5)
              or  A_t = sum_l (gamma lam)^l delta_{t+l},            (lam given: GAE)
                  delta_t = r_t + gamma V_phi(s_{t+1}) - V_phi(s_t),  target_t = A_t + V_phi(s_t)
        optionally normalise A over the batch
        theta <- Adam step on -(1/N) sum_t log pi_theta(a_t | s_t) A_t
        phi   <- value_epochs epochs of minibatch Adam on (1/N) sum_t (V_phi(s_t) - target_t)^2
                 (target_t = G^gamma_t, or the lambda-return A_t + V_phi(s_t) with GAE)

The advantages are computed with the value function fitted on *earlier* batches and refitted
only afterwards, so the baseline of a step never depends on that step's own action: with
lam = None, gamma = 1 and normalize_advantages=False (Algorithm 5 as Chapter 4 writes it) the
estimate is unbiased. The defaults depart from that on purpose, each for less variance: the
discount, the bootstrap at a time limit, and the standardisation of A over the batch, whose mean
and scale depend on the batch's own actions (a same-batch bias of order 1/m, Chapter 4). With ``lam`` set, V_phi(s_{t+1}) enters the advantage and
the estimate is biased unless V_phi is exact (Chapter 6). Both follow the package's rule for the
end of an episode: V(final observation) after a time-limit truncation (the state still had a
future, which the time limit cut off), 0 after a termination.

Sutton and Barto (2018, Sections 13.4-13.5) call the lam = None version REINFORCE with
baseline and do not count it as actor-critic: apart from that stand-in for the rewards a time
limit cut off, its value function never bootstraps.
"""

import dataclasses

import torch

from pgcourse import returns
from pgcourse.algos.onpolicy import advantages_and_targets, explained_variance
from pgcourse.algos.run import Run, RunConfig, adam
from pgcourse.baselines import ValueBaseline

DEFAULT_ENV = "CartPole-v1"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of vanilla policy gradient; with these defaults it solves CartPole-v1 (benchmarks/cartpole_solve.py vpg).

    The settings every algorithm has (``total_steps``, ``eval_every_steps``, ``eval_episodes``,
    ``stop_return``, ``progress``) are those of :class:`pgcourse.algos.run.RunConfig`.
    """

    gamma: float = 0.99
    """Discount of the reward-to-go and of the value function."""
    lam: float | None = 0.95
    """None: A_t = G^gamma_t - V(s_t) (Monte Carlo). A number in [0, 1]: GAE(gamma, lam) advantages."""
    normalize_advantages: bool = True
    """Standardise the advantages over the batch before the policy step."""
    episodes_per_batch: int = 4
    """m, whole episodes per iteration (small batches, many steps: fastest on CartPole)."""
    num_envs: int = 4
    """Parallel copies of the environment (``episodes_per_batch`` should be a multiple)."""
    lr: float = 0.01
    """Adam step size for theta (one step per iteration)."""
    value_lr: float = 0.01
    """Adam step size for phi."""
    value_epochs: int = 5
    """Passes over the batch when refitting V_phi."""
    value_minibatch: int = 64
    """Minibatch size of the value regression."""
    hidden: tuple = (32, 32)
    """Hidden layer widths of the policy and of the value network."""


def train(env_id, config=Config(), seed=0):
    """Train a policy with vanilla policy gradient; return ``(policy, history)``.

    ``history`` has one row per iteration: ``iteration``, ``step``, ``mean_return`` (episodes of
    the batch), ``policy_loss``, ``value_loss``, ``entropy``, ``explained_variance`` (of the
    targets by V_phi before the refit), ``episodes``, ``wall_time`` (seconds of training,
    evaluations excluded), and ``eval_return`` where an evaluation was made.
    """
    with Run("vpg", env_id, config, seed, num_envs=config.num_envs) as run:
        policy = run.make_policy(config.hidden)
        optimizer = adam((policy, config.lr))
        baseline = ValueBaseline(run.envs.single_observation_space.shape[0], config.hidden, lr=config.value_lr,
                                 epochs=config.value_epochs, minibatch_size=config.value_minibatch, seed=seed)
        while not run.done():
            # Collect whole episodes; estimate A_t with the baseline fitted on earlier batches.
            batch = run.collector.episodes(policy, config.episodes_per_batch, value_fn=baseline.net)
            adv, targets = advantages_and_targets(batch, config.gamma, config.lam)
            if config.normalize_advantages:
                adv = returns.normalize(adv)

            # Update the policy: one step on the surrogate.
            data = batch.to_torch()
            dist = policy(data.obs)
            policy_loss = -(dist.log_prob(data.actions) * torch.as_tensor(adv, dtype=torch.float32)).mean()
            optimizer.zero_grad()
            policy_loss.backward()
            optimizer.step()

            # Update the baseline: refit V_phi on this batch, for the next one.
            value_loss = baseline.fit(batch.obs, targets)
            run.log({"policy_loss": policy_loss.item(), "value_loss": value_loss,
                     "entropy": dist.entropy().mean().item(),
                     "explained_variance": explained_variance(batch.values, targets)}, policy, batch)
        return policy, run.table()
