"""Mutation testing of the assignments: do the tests catch the mistakes students make?

Each mutant is one small change to a solution cell of an instructor notebook (a swapped operator,
a shifted index, a dropped term or ``.detach()``, a changed constant, a wrong axis, no reset at an
episode end).  A mutant is *killed* when any autograded test cell (visible or hidden) fails on it,
exactly as the grader would see it: an exception, or output on stderr (nbgrader scores such a cell
0).  Survivors are either missing tests or programs equivalent to the solution; the equivalent ones
are marked as such in the table below, with the reason.

Fast by design: the notebook's cells run in-process in a forked child (the imports are done once,
in the parent), in notebook order, and a mutant stops at the first failing test cell, so only
survivors pay for the training cells.

    python benchmarks/mutation.py                      # every assignment, kill rate per assignment
    python benchmarks/mutation.py 03-reinforce -v      # one assignment, every mutant's verdict
    python benchmarks/mutation.py --solutions DIR      # another copy of solutions/ (e.g. an old one)
    python benchmarks/mutation.py 09-pathwise --skip test_learns
        # the tests on fixed inputs alone: which mistakes they catch without the training run
    python benchmarks/mutation.py 08-trust-regions --submissions DIR --only 0,5 --correct 2
        # no sweep: write mutants 0 and 5 and two unmutated copies as a class of students in DIR,
        # to grade with `pgcourse grade DIR --assignment 08-trust-regions` as the grader would
"""

import argparse
import ast
import contextlib
import io
import multiprocessing
import os
import re
import sys
import time
import traceback
from pathlib import Path

import nbformat

ROOT = Path(__file__).resolve().parents[1]

