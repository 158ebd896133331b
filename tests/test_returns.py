"""pgcourse.returns against brute-force loops written straight from the definitions."""

import numpy as np
import pytest
import torch

from pgcourse.returns import (
    discounted_return,
    gae,
    monte_carlo_advantages,
    n_step_returns,
    normalize,
    reward_to_go,
    td_residuals,
    trajectory_returns,
)

GAMMA = 0.9
LAM = 0.8


# --------------------------------------------------------------------------- data


def make_data(shape, seed):
    """Random rewards and values with episode ends in the middle of the stream.

    ``next_values[t] = values[t+1]`` inside an episode, as a critic would give; at an episode
    end it is 0 (terminated) or a fresh V(final obs) (truncated); at the end of the data it is
    V(s_T).
    """
    rng = np.random.default_rng(seed)
    T = shape[0]
    rewards = rng.normal(size=shape)
    values = rng.normal(size=shape)
    ends = rng.random(shape) < 0.2
    ends[T // 2] = True  # at least one end in the middle of every column
    ends[0, ...] = False
    if len(shape) == 2:
        ends[1, 0] = True  # an episode of length 2 in column 0
    next_values = np.empty(shape)
    next_values[:-1] = values[1:]
    next_values[-1] = rng.normal(size=shape[1:])
    truncated = rng.random(shape) < 0.5
    next_values = np.where(ends & truncated, rng.normal(size=shape), next_values)
    next_values = np.where(ends & ~truncated, 0.0, next_values)
    return rewards, values, next_values, ends


def columns(x):
    """Iterate over the parallel environments of a (T,) or (T, N) array as (T,) arrays."""
    return [x] if x.ndim == 1 else [x[:, j] for j in range(x.shape[1])]


def stack_like(cols, x):
    return cols[0] if x.ndim == 1 else np.stack(cols, axis=1)


# --------------------------------------------------------------------------- brute force


def brute_reward_to_go(rewards, gamma, ends):
    """G_t = sum over t' = t .. end of episode of gamma^(t'-t) r_t'."""
    out = []
    for r, d in zip(columns(rewards), columns(ends)):
        T = len(r)
        G = np.zeros(T)
        for t in range(T):
            for tp in range(t, T):
                G[t] += gamma ** (tp - t) * r[tp]
                if d[tp]:
                    break
        out.append(G)
    return stack_like(out, rewards)


def brute_gae(rewards, values, next_values, gamma, lam, ends):
    """A_t = sum_l (gamma lam)^l delta_{t+l}, stopping after the episode's last step."""
    delta = rewards + gamma * next_values - values
    out = []
    for dl, d in zip(columns(delta), columns(ends)):
        T = len(dl)
        A = np.zeros(T)
        for t in range(T):
            for l in range(T - t):
                A[t] += (gamma * lam) ** l * dl[t + l]
                if d[t + l]:
                    break
        out.append(A)
    return stack_like(out, rewards)


def brute_n_step(rewards, next_values, gamma, n, ends):
    """sum_{k<m} gamma^k r_{t+k} + gamma^m next_values[t+m-1], m = steps actually taken."""
    out = []
    for r, nv, d in zip(columns(rewards), columns(next_values), columns(ends)):
        T = len(r)
        G = np.zeros(T)
        for t in range(T):
            for k in range(n):
                G[t] += gamma**k * r[t + k]
                if k == n - 1 or d[t + k] or t + k == T - 1:
                    G[t] += gamma ** (k + 1) * nv[t + k]
                    break
        out.append(G)
    return stack_like(out, rewards)


def bootstrapped_return(rewards, next_values, gamma, ends):
    """Discounted return to the end of the episode (or data) plus gamma^m V at that end.

    Built from the public reward_to_go by adding gamma * next_values to the reward of every
    segment's last step (each episode end, and the last step of the data).
    """
    seg_end = ends.copy()
    seg_end[-1] = True
    return reward_to_go(rewards + gamma * seg_end * next_values, gamma, ends)


# --------------------------------------------------------------------------- backends


def to_backend(arrays, backend):
    if backend == "numpy":
        return arrays
    dtype = {"torch32": torch.float32, "torch64": torch.float64}[backend]
    return [
        torch.as_tensor(a) if a.dtype == bool else torch.as_tensor(a, dtype=dtype)
        for a in arrays
    ]


def check_result(result, expected, backend):
    if backend == "numpy":
        assert isinstance(result, np.ndarray)
        assert result.dtype == np.float64
        np.testing.assert_allclose(result, expected, rtol=1e-10, atol=1e-10)
    else:
        dtype = {"torch32": torch.float32, "torch64": torch.float64}[backend]
        assert isinstance(result, torch.Tensor)
        assert result.dtype == dtype
        assert result.device.type == "cpu"
        tol = 1e-5 if dtype == torch.float32 else 1e-10
        np.testing.assert_allclose(result.numpy(), expected, rtol=tol, atol=tol)
    assert tuple(result.shape) == expected.shape


SHAPES = [(23,), (23, 4)]
BACKENDS = ["numpy", "torch32", "torch64"]
SEEDS = [0, 1, 2]
grid = pytest.mark.parametrize("shape", SHAPES, ids=["T", "TxN"])
backends = pytest.mark.parametrize("backend", BACKENDS)
seeds = pytest.mark.parametrize("seed", SEEDS)


# --------------------------------------------------------------------------- estimators


@grid
@backends
@seeds
def test_reward_to_go_matches_definition(shape, backend, seed):
    r, _, _, ends = make_data(shape, seed)
    rt, et = to_backend([r, ends], backend)
    check_result(reward_to_go(rt, GAMMA, et), brute_reward_to_go(r, GAMMA, ends), backend)


@grid
def test_reward_to_go_defaults_to_one_undiscounted_segment(shape):
    r, _, _, ends = make_data(shape, 3)
    expected = brute_reward_to_go(r, 1.0, np.zeros(shape, bool))
    np.testing.assert_allclose(reward_to_go(r), expected)
    # undiscounted, one segment: a reversed cumulative sum
    np.testing.assert_allclose(reward_to_go(r), np.cumsum(r[::-1], axis=0)[::-1])


@grid
@backends
def test_td_residuals_matches_definition(shape, backend):
    r, v, nv, _ = make_data(shape, 4)
    rt, vt, nvt = to_backend([r, v, nv], backend)
    check_result(td_residuals(rt, vt, nvt, GAMMA), r + GAMMA * nv - v, backend)


@grid
@backends
@seeds
@pytest.mark.parametrize("n", [1, 2, 3, 7])
def test_n_step_returns_match_definition(shape, backend, seed, n):
    r, _, nv, ends = make_data(shape, seed)
    rt, nvt, et = to_backend([r, nv, ends], backend)
    expected = brute_n_step(r, nv, GAMMA, n, ends)
    check_result(n_step_returns(rt, nvt, GAMMA, n, et), expected, backend)


@grid
@backends
@seeds
@pytest.mark.parametrize("lam", [0.0, LAM, 1.0])
def test_gae_matches_definition(shape, backend, seed, lam):
    r, v, nv, ends = make_data(shape, seed)
    rt, vt, nvt, et = to_backend([r, v, nv, ends], backend)
    expected = brute_gae(r, v, nv, GAMMA, lam, ends)
    check_result(gae(rt, vt, nvt, GAMMA, lam, et), expected, backend)


# --------------------------------------------------------------------------- special cases


@grid
@pytest.mark.parametrize("with_ends", [False, True])
def test_gae_lambda_zero_is_td_residuals(shape, with_ends):
    r, v, nv, ends = make_data(shape, 5)
    ends = ends if with_ends else None
    np.testing.assert_allclose(gae(r, v, nv, GAMMA, 0.0, ends), td_residuals(r, v, nv, GAMMA))


@grid
@pytest.mark.parametrize("gamma", [GAMMA, 1.0])
def test_gae_lambda_one_is_bootstrapped_return_minus_values(shape, gamma):
    r, v, nv, ends = make_data(shape, 6)
    expected = bootstrapped_return(r, nv, gamma, ends) - v
    np.testing.assert_allclose(gae(r, v, nv, gamma, 1.0, ends), expected, rtol=1e-10, atol=1e-10)


@grid
def test_one_step_return_is_r_plus_gamma_next_value(shape):
    r, _, nv, ends = make_data(shape, 7)
    np.testing.assert_allclose(n_step_returns(r, nv, GAMMA, 1, ends), r + GAMMA * nv)
    np.testing.assert_allclose(n_step_returns(r, nv, GAMMA, 1), r + GAMMA * nv)


@grid
@pytest.mark.parametrize("extra", [0, 1, 100])
@pytest.mark.parametrize("with_ends", [False, True])
def test_long_n_step_return_is_full_bootstrapped_return(shape, extra, with_ends):
    r, _, nv, ends = make_data(shape, 8)
    if not with_ends:
        ends = np.zeros(shape, bool)
    n = shape[0] + extra
    result = n_step_returns(r, nv, GAMMA, n, ends if with_ends else None)
    expected = bootstrapped_return(r, nv, GAMMA, ends)
    np.testing.assert_allclose(result, expected, rtol=1e-10, atol=1e-10)


@grid
@backends
def test_monte_carlo_advantages_are_bootstrapped_return_minus_values(shape, backend):
    """Algorithm 5: G_t bootstraps from next_values at every episode end (0 after a termination,
    V(final obs) after a truncation) and at the end of the data."""
    r, v, nv, ends = make_data(shape, 9)
    expected = bootstrapped_return(r, nv, GAMMA, ends) - v
    r, v, nv, ends = to_backend([r, v, nv, ends], backend)
    check_result(monte_carlo_advantages(r, v, nv, GAMMA, ends), expected, backend)


def test_monte_carlo_advantages_hand_example():
    # episode 1 = steps 0-1 (terminated: next value 0), episode 2 = steps 2-3 (truncated: V = 10)
    r = np.array([1.0, 2.0, 3.0, 4.0])
    ends = np.array([0, 1, 0, 1], bool)
    nv = np.array([5.0, 0.0, 7.0, 10.0])
    v = np.array([1.0, 1.0, 2.0, 2.0])
    G = np.array([1 + 0.5 * 2, 2.0, 3 + 0.5 * (4 + 0.5 * 10), 4 + 0.5 * 10])
    np.testing.assert_allclose(monte_carlo_advantages(r, v, nv, 0.5, ends), G - v)


@grid
@backends
def test_trajectory_returns_give_every_step_its_episode_return(shape, backend):
    r, _, _, ends = make_data(shape, 10)
    expected = np.empty(shape)
    for col in range(1 if len(shape) == 1 else shape[1]):
        rc, ec = (r, ends) if len(shape) == 1 else (r[:, col], ends[:, col])
        out = expected if len(shape) == 1 else expected[:, col]
        start = 0
        for t in range(shape[0]):  # brute force: sum the rewards of each episode
            if ec[t] or t == shape[0] - 1:
                out[start : t + 1] = rc[start : t + 1].sum()
                start = t + 1
    check_result(trajectory_returns(*to_backend([r, ends], backend)), expected, backend)
    np.testing.assert_allclose(trajectory_returns([1.0, 2.0, 3.0, 4.0], [0, 1, 0, 1]), [3, 3, 7, 7])


def test_n_step_return_hand_example():
    # episode 1 = steps 0-1 (terminated), episode 2 = steps 2-3 (cut off by the data)
    r = np.array([1.0, 2.0, 3.0, 4.0])
    nv = np.array([10.0, 0.0, 30.0, 40.0])
    ends = np.array([False, True, False, False])
    expected = [1 + 0.5 * 2 + 0.25 * 0.0, 2 + 0.5 * 0.0, 3 + 0.5 * 4 + 0.25 * 40, 4 + 0.5 * 40]
    np.testing.assert_allclose(n_step_returns(r, nv, 0.5, 2, ends), expected)


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("gamma", [0.0, 0.5, 0.99, 1.0])
def test_discounted_return_is_first_reward_to_go(seed, gamma):
    r = np.random.default_rng(seed).normal(size=17)
    G = discounted_return(r, gamma)
    assert isinstance(G, float)
    assert G == pytest.approx(reward_to_go(r, gamma)[0], rel=1e-12, abs=1e-12)
    assert discounted_return(torch.as_tensor(r), gamma) == pytest.approx(G)
    assert discounted_return(r.tolist(), gamma) == pytest.approx(G)


def test_discounted_return_hand_example():
    assert discounted_return([1.0, 1.0, 1.0], 0.5) == pytest.approx(1.75)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("shape", [(1000,), (50, 8), (3, 4)])
def test_normalize(backend, shape):
    x = np.random.default_rng(9).normal(loc=5.0, scale=3.0, size=shape)
    (xt,) = to_backend([x], backend)
    z = normalize(xt)
    expected = (x - x.mean()) / (x.std() + 1e-8)
    check_result(z, expected, backend)
    zn = np.asarray(z, dtype=np.float64)
    assert abs(zn.mean()) < 1e-6
    assert zn.std() == pytest.approx(1.0, abs=1e-6)


def test_normalize_constant_input_is_zero_not_nan():
    z = normalize(np.full(5, 3.0))
    np.testing.assert_array_equal(z, np.zeros(5))


def test_normalize_ddof_picks_the_population_or_the_sample_standard_deviation():
    # x = (1, 2, 3, 6): mean 3, squared deviations sum to 14, so std = sqrt(14/4) with ddof=0 and
    # sqrt(14/3) with ddof=1
    x = np.array([1.0, 2.0, 3.0, 6.0])
    xt = torch.tensor(x)
    population, sample = normalize(x), normalize(xt, ddof=1)
    np.testing.assert_allclose(population, (x - 3.0) / (np.sqrt(14 / 4) + 1e-8), rtol=1e-12)
    np.testing.assert_allclose(population, (x - x.mean()) / (x.std() + 1e-8), rtol=1e-12)  # numpy's default
    torch.testing.assert_close(sample, (xt - xt.mean()) / (xt.std() + 1e-8), rtol=1e-12, atol=0)  # torch's
    torch.testing.assert_close(sample, (xt - 3.0) / (np.sqrt(14 / 3) + 1e-8), rtol=1e-12, atol=0)
    assert not np.allclose(population, sample.numpy())
    np.testing.assert_array_equal(normalize(x, ddof=0), population)  # the default is ddof=0
    # float32, as PPO's advantages: the result keeps the dtype, and matches torch's float32 standardisation
    x32 = torch.tensor(np.random.default_rng(3).normal(size=64), dtype=torch.float32)
    z32 = normalize(x32, ddof=1)
    assert z32.dtype == torch.float32
    torch.testing.assert_close(z32, (x32 - x32.mean()) / (x32.std() + 1e-8), rtol=1e-5, atol=1e-6)


# --------------------------------------------------------------------------- types


def test_results_are_detached_constants():
    r, v, nv, ends = make_data((11, 2), 10)
    v_t = torch.tensor(v, requires_grad=True)
    nv_t = torch.tensor(nv, requires_grad=True)
    r_t = torch.tensor(r, requires_grad=True)
    for result in [
        reward_to_go(r_t, GAMMA, torch.as_tensor(ends)),
        td_residuals(r_t, v_t, nv_t, GAMMA),
        n_step_returns(r_t, nv_t, GAMMA, 3, ends),
        gae(r_t, v_t, nv_t, GAMMA, LAM, ends),
        normalize(r_t),
    ]:
        assert isinstance(result, torch.Tensor) and not result.requires_grad
    assert v_t.grad is None


def test_dtypes_follow_rewards():
    r, v, nv, ends = make_data((9,), 11)
    assert gae(r.astype(np.float32), v, nv, GAMMA, LAM, ends).dtype == np.float32
    assert reward_to_go(np.arange(5)).dtype == np.float64  # integer rewards -> float
    assert reward_to_go([1, 2, 3]).dtype == np.float64
    assert reward_to_go(torch.arange(5)).dtype == torch.get_default_dtype()
    # mixed inputs: the type of rewards decides
    out = gae(torch.as_tensor(r), v, torch.as_tensor(nv), GAMMA, LAM, torch.as_tensor(ends))
    assert isinstance(out, torch.Tensor)
    np.testing.assert_allclose(out.numpy(), brute_gae(r, v, nv, GAMMA, LAM, ends))


def test_episode_ends_accepts_zeros_and_ones():
    r, _, _, ends = make_data((13,), 12)
    np.testing.assert_allclose(
        reward_to_go(r, GAMMA, ends.astype(int)), reward_to_go(r, GAMMA, ends)
    )


@pytest.mark.parametrize("shape", [(0,), (0, 3)])
def test_empty_streams(shape):
    r = np.zeros(shape)
    assert reward_to_go(r, GAMMA).shape == shape
    assert gae(r, r, r, GAMMA, LAM).shape == shape
    assert n_step_returns(r, r, GAMMA, 3).shape == shape
    assert discounted_return(np.zeros(0), GAMMA) == 0.0


# --------------------------------------------------------------------------- errors

R = np.zeros(6)
R2 = np.zeros((6, 2))
BAD_CALLS = {
    "rtg 3-D rewards": (lambda: reward_to_go(np.zeros((4, 2, 2))), "rewards"),
    "rtg 0-D rewards": (lambda: reward_to_go(np.float64(1.0)), "rewards"),
    "rtg gamma > 1": (lambda: reward_to_go(R, 1.5), "gamma"),
    "rtg gamma < 0": (lambda: reward_to_go(R, -0.1), "gamma"),
    "rtg gamma nan": (lambda: reward_to_go(R, float("nan")), "gamma"),
    "rtg gamma array": (lambda: reward_to_go(R, np.array([0.9, 0.9])), "gamma"),
    "rtg ends length": (lambda: reward_to_go(R, 0.9, np.zeros(5, bool)), "episode_ends"),
    "rtg ends shape": (lambda: reward_to_go(R2, 0.9, np.zeros(6, bool)), "episode_ends"),
    "rtg ends values": (lambda: reward_to_go(R, 0.9, np.full(6, 0.5)), "episode_ends"),
    "rtg text rewards": (lambda: reward_to_go(["a", "b"]), "rewards"),
    "dr 2-D rewards": (lambda: discounted_return(R2, 0.9), "rewards"),
    "dr gamma": (lambda: discounted_return(R, 2.0), "gamma"),
    "td values length": (lambda: td_residuals(R, np.zeros(5), R, 0.9), "values"),
    "td next_values shape": (lambda: td_residuals(R2, R2, R, 0.9), "next_values"),
    "td 3-D rewards": (lambda: td_residuals(np.zeros((6, 2, 1)), R, R, 0.9), "rewards"),
    "td gamma": (lambda: td_residuals(R, R, R, 1.01), "gamma"),
    "nstep n = 0": (lambda: n_step_returns(R, R, 0.9, 0), "n"),
    "nstep n float": (lambda: n_step_returns(R, R, 0.9, 2.5), "n"),
    "nstep n bool": (lambda: n_step_returns(R, R, 0.9, True), "n"),
    "nstep next_values": (lambda: n_step_returns(R, np.zeros(7), 0.9, 2), "next_values"),
    "nstep ends": (lambda: n_step_returns(R, R, 0.9, 2, np.zeros((6, 2))), "episode_ends"),
    "nstep gamma": (lambda: n_step_returns(R, R, -1.0, 2), "gamma"),
    "gae values length": (lambda: gae(R, np.zeros(5), R, 0.9, 0.9), "values"),
    "gae next_values": (lambda: gae(R2, R2, R2[:, :1], 0.9, 0.9), "next_values"),
    "gae lam > 1": (lambda: gae(R, R, R, 0.9, 1.2), "lam"),
    "gae lam < 0": (lambda: gae(R, R, R, 0.9, -0.5), "lam"),
    "gae gamma": (lambda: gae(R, R, R, 3.0, 0.9), "gamma"),
    "gae ends": (lambda: gae(R, R, R, 0.9, 0.9, np.zeros(3, bool)), "episode_ends"),
    "gae 3-D": (lambda: gae(*[np.zeros((6, 2, 2))] * 3, 0.9, 0.9), "rewards"),
    "normalize empty": (lambda: normalize(np.zeros(0)), "x"),
    "normalize ddof negative": (lambda: normalize(R, ddof=-1), "ddof"),
    "normalize ddof float": (lambda: normalize(R, ddof=1.0), "ddof"),
    "normalize ddof bool": (lambda: normalize(R, ddof=True), "ddof"),
    "normalize ddof = n": (lambda: normalize(np.ones(3), ddof=3), "ddof"),
    "normalize ddof one element": (lambda: normalize(np.ones(1), ddof=1), "ddof"),
}


@pytest.mark.parametrize("call, argument", BAD_CALLS.values(), ids=BAD_CALLS.keys())
def test_bad_arguments_raise_value_error_naming_them(call, argument):
    with pytest.raises(ValueError, match=rf"^{argument}\b"):
        call()
