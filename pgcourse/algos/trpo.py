r"""Trust region policy optimisation (TRPO) with GAE advantages and a fitted value baseline.

Schulman et al. (2015), Algorithm 1 and Appendix C.  Book: Chapter 8, sections tr-mm, tr-cg and
tr-runs.  Each iteration solves, approximately,

    maximise_theta  L(theta) = mean_t w_t(theta) A_hat_t,   w_t = pi_theta(a_t|s_t) / pi_old(a_t|s_t)
    subject to      mean_t KL(pi_old(.|s_t) || pi_theta(.|s_t)) <= delta

with L linearised and the KL replaced by its quadratic model around theta_old (Chapter 8).

Pseudocode (one iteration = one policy step)::

    initialise the policy parameters theta and the value parameters phi
    while fewer than total_steps environment steps have been taken:
        run pi_old = pi_theta for T steps in each of N environments -> (T, N) arrays
        A_hat_t = GAE(gamma, lam) with V_phi;  R_hat_t = A_hat_t + V_phi(s_t);  A_hat standardised
        g      = grad_theta L at theta_old                       (the policy gradient)
        x      ~ F^{-1} g      by cg_iters of conjugate gradient, F v by double backward
        s      = sqrt(2 delta / (x^T F x)) x                     (1/2 s^T F s = delta)
        for k = 0, 1, ..., max_backtracks - 1:                   (backtracking line search)
            theta = theta_old + 0.5^k s
            accept if L(theta) > L(theta_old) and mean KL(pi_old || pi_theta) <= delta
        (nothing accepted: theta = theta_old)
        phi <- value_epochs epochs of minibatch Adam on mean_t (V_phi(s_t) - R_hat_t)^2

As in :mod:`pgcourse.algos.vpg`, the advantages use V_phi fitted on earlier batches and the
value function is refitted only afterwards.

The line search accepts a step when the surrogate improves and the mean KL is at most delta,
the rule of the paper's Appendix C, and not on the ratio of the actual to the expected
improvement, (L(theta) - L(theta_old)) / g^T s > 0.1, of the authors' first code (``modular_rl``,
which checks no KL): the KL test is kept because the radius is what the step was scaled to and
the quadratic model can underestimate it, the ratio test dropped because it is a constant of its
own whose rejected steps still improve the surrogate.  Both improvements are logged
(``improvement``, ``expected_improvement``), so the ratio can be read off every iteration.
"""

import dataclasses

import torch

from pgcourse import returns
from pgcourse.algos.onpolicy import advantages_and_targets, explained_variance
from pgcourse.algos.run import Run, RunConfig
from pgcourse.baselines import ValueBaseline
from pgcourse.policies import detached
from pgcourse.trust_region import (backtracking_line_search, fisher_vector_product, flat_grad,
                                   flat_params, natural_step, set_flat_params)

DEFAULT_ENV = "CartPole-v1"