# (solution cell grade_id, text to replace, replacement, what the mistake is[, equivalent because])
MUTANTS = {
    "00-intro": [
        ("run_episode", "env.reset(seed=seed)", "env.reset()", "no seed at reset"),
        ("run_episode", "done = terminated or truncated", "done = terminated", "truncation ignored"),
        ("run_episode", "done = terminated or truncated", "done = truncated", "termination ignored"),
        ("run_episode", "rewards.append(reward)", "rewards.append(1.0)", "constant reward"),
        ("run_episode", "dtype=np.float64)", "dtype=int)", "integer rewards"),
        ("returns", "gamma ** np.arange(len(rewards))", "gamma ** np.arange(1, len(rewards) + 1)",
         "discount exponent shifted by one"),
        ("returns", "return float(np.sum(gamma ** np.arange(len(rewards)) * rewards))",
         "return float(np.sum(rewards))", "discount dropped"),
        ("returns", "future = rewards[t] + gamma * future", "future = rewards[t] + future",
         "reward-to-go without the discount"),
        ("returns", "for t in reversed(range(len(rewards))):", "for t in range(len(rewards)):",
         "reward-to-go summed forwards"),
        ("returns", "    rewards = np.asarray(rewards, dtype=np.float64)\n    returns = np.zeros_like(rewards)",
         "    returns = np.zeros_like(rewards)", "integer output for integer rewards"),
        ("returns", "returns[t] = future", "returns[t] = rewards[t]", "reward instead of reward-to-go"),
        ("gridworld_policy", "probs[gridworld.EAST] = probs[gridworld.WEST] = 0.5", "probs[gridworld.EAST] = 1.0",
         "deterministic in the aliased cells"),
        ("gridworld_policy", "probs[gridworld.EAST] = probs[gridworld.WEST] = 0.5",
         "probs[gridworld.EAST] = probs[gridworld.WEST] = 0.4", "probabilities do not sum to 1"),
        ("gridworld_policy", "    elif o == (1, 0, 0, 1):      # cell 0\n        probs[gridworld.EAST] = 1.0",
         "    elif o == (1, 0, 0, 1):      # cell 0\n        probs[gridworld.SOUTH] = 1.0", "into the pit from cell 0"),
    ],
    "01-dps": [
        ("cem_update", "thetas = mu + sigma * eps", "thetas = mu + eps", "samples ignore sigma"),
        ("cem_update", "thetas = mu + sigma * eps", "thetas = mu + sigma ** 2 * eps", "variance for std"),
        ("cem_update", "np.argsort(-values, kind=\"stable\")", "np.argsort(values, kind=\"stable\")",
         "elites are the worst samples"),
        ("cem_update", "[:n_elite]", "[:n_elite + 1]", "one elite too many"),
        ("cem_update", "round(elite_frac * n_samples)", "int(elite_frac * n_samples)", "elite count floored"),
        ("cem_update", "np.sqrt(elite.var(axis=0) + extra_noise)", "elite.std(axis=0) + extra_noise",
         "extra noise added to the std"),
        ("cem_update", "np.sqrt(elite.var(axis=0) + extra_noise)", "np.sqrt(elite.var(axis=0, ddof=1) + extra_noise)",
         "ddof=1 variance"),
        ("cem_update", "np.sqrt(elite.var(axis=0) + extra_noise)", "np.sqrt(elite.var(axis=0))", "extra noise dropped"),
        ("cem_update", "elite.mean(axis=0)", "thetas.mean(axis=0)", "mean of all samples"),
        ("es_gradient", "minus = dps.evaluate(f, theta - sigma * z)", "minus = dps.evaluate(f, theta)",
         "one-sided difference"),
        ("es_gradient", "/ (2 * sigma)", "/ sigma", "factor 2 dropped"),
        ("es_gradient", "((plus - minus)[:, None] * z).mean(axis=0)", "((plus - minus)[:, None] * z).sum(axis=0)",
         "sum instead of mean"),
        ("es_gradient", "(plus - minus)[:, None]", "(minus - plus)[:, None]", "sign"),
        ("fd_gradient", "g[j] = (f(theta + step) - f0) / eps", "g[j] = (f(theta + step) - f(theta)) / eps",
         "f(theta) evaluated d times"),
        ("fd_gradient", "step[j] = eps", "step[j] = 1.0", "unit step"),
        ("fd_gradient", "    theta = np.asarray(theta, dtype=np.float64)\n    f0", "    f0", "no float conversion",
         "the tests pass float arrays, for which np.asarray is a no-op"),
        ("train_cem", "for _ in range(10):", "for _ in range(1):", "one iteration only"),
        ("train_cem", "mu, sigma = np.zeros(5), np.ones(5)", "mu, sigma = np.zeros(5), np.full(5, 0.01)",
         "tiny initial sigma", "the student chooses sigma; the extra noise 0.1 widens it to 0.3 after one iteration"),
    ],
    "02-score-function": [
        ("sf_gradient", "- baseline).detach()", ").detach()", "baseline ignored"),
        ("sf_gradient", "(weights * log_probs).mean()", "(weights * log_probs).sum()", "sum instead of mean"),
        ("sf_gradient", "torch.autograd.grad((weights * log_probs).mean(), theta)",
         "torch.autograd.grad(-(weights * log_probs).mean(), theta)", "sign"),
        ("sf_gradient", "- baseline).detach()", "- baseline)", "f not detached",
         "the gradient is taken with autograd.grad with respect to a fresh copy of theta, which f never "
         "depends on; an implementation that lets gradient reach f is caught by the f-with-a-gradient test"),
        ("sf_gradient", "- baseline).detach()\n    (grad,) = torch.autograd.grad((weights * log_probs).mean(), theta)\n"
         "    return grad", "- baseline)\n    (weights * log_probs).mean().backward()\n    return theta.grad",
         "backward() instead of autograd.grad, f not detached"),
        ("sf_gradient", "- baseline).detach()", "+ baseline).detach()", "baseline added"),
        ("softmax_score", "logits = logits - logits.max(axis=1, keepdims=True)", "logits = logits",
         "no max subtraction (overflow)"),
        ("softmax_score", "pi = pi / pi.sum(axis=1, keepdims=True)", "pi = pi / pi.sum(axis=0, keepdims=True)",
         "normalised over the wrong axis"),
        ("softmax_score", "return taken_x - expected_x", "return expected_x - taken_x", "sign"),
        ("softmax_score", "(pi[:, :, None] * features).sum(axis=1)", "features.mean(axis=1)",
         "uniform instead of pi-weighted mean"),
        ("gaussian_score", "/ sigma**2)", "/ sigma)", "sigma instead of sigma^2"),
        ("gaussian_score", "(actions - mu)", "(mu - actions)", "sign"),
        ("optimal_baseline", "weights = (scores**2).sum(axis=1)", "weights = np.abs(scores).sum(axis=1)",
         "|g| instead of |g|^2"),
        ("optimal_baseline", "return float((weights * f_values).sum() / weights.sum())",
         "return float(f_values.mean())", "plain mean"),
        ("train_window", "baseline=float(f_values.mean())", "baseline=0.0", "no baseline"),
        ("train_window", "theta = theta + lr * g", "theta = theta - lr * g", "gradient descent"),
        ("train_window", "x = gaussian(theta).sample((n_samples,))", "x = gaussian(theta).sample((4,))",
         "too few samples per iteration"),
        ("train_window", "x = gaussian(theta).sample((n_samples,))", "x = gaussian(torch.zeros(2)).sample((n_samples,))",
         "samples from the initial distribution"),
    ],
    "03-reinforce": [
        ("reward_to_go", "gamma * np.where(ends[t], 0.0, following)", "gamma * following", "no reset at episode ends"),
        ("reward_to_go", "for t in reversed(range(len(r))):", "for t in range(len(r)):", "summed forwards"),
        ("reward_to_go", "following = r[t] + gamma * np.where", "following = r[t] + np.where", "discount dropped"),
        ("reward_to_go", "np.where(ends[t], 0.0, following)", "np.where(ends[t], following, 0.0)",
         "reset where the episode goes on"),
        ("total_return_weights", "np.cumsum(ends[:-1])", "np.cumsum(ends[1:])", "episode index shifted"),
        ("total_return_weights", "return totals[episode]", "return np.cumsum(rewards)", "running sum"),
        ("surrogate_loss", "-(log_probs * psi.detach()).mean()", "-(log_probs * psi).mean()", "psi not detached"),
        ("surrogate_loss", "-(log_probs * psi.detach()).mean()", "(log_probs * psi.detach()).mean()", "sign"),
        ("surrogate_loss", "-(log_probs * psi.detach()).mean()", "-(log_probs * psi.detach()).sum()", "sum instead of mean"),
        ("train_reinforce", "psi = reward_to_go(batch.rewards, 0.99, batch.episode_ends)",
         "psi = total_return_weights(batch.rewards, batch.episode_ends)", "whole-episode weights"),
        ("train_reinforce", "reward_to_go(batch.rewards, 0.99, batch.episode_ends)", "reward_to_go(batch.rewards, 0.99)",
         "episode ends ignored"),
        ("train_reinforce", "reward_to_go(batch.rewards, 0.99, batch.episode_ends)",
         "reward_to_go(batch.rewards, 0.5, batch.episode_ends)", "gamma = 0.5"),
        ("train_reinforce", "loss = surrogate_loss(", "loss = -surrogate_loss(", "sign"),
        ("train_reinforce", "        optimizer.step()\n", "", "no optimizer step"),
        ("train_reinforce", "log_probs = dist.log_prob(torch.as_tensor(batch.actions))",
         "log_probs = dist.log_prob(torch.as_tensor(batch.actions)).detach().requires_grad_()",
         "log-probabilities cut from the policy"),
    ],
    "04-baselines": [
        ("optimal_constant_baseline", "squared_norms = (s**2).sum(axis=1)", "squared_norms = np.abs(s).sum(axis=1)",
         "|s| instead of |s|^2"),
        ("optimal_constant_baseline", "squares = s**2  # (m, d)", "squares = np.abs(s)  # (m, d)", "per parameter: |s_k|"),
        ("optimal_constant_baseline", "b = (squares * R[:, None]).sum(axis=0) / squares.sum(axis=0)",
         "b = (squares * R[:, None]).sum(axis=0) / squares.sum()", "per parameter: wrong normaliser"),
        ("normalize_advantages", "advantages.std(correction=0)", "advantages.std()", "torch: ddof=1"),
        ("normalize_advantages", "np.std(advantages)", "np.std(advantages, ddof=1)", "numpy: ddof=1"),
        ("normalize_advantages", "(advantages - advantages.mean()) / (std + eps)", "advantages / (std + eps)",
         "mean not subtracted"),
        ("normalize_advantages", "(advantages - advantages.mean()) / (std + eps)",
         "(advantages - advantages.mean()) / std", "eps dropped",
         "eps = 1e-8 changes nothing measurable for a non-constant batch"),
        ("fit_value_baseline", "for _ in range(epochs):", "for _ in range(1):", "one epoch"),
        ("fit_value_baseline", "loss = (value(obs[idx]) - targets[idx]).pow(2).mean()",
         "loss = (value(obs[idx]) - targets[idx].mean()).pow(2).mean()", "regresses on the minibatch mean"),
        ("fit_value_baseline", "            optimizer.step()\n", "", "no optimizer step"),
        ("per_episode_gradients", "np.flatnonzero(ends[:-1]) + 1", "np.flatnonzero(ends[:-1])", "episode starts shifted"),
        ("per_episode_gradients", "(log_probs * psi[a:b]).sum()", "(log_probs * psi[a:b]).mean()", "mean over steps"),
        ("per_episode_gradients", "(log_probs * psi[a:b]).sum()", "log_probs.sum()", "psi dropped"),
        ("measure_variance", "\"constant\": G - G_fit.mean()", "\"constant\": G - G.mean()",
         "constant baseline fitted on the measured batch"),
        ("measure_variance", "value = fit_value_baseline(fit_batch.obs, G_fit)", "value = fit_value_baseline(batch.obs, G)",
         "value baseline fitted on the measured batch"),
        ("measure_variance", "G = pgcourse.returns.reward_to_go(batch.rewards, 1.0, batch.episode_ends)",
         "G = pgcourse.returns.reward_to_go(batch.rewards, 0.99, batch.episode_ends)", "gamma = 0.99"),
        ("measure_variance", "psis = {\"none\": G, \"constant\": G - G_fit.mean(), \"value\": G - v}",
         "psis = {\"none\": G, \"constant\": G - v, \"value\": G - G_fit.mean()}", "keys swapped"),
        ("measure_variance", "g.var(axis=0, ddof=1)", "g.var(axis=0, ddof=0)", "ddof=0"),
        ("measure_variance", "float(g.var(axis=0, ddof=1).sum())", "float(g.var(axis=0, ddof=1).max())",
         "largest variance instead of the trace"),
    ],
    "05-actor-critic": [
        ("td_targets", "torch.where(terminated, torch.zeros_like(next_obs_values), next_obs_values)", "next_obs_values",
         "torch: termination ignored"),
        ("td_targets", "np.where(np.asarray(terminated, dtype=bool), 0.0, next_obs_values)", "next_obs_values",
         "numpy: termination ignored"),
        ("td_targets", "return rewards + gamma * np.where", "return rewards + np.where", "numpy: no discount"),
        ("n_step_returns", "stop = alive & (ends[k:] | (k == n - 1))", "stop = alive & (k == n - 1)",
         "episode ends ignored"),
        ("n_step_returns", "(k == n - 1)", "(k == n)", "one step too far"),
        ("n_step_returns", "        stop[-1] |= alive[-1]                 # t + k is the last row: the data ends there\n",
         "", "no bootstrap where the data ends"),
        ("n_step_returns", "gamma ** (k + 1) * v[k:]", "gamma ** k * v[k:]", "bootstrap discount one short"),
        ("n_step_returns", "G[: T - k] += np.where(alive, gamma**k * r[k:], 0.0)", "G[: T - k] += np.where(alive, r[k:], 0.0)",
         "rewards not discounted"),
        ("a2c_loss", "advantages.detach()", "advantages", "advantages not detached"),
        ("a2c_loss", "value_targets.detach()", "value_targets", "targets not detached"),
        ("a2c_loss", "- entropy_coef * entropy.mean()", "+ entropy_coef * entropy.mean()", "entropy sign"),
        ("a2c_loss", "value_coef * value_term", "value_term", "value coefficient dropped"),
        ("a2c_loss", "policy_term = -(log_probs", "policy_term = (log_probs", "policy sign"),
        ("a2c_update", "gamma, T, batch.episode_ends)", "gamma, 1, batch.episode_ends)", "one-step targets"),
        ("a2c_update", "gamma, T, batch.episode_ends)", "gamma, T)", "episode ends ignored"),
        ("a2c_update", "    torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)\n", "", "actor not clipped"),
        ("a2c_update", "    torch.nn.utils.clip_grad_norm_(critic.parameters(), 0.5)\n", "", "critic not clipped"),
        ("a2c_update", "advantages = targets - batch.values", "advantages = targets", "no baseline in the advantage"),
        ("a2c_update", "value_coef=0.5, entropy_coef=0.0", "value_coef=5.0, entropy_coef=0.0", "value_coef = 5"),
        ("a2c_update", "    optimizer.zero_grad()\n", "", "gradients never zeroed"),
        ("a2c_update", "    loss = a2c_loss(log_probs, torch.as_tensor(advantages, dtype=torch.float32), values,",
         "    leak = values - values.detach()  # the critic's graph leaks into the policy term\n"
         "    loss = a2c_loss(log_probs * (1 + leak), torch.as_tensor(advantages, dtype=torch.float32), values,",
         "critic gradient leaking into the policy term"),
        ("a2c_update", "targets = n_step_returns(batch.rewards, batch.next_values, gamma,",
         "targets = n_step_returns(batch.rewards, batch.next_values, 0.9,", "gamma = 0.9"),
    ],
    "06-gae": [
        ("gae", "(1.0 - ends[t])", "1.0", "no reset at episode ends"),
        ("gae", "gamma * lam * (1.0 - ends[t])", "lam * (1.0 - ends[t])", "gamma dropped from the decay"),
        ("gae", "delta = r + gamma * v_next - v", "delta = r + gamma * v_next", "V(s_t) not subtracted"),
        ("gae", "for t in reversed(range(len(r))):", "for t in range(len(r)):", "summed forwards"),
        ("gae", "delta = r + gamma * v_next - v", "delta = r + gamma * np.r_[v[1:], v[-1:]] - v",
         "values[t+1] instead of next_values"),
        ("special_cases", "return rewards + gamma * next_values - values", "return rewards + next_values - values",
         "residual without discount"),
        ("special_cases", "last = ends[t] if t < len(r) - 1 else np.ones_like(ends[t])", "last = ends[t]",
         "no bootstrap where the data ends"),
        ("special_cases", "A = G - v", "A = G", "V(s_t) not subtracted"),
        ("special_cases", "np.where(last > 0, v_next[t], running)", "np.where(last > 0, 0.0, running)",
         "no bootstrap at all"),
        ("lambda_average", "+ [lam ** (T - 1)]", "+ [(1 - lam) * lam ** (T - 1)]", "tail weight not piled up"),
        ("lambda_average", "gamma**m * v_next[t + m - 1]", "gamma**(m - 1) * v_next[t + m - 1]",
         "bootstrap discount one short"),
        ("lambda_average", "(1 - lam) * lam ** (n - 1) for n in range(1, T)", "(1 - lam) * lam ** n for n in range(1, T)",
         "weight exponent shifted"),
    ],
    "07-reward-shaping": [
        ("wrapper", "next_potential = 0.0 if terminated else float(self.potential(observation))",
         "next_potential = float(self.potential(observation))", "Phi of a terminal state kept"),
        ("wrapper", "next_potential = 0.0 if terminated else", "next_potential = 0.0 if terminated or truncated else",
         "Phi zeroed after a truncation"),
        ("wrapper", "        self.last_potential = next_potential\n", "", "Phi(s) never updated"),
        ("wrapper", "self.gamma * next_potential - self.last_potential", "next_potential - self.last_potential",
         "gamma dropped"),
        ("wrapper", "        self.last_potential = float(self.potential(observation))\n        return observation, info",
         "        return observation, info", "Phi(s_0) not set in reset"),
        ("shaped_rewards", "gamma * potential[None, None, :] - potential[:, None, None]",
         "gamma * potential[:, None, None] - potential[None, None, :]", "s and s' swapped"),
        ("shaped_rewards",
         "potential = np.where(np.asarray(terminal, dtype=bool), 0.0, np.asarray(potential, dtype=np.float64))",
         "potential = np.asarray(potential, dtype=np.float64)", "Phi of terminal states kept"),
        ("evaluate_policy", "- gamma * P_pi[np.ix_(live, live)]", "- P_pi[np.ix_(live, live)]", "gamma dropped"),
        ("evaluate_policy", "R + gamma * V[None, None, :]", "R + V[None, None, :]", "Q without gamma"),
        ("evaluate_policy", "np.einsum(\"sa,sat,sat->s\", policy, P, R)", "np.einsum(\"sa,sat->s\", policy, R)",
         "expected reward ignores P"),
        ("shaping_report", "\"A_shaped\": Q_s - V_s[:, None]", "\"A_shaped\": Q_s - V[:, None]", "A_shaped uses V"),
        ("shaping_report", "V_s, Q_s = evaluate_policy(P, shaped_rewards(R, potential, gamma, terminal), terminal, policy, gamma)",
         "V_s, Q_s = evaluate_policy(P, shaped_rewards(R, potential, 1.0, terminal), terminal, policy, gamma)",
         "shaped with gamma = 1"),
        ("make_potential", "return np.arange(m + n + 1) / (m + n)", "return np.arange(m + n + 1) - m",
         "Phi(s) = s (too large before the goal)"),
        ("make_potential", "return np.arange(m + n + 1) / (m + n)", "return -np.arange(m + n + 1) / (m + n)",
         "decreasing potential"),
        ("make_potential", "return np.arange(m + n + 1) / (m + n)", "return np.arange(m + n + 1) / 18",
         "tuned to the default chain only"),
    ],
    "08-trust-regions": [
        ("conjugate_gradient", "alpha = rr / (p @ Ap)", "alpha = rr / (p @ p)", "step size without A"),
        ("conjugate_gradient", "p = r + (rr_new / rr) * p", "p = r", "steepest descent (no conjugation)"),
        ("conjugate_gradient", "r = r - alpha * Ap", "r = r + alpha * Ap", "residual sign"),
        ("conjugate_gradient", "        if rr < tol:\n            break\n", "", "tolerance ignored"),
        ("conjugate_gradient", "x = x + alpha * p", "x = x + alpha * r", "step along the residual"),
        ("fisher_vector_product", "Categorical(logits=dist.logits.detach())", "Categorical(logits=dist.logits)",
         "categorical old distribution not detached"),
        ("fisher_vector_product", "base.scale.detach()", "base.scale", "Gaussian old scale not detached"),
        ("fisher_vector_product", "grads = torch.autograd.grad(kl, params, create_graph=True)",
         "grads = torch.autograd.grad(kl, params, retain_graph=True)", "no create_graph"),
        ("fisher_vector_product", " + damping * v", "", "damping ignored"),
        ("fisher_vector_product", "kl_divergence(old, dist).mean()", "kl_divergence(old, dist).sum()",
         "KL summed over states"),
        ("fisher_vector_product", "kl_divergence(old, dist)", "kl_divergence(dist, old)", "KL the other way round",
         "the Hessian of KL(pi_theta || pi_old) at theta_old is the same Fisher matrix"),
        ("clipped_surrogate_loss", "-torch.min(", "-torch.max(", "clip with max"),
        ("clipped_surrogate_loss", "torch.exp(log_probs - old_log_probs.detach())", "torch.exp(log_probs)",
         "ratio without the old log-probabilities"),
        ("clipped_surrogate_loss", "old_log_probs.detach())", "old_log_probs)", "old log-probabilities not detached"),
        ("clipped_surrogate_loss", "* adv).mean()", "* adv).sum()", "sum instead of mean"),
        ("clipped_surrogate_loss", "torch.clamp(w, 1 - clip, 1 + clip) * adv", "torch.clamp(w, 1 - clip, 1 + clip)",
         "clipped term without the advantage"),
        ("update_beta", "if kl > 1.5 * kl_target:\n        return beta * 2.0\n    if kl < kl_target / 1.5:",
         "if kl < kl_target / 1.5:\n        return beta * 2.0\n    if kl > 1.5 * kl_target:", "beta thresholds swapped"),
        ("update_beta", "return beta * 2.0", "return beta * 1.5", "beta changed by x1.5 instead of x2"),
        ("update_beta", "kl > 1.5 * kl_target", "kl > kl_target", "no tolerance band"),
        ("ppo_update", "            adv = (adv - adv.mean()) / (adv.std() + 1e-8)\n", "", "no advantage standardisation"),
        ("ppo_update", "(adv - adv.mean()) / (adv.std() + 1e-8)", "adv / (adv.std() + 1e-8)", "mean not subtracted"),
        ("ppo_update", "        for idx in torch.randperm(len(obs)).chunk(minibatches):\n            adv = advantages[idx]\n"
         "            adv = (adv - adv.mean()) / (adv.std() + 1e-8)\n",
         "        whole = (advantages - advantages.mean()) / (advantages.std() + 1e-8)\n"
         "        for idx in torch.randperm(len(obs)).chunk(minibatches):\n            adv = whole[idx]\n",
         "standardised over the whole batch"),
        ("ppo_update", "> clip).float().mean()", "<= clip).float().mean()", "clip fraction inside the range"),
        ("ppo_update", " + 0.5 * value_loss", "", "no value loss"),
        ("ppo_update", " + 0.5 * value_loss", " + value_loss", "value loss not weighted by 0.5"),
        ("ppo_update", "for _ in range(epochs):", "for _ in range(1):", "one epoch"),
        ("ppo_update", "torch.randperm(len(obs)).chunk(minibatches)", "torch.randperm(len(obs)).chunk(2)",
         "two minibatches whatever asked"),
        ("ppo_update", "torch.randperm(len(obs)).chunk(minibatches)", "torch.arange(len(obs)).chunk(minibatches)",
         "no shuffle"),
        ("ppo_update", "clipped_surrogate_loss(log_probs, old_log_probs[idx], adv, clip)",
         "clipped_surrogate_loss(log_probs, torch.zeros_like(log_probs), adv, clip)",
         "update's ratio without the old log-probabilities"),
        ("ppo_update", "clipped_surrogate_loss(log_probs, old_log_probs[idx], adv, clip)",
         "clipped_surrogate_loss(log_probs, log_probs.detach(), adv, clip)", "old log-probabilities recomputed"),
        ("ppo_update", "clipped_surrogate_loss(log_probs, old_log_probs[idx], adv, clip)",
         "clipped_surrogate_loss(log_probs, old_log_probs[idx], adv, 0.2)", "clip radius fixed at 0.2"),
        ("ppo_update", "            torch.nn.utils.clip_grad_norm_(critic.parameters(), 0.5)\n", "",
         "critic's gradient not clipped"),
        ("ppo_update", "            torch.nn.utils.clip_grad_norm_(policy.parameters(), 0.5)\n", "",
         "policy's gradient not clipped"),
        ("ppo_update", "            optimizer.zero_grad()\n", "", "gradients never zeroed"),
        ("ppo_update", "    for _ in range(epochs):\n        fractions = []", "    fractions = []\n    for _ in range(epochs):",
         "clip fraction over all epochs"),
        ("ppo_update", "w = torch.exp(log_probs - old_log_probs[idx])", "w = torch.exp(log_probs)",
         "clip fraction of exp(log pi)"),
    ],
    "09-pathwise": [
        ("reparameterized_gradient", "log_std.exp() * z", "log_std * z", "log sigma used as sigma"),
        ("reparameterized_gradient", "f(obs, actions).mean()", "f(obs, actions).sum()", "sum instead of mean"),
        ("reparameterized_gradient", "mean_net(obs) + log_std.exp() * z", "mean_net(obs).detach() + log_std.exp() * z",
         "mean detached"),
        ("reparameterized_gradient", "params = [*mean_net.parameters(), log_std]", "params = [log_std, *mean_net.parameters()]",
         "log_std first"),
        ("critic_targets", "gamma * (1.0 - terminated) * next_q", "gamma * (1.0 - terminated) * (1.0 - truncated) * next_q",
         "a truncation stops the bootstrap"),
        ("critic_targets", "gamma * (1.0 - terminated) * next_q", "gamma * next_q", "termination ignored"),
        ("critic_targets", "target_critic(next_obs, target_actor(next_obs))", "target_critic(next_obs, next_obs[:, :1])",
         "next action not from the target actor"),
        ("critic_targets", "rewards + gamma *", "gamma *", "reward dropped"),
        ("actor_update", "        optimizer.zero_grad()\n", "", "no zero_grad"),
        ("actor_update", "loss = -critic(obs, actor(obs)).mean()", "loss = critic(obs, actor(obs)).mean()", "sign"),
        ("actor_update", "    finally:\n        critic.requires_grad_(True)\n", "    finally:\n        pass\n",
         "critic left frozen"),
        ("actor_update", "        optimizer.step()\n", "", "no step"),
        ("actor_update", "p_target.mul_(1 - xi).add_(xi * p)", "p_target.mul_(xi).add_((1 - xi) * p)", "Polyak xi swapped"),
        ("actor_update", "p_target.mul_(1 - xi).add_(xi * p)", "p_target.copy_(p)", "hard target update"),
        ("actor_update", "    with torch.no_grad():\n        for p_target",
         "    with torch.enable_grad():\n        for p_target", "Polyak update recording gradients"),
        ("actor_update", "    with torch.no_grad():\n        for p_target, p in zip(target.parameters(), source.parameters()):\n"
         "            p_target.mul_(1 - xi).add_(xi * p)",
         "    pgcourse.policies.polyak_update(target, source, xi)", "Polyak update delegated to the reference"),
        ("rollout_return", "total = total + reward", "total = reward", "last reward only"),
        ("rollout_return", "sigma * z[t]", "sigma * z[0]", "first noise every step"),
        ("rollout_return", "model_step(state, action, zeta[t])", "model_step(state, action, 0 * zeta[t])", "dynamics noise dropped"),
        ("rollout_return", "        total = total + reward\n", "        total = total + reward\n        state = state.detach()\n",
         "no gradient through the state"),
    ],
    "10-td3-sac": [
        ("td3_targets", "torch.min(target_critic_1(next_obs, next_actions), target_critic_2(next_obs, next_actions))",
         "(target_critic_1(next_obs, next_actions) + target_critic_2(next_obs, next_actions)) / 2",
         "mean of the two critics"),
        ("td3_targets", "target_critic_2(next_obs, next_actions))", "target_critic_1(next_obs, next_actions))",
         "one critic twice"),
        ("td3_targets", "next_actions = (target_actor(next_obs) + noise)", "next_actions = (actor(next_obs) + noise)",
         "online actor"),
        ("td3_targets", "noise = (noise_scale * z).clamp(-noise_clip, noise_clip)", "noise = noise_scale * z",
         "noise not clipped"),
        ("td3_targets", "(target_actor(next_obs) + noise).clamp(-action_high, action_high)",
         "target_actor(next_obs) + noise", "action not clipped to the bounds"),
        ("td3_targets", "noise = (noise_scale * z).clamp(-noise_clip, noise_clip)", "noise = 0 * z", "no smoothing"),
        ("td3_targets", "gamma * (1.0 - terminated) * next_q", "gamma * next_q", "termination ignored"),
        ("td3_targets", "    with torch.no_grad():\n        noise", "    with torch.enable_grad():\n        noise",
         "targets carry a gradient"),
        ("squashed_log_prob", "(gaussian - np.log(action_scale) - log1m_tanh2)", "(gaussian - np.log(action_scale))",
         "no tanh correction"),
        ("squashed_log_prob", "(gaussian - np.log(action_scale) - log1m_tanh2)", "(gaussian - log1m_tanh2)",
         "no log c"),
        ("squashed_log_prob", "(gaussian - np.log(action_scale) - log1m_tanh2)", "(gaussian - np.log(action_scale) + log1m_tanh2)",
         "Jacobian with the wrong sign"),
        ("squashed_log_prob", "log1m_tanh2 = 2.0 * (np.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))",
         "log1m_tanh2 = torch.log(1 - torch.tanh(u) ** 2)", "naive log(1 - tanh^2)"),
        ("squashed_log_prob", "- log1m_tanh2).sum(-1)", "- log1m_tanh2).mean(-1)", "mean over the action's components"),
        ("squashed_log_prob", "Normal(mean, log_std.exp())", "Normal(mean, log_std)", "log sigma used as sigma"),
    ],
}


