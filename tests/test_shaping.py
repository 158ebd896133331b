"""Potential-based shaping, value iteration and policy evaluation on the chain and random MDPs."""

import numpy as np
import pytest
import gymnasium as gym

import pgcourse.envs  # noqa: F401  (registers pgcourse/Chain-v0)
from pgcourse.envs.chain import ChainEnv, LEFT, RIGHT
from pgcourse.shaping import (PotentialShaping, shaped_reward_model, value_iteration,
                              policy_evaluation, chain_reinforce, steps_until,
                              greedy_reaches_goal)

CHAIN_ID = "pgcourse/Chain-v0"


def run_episode(env, rng, p_right=0.5, seed=None):
    """One episode with a coin-flip policy; returns observations, rewards, infos, flags."""
    obs, info = env.reset(seed=seed)
    observations, rewards, infos = [obs], [], []
    while True:
        obs, r, terminated, truncated, info = env.step(int(rng.random() < p_right))
        observations.append(obs)
        rewards.append(r)
        infos.append(info)
        if terminated or truncated:
            return observations, np.array(rewards), infos, terminated, truncated


def discounted(rewards, gamma):
    return float(np.sum(gamma ** np.arange(len(rewards)) * rewards))


# --- the wrapper ------------------------------------------------------------------------------
@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_shaped_return_telescopes_on_terminated_episodes(gamma):
    rng = np.random.default_rng(0)
    for trial in range(30):
        m, n = rng.integers(1, 5), rng.integers(1, 8)
        phi = rng.normal(size=m + n + 1) * 3
        env = PotentialShaping(gym.make(CHAIN_ID, m=m, n=n, slip=0.2, max_episode_steps=10_000),
                               phi, gamma)
        obs, shaped, infos, terminated, _ = run_episode(env, rng, seed=trial)
        assert terminated
        original = np.array([info["unshaped_reward"] for info in infos])
        # sum_t gamma^t r~_t = sum_t gamma^t r_t - Phi(s_0): the terminal potential counts as 0
        assert discounted(shaped, gamma) == pytest.approx(discounted(original, gamma) - phi[obs[0]])


def test_shaped_rewards_step_by_step_and_terminal_potential_ignored():
    gamma = 0.95
    phi = np.linspace(-1.0, 2.0, 8)  # chain m=3, n=4: indices 0..7, terminals 0 and 7
    big_ends = phi.copy()
    big_ends[[0, 7]] = [100.0, -50.0]  # whatever Phi says at terminal states must not matter
    for potential in (phi, big_ends):
        env = PotentialShaping(ChainEnv(m=3, n=4), potential, gamma)
        s, _ = env.reset(seed=0)
        for a in (RIGHT, RIGHT, LEFT, RIGHT, RIGHT, RIGHT):
            s2, r, terminated, _, info = env.step(a)
            phi_next = 0.0 if terminated else phi[s2]
            assert r == pytest.approx(info["unshaped_reward"] + gamma * phi_next - phi[s])
            s = s2
        assert terminated and info["unshaped_reward"] == 1.0


def test_truncation_keeps_the_potential_of_the_last_state():
    gamma = 0.9
    rng = np.random.default_rng(1)
    phi = rng.normal(size=19)  # default chain, m=3, n=15
    env = PotentialShaping(gym.make(CHAIN_ID, max_episode_steps=6), phi, gamma)
    obs, shaped, infos, terminated, truncated = run_episode(env, rng, seed=3)
    assert truncated and not terminated and len(shaped) == 6
    original = np.array([info["unshaped_reward"] for info in infos])
    # sum_t gamma^t r~_t = G - Phi(s_0) + gamma^T Phi(s_T) when s_T is not terminal
    expected = discounted(original, gamma) - phi[obs[0]] + gamma**6 * phi[obs[-1]]
    assert discounted(shaped, gamma) == pytest.approx(expected)


def test_callable_potential_with_one_hot_observations():
    gamma = 0.97
    phi = np.random.default_rng(2).normal(size=9)
    by_index = PotentialShaping(ChainEnv(m=4, n=4, slip=0.3), phi, gamma)
    by_vector = PotentialShaping(ChainEnv(m=4, n=4, slip=0.3, one_hot=True),
                                 lambda x: phi @ x, gamma)
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    _, ra, _, _, _ = run_episode(by_index, rng_a, seed=11)
    _, rb, _, _, _ = run_episode(by_vector, rng_b, seed=11)
    np.testing.assert_allclose(ra, rb)


def test_wrapper_input_checks():
    with pytest.raises(ValueError):
        PotentialShaping(ChainEnv(m=2, n=2), np.zeros(4), 0.9)       # wrong length
    with pytest.raises(TypeError):
        PotentialShaping(ChainEnv(one_hot=True), np.zeros(19), 0.9)  # array needs Discrete
    with pytest.raises(ValueError):
        PotentialShaping(ChainEnv(), np.zeros(19), 1.5)
    with pytest.raises(RuntimeError):
        PotentialShaping(ChainEnv(), np.zeros(19), 0.9).step(RIGHT)