@dataclasses.dataclass
class Config(RunConfig):
    """Settings of TRPO; the defaults are for CartPole-v1.

    Tuned on seeds 100-109 (``benchmarks/vs_sb3.py``): the refit of V_phi dominates the time of an
    iteration, and 5 epochs of 128-step minibatches instead of 10 of 64 cut the median time to a
    475 evaluation from 2.2 s to 0.7 s, at no cost in environment steps.

    The settings every algorithm has (``total_steps``, ``eval_every_steps``, ``eval_episodes``,
    ``stop_return``, ``progress``) are those of :class:`pgcourse.algos.run.RunConfig`.
    """

    num_envs: int = 4
    """N, parallel copies of the environment."""
    n_steps: int = 128
    """T, steps per environment in each batch."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """lambda of GAE."""
    max_kl: float = 0.01
    """delta, the radius of the mean-KL trust region."""
    cg_iters: int = 10
    """Conjugate-gradient iterations for F^{-1} g."""
    damping: float = 0.1
    """F + damping I in the Fisher-vector products (keeps CG stable when F is nearly singular)."""
    max_backtracks: int = 10
    """Halvings the line search tries before it gives up."""
    value_lr: float = 1e-3
    """Adam step size for phi."""
    value_epochs: int = 5
    """Passes over the batch when refitting V_phi."""
    value_minibatch: int = 128
    """Minibatch size of the value regression."""
    hidden: tuple = (64, 64)
    """Hidden layer widths of the policy and of the value network."""


def trpo_step(policy, obs, actions, old_log_probs, advantages, max_kl, damping=0.1, cg_iters=10,
              max_backtracks=10):
    """One TRPO policy step on a batch (torch tensors, one row per step); updates ``policy``.

    Returns a dict: ``kl`` (mean KL after the step), ``improvement`` (of the surrogate),
    ``expected_improvement`` (g^T s of the accepted step), ``backtracks``, ``step_norm``.

    Book: Chapter 8, sections tr-mm (the constrained problem and its approximations) and tr-cg
    (the step and the line search).
    """
    params = list(policy.parameters())
    with torch.no_grad():
        old_dist = detached(policy(obs))

    def surrogate():
        return (torch.exp(policy(obs).log_prob(actions) - old_log_probs) * advantages).mean()

    surrogate_old = surrogate()
    g = flat_grad(surrogate_old, params)
    full_step, _ = natural_step(lambda v: fisher_vector_product(policy, obs, v, damping), g, max_kl,
                                cg_iters)
    theta_old = flat_params(policy)

    def evaluate(step):
        set_flat_params(policy, theta_old + step)
        with torch.no_grad():
            kl = torch.distributions.kl_divergence(old_dist, policy(obs)).mean()
            return (surrogate() - surrogate_old).item(), kl.item()

    step, backtracks = backtracking_line_search(evaluate, full_step, max_kl, max_backtracks=max_backtracks)
    improvement, kl = evaluate(step)  # leaves theta = theta_old + step
    return {"kl": kl, "improvement": improvement, "expected_improvement": (g @ step).item(),
            "backtracks": backtracks, "step_norm": step.norm().item()}


def train(env_id, config=Config(), seed=0):
    """Train a policy with TRPO; return ``(policy, history)``.

    ``history`` has one row per iteration: ``iteration``, ``step``, ``mean_return`` (episodes that
    finished in the iteration, NaN if none), ``kl``, ``improvement``, ``expected_improvement``,
    ``backtracks``, ``step_norm``, ``value_loss``, ``entropy``, ``explained_variance``,
    ``episodes``, ``wall_time`` (seconds of training, evaluations excluded), and ``eval_return``
    where an evaluation was made.
    """
    with Run("trpo", env_id, config, seed, num_envs=config.num_envs) as run:
        policy = run.make_policy(config.hidden)
        baseline = ValueBaseline(run.envs.single_observation_space.shape[0], config.hidden, lr=config.value_lr,
                                 epochs=config.value_epochs, minibatch_size=config.value_minibatch, seed=seed)
        while not run.done():
            # Collect T steps of each env; estimate A_hat_t with V_phi fitted on earlier batches.
            batch = run.collector.segment(policy, config.n_steps, value_fn=baseline.net)
            adv, targets = advantages_and_targets(batch, config.gamma, config.lam)
            adv_t = torch.as_tensor(returns.normalize(adv).reshape(-1), dtype=torch.float32)

            # Update: one trust-region step of the policy, then refit V_phi for the next batch.
            data = batch.flatten().to_torch()
            stats = trpo_step(policy, data.obs, data.actions, data.log_probs, adv_t,
                              config.max_kl, config.damping, config.cg_iters, config.max_backtracks)
            value_loss = baseline.fit(data.obs, targets.reshape(-1))

            with torch.no_grad():
                entropy = policy(data.obs).entropy().mean().item()
            run.log({**stats, "value_loss": value_loss, "entropy": entropy,
                     "explained_variance": explained_variance(batch.values, targets)}, policy, batch)
        return policy, run.table()