# Correct implementations written differently from the solution: every one must pass all tests.
ALTERNATIVES = {
    "01-dps": [
        ("cem_update", "eps = rng.standard_normal((n_samples, mu.size))\n    thetas = mu + sigma * eps",
         "thetas = rng.normal(mu, sigma, size=(mu.size, n_samples)[::-1])", "rng.normal(mu, sigma)"),
        ("cem_update", "eps = rng.standard_normal((n_samples, mu.size))\n    thetas = mu + sigma * eps",
         "thetas = mu + sigma * rng.standard_normal((mu.size, n_samples)).T", "noise drawn column by column"),
        ("es_gradient", "z = rng.standard_normal((n_pairs, theta.size))",
         "z = np.array([rng.normal(0.0, 1.0, size=theta.size) for _ in range(n_pairs)])[::-1]",
         "z drawn in a loop, pairs in another order"),
    ],
    "02-score-function": [
        ("sf_gradient", "    (grad,) = torch.autograd.grad((weights * log_probs).mean(), theta)\n    return grad",
         "    (weights * log_probs).mean().backward()\n    return theta.grad", "backward() on a copy of theta"),
    ],
    "03-reinforce": [
        ("surrogate_loss", "-(log_probs * psi.detach()).mean()",
         "-torch.dot(log_probs.reshape(-1), psi.detach().reshape(-1).to(log_probs.dtype)) / log_probs.numel()",
         "a dot product"),
    ],
    "08-trust-regions": [
        ("ppo_update", "adv.std() + 1e-8", "adv.std(correction=0) + 1e-8", "population std"),
        ("ppo_update", "torch.randperm(len(obs)).chunk(minibatches)",
         "torch.randperm(len(obs)).split(-(-len(obs) // minibatches))", "split into ceil(n / minibatches)"),
        ("ppo_update", "            with torch.no_grad():\n                w = torch.exp(log_probs - old_log_probs[idx])\n"
         "                fractions.append(((w - 1).abs() > clip).float().mean().item())",
         "            fractions.append((torch.exp(log_probs.detach() - old_log_probs[idx]) - 1).abs().gt(clip).double().mean())",
         "clip fraction as a tensor mean, then float"),
    ],
    "09-pathwise": [
        ("actor_update", "    critic.requires_grad_(False)\n    try:", "    try:", "critic not frozen"),
    ],
    "10-td3-sac": [
        ("squashed_log_prob", "log1m_tanh2 = 2.0 * (np.log(2.0) - u - torch.nn.functional.softplus(-2.0 * u))",
         "log1m_tanh2 = -2.0 * (u.abs() - np.log(2.0) + torch.nn.functional.softplus(-2.0 * u.abs()))",
         "log(1 - tanh^2) through |u|"),
        ("td3_targets", "torch.min(target_critic_1(next_obs, next_actions), target_critic_2(next_obs, next_actions))",
         "torch.stack([target_critic_1(next_obs, next_actions), target_critic_2(next_obs, next_actions)]).min(0).values",
         "minimum of a stack"),
    ],
}