def test_wrapper_inside_a_vector_env():
    """Autoreset calls the wrapper's reset, so every episode starts from a fresh Phi(s_0)."""
    gamma, phi = 0.9, np.arange(7) / 6.0
    make = lambda: PotentialShaping(gym.make(CHAIN_ID, m=2, n=4, max_episode_steps=50), phi, gamma)
    envs = gym.vector.SyncVectorEnv([make, make])
    envs.reset(seed=0)
    rng = np.random.default_rng(0)
    episode = [[], []]
    done_prev = np.zeros(2, dtype=bool)
    checked = 0
    for _ in range(400):
        _, r, term, trunc, infos = envs.step(rng.integers(0, 2, size=2))
        for i in range(2):
            if done_prev[i]:  # the autoreset step: no transition
                episode[i] = []
                continue
            episode[i].append(r[i])
            if term[i]:
                # terminated episodes from s_0 = index 2: shaped sum = G - Phi(s_0)
                last = infos["unshaped_reward"][i]  # on the chain only the last reward can be 1
                G = last * gamma ** (len(episode[i]) - 1)
                assert discounted(np.array(episode[i]), gamma) == pytest.approx(G - phi[2])
                checked += 1
        done_prev = term | trunc
    assert checked > 20


# --- the tabular model ------------------------------------------------------------------------
def random_mdp(rng, S=6, A=3):
    P = rng.random((S, A, S)) ** 3
    P /= P.sum(axis=2, keepdims=True)
    R = rng.normal(size=(S, A, S))
    terminal = np.zeros(S, dtype=bool)
    terminal[rng.choice(S, size=2, replace=False)] = True
    for s in np.flatnonzero(terminal):
        P[s] = 0.0
        P[s, :, s] = 1.0
        R[s] = 0.0
    return P, R, terminal


def test_shaped_reward_model_formula():
    rng = np.random.default_rng(3)
    P, R, terminal = random_mdp(rng)
    phi = rng.normal(size=6)
    Rs = shaped_reward_model(R, phi, 0.8, terminal)
    eff = np.where(terminal, 0.0, phi)
    for s in range(6):
        for a in range(3):
            for s2 in range(6):
                assert Rs[s, a, s2] == pytest.approx(R[s, a, s2] + 0.8 * eff[s2] - eff[s])


@pytest.mark.parametrize("m, n, gamma", [(3, 15, 0.99), (2, 5, 0.9), (1, 1, 0.5)])
def test_value_iteration_matches_closed_form_on_the_chain(m, n, gamma):
    env = ChainEnv(m=m, n=n)
    P, R, terminal = env.transition_model()
    V, policy, sweeps = value_iteration(P, R, gamma, terminal, tol=1e-12)
    s = env.positions
    V_star = np.where(terminal, 0.0, gamma ** (n - 1 - s.clip(max=n - 1)))
    np.testing.assert_allclose(V, V_star, rtol=1e-10, atol=1e-12)
    assert np.all(policy[~terminal] == RIGHT)
    # information travels one state per sweep: the farthest state (-m+1) is exact after m+n-1
    # sweeps, and one more sweep sees nothing change
    assert sweeps == m + n


@pytest.mark.parametrize("slip", [0.0, 0.2])
def test_potential_v_star_solves_the_chain_in_one_sweep(slip):
    gamma = 0.95
    env = ChainEnv(m=3, n=15, slip=slip)
    P, R, terminal = env.transition_model()
    # V* to well below the default tol, so that the shaped problem is solved to that tol
    V_star, pi_star, sweeps = value_iteration(P, R, gamma, terminal, tol=1e-14)
    assert sweeps > 10
    Rs = shaped_reward_model(R, V_star, gamma, terminal)
    V_tilde, pi_tilde, sweeps_tilde = value_iteration(P, Rs, gamma, terminal, tol=1e-10)
    assert sweeps_tilde == 1
    np.testing.assert_allclose(V_tilde, 0.0, atol=1e-12)  # V~* = V* - Phi = 0
    # greedy w.r.t. the expected immediate shaped reward is already optimal
    immediate = np.einsum("sat,sat->sa", P, Rs)
    assert np.array_equal(immediate.argmax(axis=1)[~terminal], pi_star[~terminal])
    assert np.array_equal(pi_tilde[~terminal], pi_star[~terminal])


def test_policy_evaluation_gamblers_ruin():
    m, n = 3, 7
    env = ChainEnv(m=m, n=n)
    P, R, terminal = env.transition_model()
    uniform = np.full((m + n + 1, 2), 0.5)
    V, Q = policy_evaluation(P, R, 1.0, uniform, terminal)
    s = env.positions
    np.testing.assert_allclose(V, np.where(terminal, 0.0, (s + m) / (m + n)))  # P(hit n first)
    np.testing.assert_allclose(Q[~terminal].mean(axis=1), V[~terminal])
    steps = np.where(terminal[:, None, None], 0.0, np.ones_like(R))   # reward 1 per step
    T, _ = policy_evaluation(P, steps, 1.0, uniform, terminal)
    np.testing.assert_allclose(T, np.where(terminal, 0.0, (s + m) * (n - s)))  # expected duration
    # a deterministic policy as an array of actions: always right
    V_right, _ = policy_evaluation(P, R, 0.9, np.full(m + n + 1, RIGHT), terminal)
    np.testing.assert_allclose(V_right[~terminal], 0.9 ** (n - 1 - s[~terminal]))


def test_policy_evaluation_refuses_a_policy_that_never_ends_undiscounted():
    env = ChainEnv(m=2, n=3)
    P, R, terminal = env.transition_model()
    loop = np.array([0, RIGHT, LEFT, RIGHT, LEFT, 0])  # 0 <-> 1 and -1 <-> 0 bounce forever
    with pytest.raises(ValueError, match="not defined"):
        policy_evaluation(P, R, 1.0, loop, terminal)


@pytest.mark.parametrize("seed", range(5))
def test_invariance_of_values_advantages_and_optimal_policy(seed):
    rng = np.random.default_rng(seed)
    if seed % 2:
        P, R, terminal = random_mdp(rng, S=7, A=3)
    else:
        P, R, terminal = ChainEnv(m=3, n=6, slip=0.15).transition_model()
    S, A = P.shape[:2]
    gamma = 0.9
    phi = rng.normal(size=S) * 5
    eff = np.where(terminal, 0.0, phi)
    Rs = shaped_reward_model(R, phi, gamma, terminal)
    policy = rng.dirichlet(np.ones(A), size=S)
    V, Q = policy_evaluation(P, R, gamma, policy, terminal)
    Vs, Qs = policy_evaluation(P, Rs, gamma, policy, terminal)
    np.testing.assert_allclose(Vs, V - eff, atol=1e-9)
    np.testing.assert_allclose(Qs, Q - eff[:, None], atol=1e-9)
    np.testing.assert_allclose(Qs - Vs[:, None], Q - V[:, None], atol=1e-9)   # A~ = A
    V_star, pi_star, _ = value_iteration(P, R, gamma, terminal)
    Vs_star, pis_star, _ = value_iteration(P, Rs, gamma, terminal)
    np.testing.assert_allclose(Vs_star, V_star - eff, atol=1e-8)
    assert np.array_equal(pi_star[~terminal], pis_star[~terminal])


def test_value_iteration_accepts_expected_rewards_and_reports_non_convergence():
    rng = np.random.default_rng(4)
    P, R, terminal = random_mdp(rng)
    expected = np.einsum("sat,sat->sa", P, R)
    a = value_iteration(P, R, 0.9, terminal)
    b = value_iteration(P, expected, 0.9, terminal)
    np.testing.assert_allclose(a.values, b.values)
    with pytest.raises(RuntimeError):
        value_iteration(P, R, 0.9, terminal, max_iter=3)
    with pytest.raises(ValueError):
        value_iteration(P[:, :, :-1], R, 0.9, terminal)


# --- the learner --------------------------------------------------------------------------------
def test_chain_reinforce_is_reproducible_and_reads_success_from_the_chain():
    env = gym.make(CHAIN_ID, m=2, n=4)
    _, h1 = chain_reinforce(env, 2000, lr=0.5, gamma=0.99, seed=3)
    _, h2 = chain_reinforce(env, 2000, lr=0.5, gamma=0.99, seed=3)
    assert h1.drop(columns="wall_time").equals(h2.drop(columns="wall_time"))
    assert list(h1.columns) == ["iteration", "step", "length", "success", "greedy_optimal", "wall_time"]
    assert h1["step"].is_monotonic_increasing and h1["step"].iloc[-1] >= 2000
    assert h1["success"].any() and not h1["success"].all()
    assert steps_until(h1, "success") == h1.loc[h1["success"], "step"].iloc[0]
    right = np.array([[0.0, 1.0]] * 7)          # prefers right everywhere
    assert greedy_reaches_goal(right, 2, 4)
    right[5] = [1.0, 0.0]                        # index 5 = state 3 = n-1 prefers left
    assert not greedy_reaches_goal(right, 2, 4)
    right[5] = [0.0, 1.0]
    right[1] = [1.0, 0.0]                        # state -1 is off the path from 0: still optimal
    assert greedy_reaches_goal(right, 2, 4)


def test_first_shaped_term_alone_learns_the_chain_only_with_a_potential():
    """A learner that keeps only r~_t (discount 0) has no signal without shaping.

    Thresholds checked offline on seeds 0-19: with the linear potential the greedy policy was
    optimal after at most 474 steps (median 172); without shaping it never was within 30,000.
    """
    gamma = 0.99
    linear = np.arange(19) / 18.0
    for seed in (0, 1):
        shaped = PotentialShaping(gym.make(CHAIN_ID), linear, gamma)
        _, h = chain_reinforce(shaped, 3000, lr=0.5, gamma=0.0, seed=seed, stop_when_solved=True)
        assert steps_until(h, "greedy_optimal") <= 1500
        _, h = chain_reinforce(gym.make(CHAIN_ID), 3000, lr=0.5, gamma=0.0, seed=seed)
        assert not h["greedy_optimal"].any()