def notebook_path(solutions, name):
    (path,) = sorted((Path(solutions) / name).glob("*.ipynb"))
    return path


def code_cells(path):
    """[(grade_id, source, is_test)] of the code cells of a notebook, in order."""
    nb = nbformat.read(path, as_version=4)
    cells = []
    for cell in nb.cells:
        if cell.cell_type != "code":
            continue
        meta = cell.metadata.get("nbgrader", {})
        cells.append((meta.get("grade_id", ""), cell.source, bool(meta.get("grade"))))
    return cells


def mutate(cells, mutant):
    """The cells with one mutant applied; fails if the text to replace is not there exactly once."""
    grade_id, old, new = mutant[:3]
    out = []
    for gid, source, is_test in cells:
        if gid == grade_id:
            if source.count(old) != 1:
                raise ValueError(f"mutant {mutant[3]!r}: {old!r} occurs {source.count(old)} times in {grade_id}")
            source = source.replace(old, new)
        out.append((gid, source, is_test))
    return out


def _parse(source):
    try:
        return ast.parse(source)
    except SyntaxError:  # a mutant may not parse; it defines and uses nothing
        return ast.Module(body=[], type_ignores=[])


def _helpers_defined(source):
    """The functions and classes a cell defines at its top level."""
    return {node.name for node in _parse(source).body
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef))}


def _names_used(source):
    return {node.id for node in ast.walk(_parse(source)) if isinstance(node, ast.Name)}


def after(cells, grade_id):
    """The cells without the test cells before the cell ``grade_id`` that no later cell needs.

    A test cell runs only the code defined above it, so a change to a later cell cannot change
    its verdict: leaving those tests out saves their time and changes no result.  A test cell
    that defines a helper a later cell uses (a recording objective, say) is kept.
    """
    position = [gid for gid, _, _ in cells].index(grade_id)
    used = set().union(*(_names_used(source) for _, source, _ in cells[position + 1:]))
    return [c for k, c in enumerate(cells)
            if k > position or not c[2] or _helpers_defined(c[1]) & used]


def run_cells(cells, workdir):
    """Run the cells in one namespace; return (verdict, cell, first line) at the first failure."""
    os.chdir(workdir)
    namespace = {"__name__": "__main__"}
    for gid, source, is_test in cells:
        err = io.StringIO()
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                exec(compile(source, f"<cell {gid}>", "exec"), namespace)
        except SyntaxError as exc:
            return "broken", gid, f"SyntaxError: {exc}"[:160]
        except Exception as exc:  # noqa: BLE001 - any error of a test cell is a failure
            if not is_test:
                continue  # nbgrader goes on after an error outside the test cells
            line = traceback.format_exception_only(type(exc), exc)[-1].strip().splitlines()[0]
            return "killed", gid, line[:160]
        if is_test and err.getvalue().strip():
            return "killed", gid, "wrote to stderr: " + err.getvalue().strip().splitlines()[-1][:120]
    return "survived", "", ""


def write_submissions(name, solutions, folder, indices, n_correct=1):
    """Each chosen mutant of ``name`` as a student's notebook in ``folder/<student>/<name>/``.

    The student is named after the mistake (``m07-no-value-loss``); ``n_correct`` students hand in
    the instructor notebook unchanged (``correct-1``, ...).  The test cells stay in the notebook,
    as in a real submission: the grader restores them from its gradebook anyway.
    """
    path = notebook_path(solutions, name)
    students = [(f"correct-{k + 1}", None) for k in range(n_correct)]
    students += [(f"m{k:02d}-" + re.sub(r"[^a-z0-9]+", "-", MUTANTS[name][k][3].lower()).strip("-"), MUTANTS[name][k])
                 for k in indices]
    for student, mutant in students:
        nb = nbformat.read(path, as_version=4)
        if mutant is not None:
            (cell,) = [c for c in nb.cells if c.metadata.get("nbgrader", {}).get("grade_id") == mutant[0]]
            cell.source = mutate([(mutant[0], cell.source, False)], mutant)[0][1]
        out = Path(folder) / student / name
        out.mkdir(parents=True, exist_ok=True)
        nbformat.write(nb, out / path.name)
    return [student for student, _ in students]


def cell_verdicts(cells, workdir):
    """Run every cell, as the grader does (it goes on after a failed test); {test cell: (verdict, line)}."""
    os.chdir(workdir)
    namespace = {"__name__": "__main__"}
    verdicts = {}
    for gid, source, is_test in cells:
        err = io.StringIO()
        try:
            with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
                exec(compile(source, f"<cell {gid}>", "exec"), namespace)
        except Exception as exc:  # noqa: BLE001
            if is_test:
                line = traceback.format_exception_only(type(exc), exc)[-1].strip().splitlines()[0]
                verdicts[gid] = ("failed", line[:200])
            continue
        if is_test:
            verdicts[gid] = ("failed", "wrote to stderr") if err.getvalue().strip() else ("passed", "")
    return verdicts


def _child(cells, workdir, queue, run=run_cells):
    try:
        queue.put(run(cells, workdir))
    except BaseException as exc:  # noqa: BLE001
        queue.put(("broken", "", repr(exc)[:160]))


def run_isolated(cells, workdir, timeout, run=run_cells):
    """``run`` (run_cells or cell_verdicts) in a forked child (fresh interpreter state, shared imports).

    With run_cells, a hang is a kill.
    """
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    proc = ctx.Process(target=_child, args=(cells, workdir, queue, run))
    proc.start()
    try:
        result = queue.get(timeout=timeout)
    except Exception:  # noqa: BLE001 - queue.Empty: the mutant hangs
        result = ("killed", "", f"did not finish within {timeout} s")
    proc.join(5)
    if proc.is_alive():
        proc.kill()
        proc.join()
    return result


def sweep(name, solutions, timeout=300, verbose=False, only=None, skip=()):
    """Run every mutant of one assignment; return the list of (mutant, verdict, cell, line).

    ``skip`` names test cells left out (e.g. a training test, to measure what the rest catches).
    """
    path = notebook_path(solutions, name)
    cells = [c for c in code_cells(path) if c[0] not in skip]
    rows = []
    for k, mutant in enumerate(MUTANTS[name]):
        if only is not None and k not in only:
            continue
        start = time.perf_counter()
        verdict, cell, line = run_isolated(after(mutate(cells, mutant), mutant[0]), path.parent, timeout)
        rows.append((mutant, verdict, cell, line))
        if verbose:
            print(f"  [{k:2d}] {verdict:8s} {time.perf_counter() - start:5.1f} s  {mutant[0]}: {mutant[3]}"
                  + (f"  <- {cell}: {line}" if cell else ""), flush=True)
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="assignments (default: all)")
    parser.add_argument("--solutions", default=ROOT / "solutions", help="the solutions folder to mutate")
    parser.add_argument("--timeout", type=float, default=300, help="seconds before a mutant counts as hanging")
    parser.add_argument("-v", "--verbose", action="store_true", help="print every mutant's verdict")
    parser.add_argument("--baseline", action="store_true", help="also run the unmutated notebook and the "
                        "alternative correct implementations first (each must pass)")
    parser.add_argument("--skip", default="", help="comma-separated test cells to leave out (e.g. test_learns)")
    parser.add_argument("--only", help="comma-separated indices of the mutants to run (default: all)")
    parser.add_argument("--submissions", help="write the chosen mutants as a class of students into this "
                        "folder (one assignment), instead of running them")
    parser.add_argument("--correct", type=int, default=1, help="with --submissions: unmutated copies to add")
    args = parser.parse_args(argv)
    only = None if args.only is None else [int(k) for k in args.only.split(",")]
    skip = [c for c in args.skip.split(",") if c]
    if args.submissions:
        (name,) = args.names
        for student in write_submissions(name, args.solutions, args.submissions,
                                         only if only is not None else range(len(MUTANTS[name])), args.correct):
            print(student)
        return 0

    import torch  # imported once here, shared by every forked child
    torch.set_num_threads(1)
    import torch._dynamo  # noqa: F401 - the notebooks import it; seconds per child otherwise
    import gymnasium  # noqa: F401
    import pgcourse  # noqa: F401
    import pgcourse.envs  # noqa: F401

    names = args.names or list(MUTANTS)
    table = []
    for name in names:
        print(f"{name}:", flush=True)
        if args.baseline:
            cells = [c for c in code_cells(notebook_path(args.solutions, name)) if c[0] not in skip]
            verdict, cell, line = run_isolated(cells, notebook_path(args.solutions, name).parent, args.timeout)
            print(f"  unmutated notebook: {'passes' if verdict == 'survived' else 'FAILS ' + cell + ': ' + line}")
            for alternative in ALTERNATIVES.get(name, []):
                verdict, cell, line = run_isolated(mutate(cells, alternative), notebook_path(args.solutions, name).parent,
                                                   args.timeout)
                print(f"  correct alternative, {alternative[3]}: "
                      + ("passes" if verdict == "survived" else f"FAILS {cell}: {line}"), flush=True)
        start = time.perf_counter()
        rows = sweep(name, args.solutions, args.timeout, args.verbose, only, skip)
        ran = [r for r in rows if r[1] != "broken"]
        killed = sum(r[1] == "killed" for r in ran)
        equivalent = [r for r in ran if r[1] == "survived" and len(r[0]) > 4]
        for mutant, verdict, _, line in rows:
            if verdict == "survived":
                why = f"equivalent: {mutant[4]}" if len(mutant) > 4 else "MISSING TEST"
                print(f"  survivor: {mutant[0]}: {mutant[3]} ({why})")
            elif verdict == "broken":
                print(f"  broken (does not run): {mutant[0]}: {mutant[3]}: {line}")
        table.append((name, len(ran), killed, len(equivalent), time.perf_counter() - start))
    print()
    print(f"{'assignment':20s} {'mutants':>7s} {'killed':>6s} {'equiv.':>6s} {'kill rate':>9s} {'of non-equiv.':>13s} {'time':>7s}")
    for name, n, killed, equivalent, seconds in table:
        rate = killed / n if n else float("nan")
        rate_ne = killed / (n - equivalent) if n - equivalent else float("nan")
        print(f"{name:20s} {n:7d} {killed:6d} {equivalent:6d} {rate:9.0%} {rate_ne:13.0%} {seconds:6.0f} s")


if __name__ == "__main__":
    sys.exit(main())
