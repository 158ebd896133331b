"""Direct policy search: improve J(theta) by evaluating it, never by differentiating it.

Every method treats the objective as a black box ``f(theta) -> float`` (for a policy,
``J(theta) = sum_tau P(tau; theta) R(tau)``, estimated by running episodes), asks for values at
chosen parameters and keeps what did well.  Nothing here needs ``f`` to be smooth, differentiable
or even continuous.

Pseudocode (d = len(theta); all noise drawn from the method's own generator)::

    random search(f, box [low, high]^d):
        for k = 1, 2, ...:  theta_k ~ U([low, high]^d);  R_k = f(theta_k)
        return the theta_k with the largest R_k

    hill climbing(f, theta_0, sigma):
        theta, R = theta_0, f(theta_0)
        for k = 1, 2, ...:
            theta' = theta + sigma * eps,  eps ~ N(0, I)
            if f(theta') >= R:  theta, R = theta', f(theta')
        return theta

    finite-difference gradient(f, theta, eps):          # d + 1 evaluations
        g_j = (f(theta + eps e_j) - f(theta)) / eps    for j = 1 .. d

    cross-entropy method(f, mu, sigma, n, rho, Z_k):
        for k = 1, 2, ...:
            theta_i ~ N(mu, diag(sigma^2)),  R_i = f(theta_i),   i = 1 .. n
            E = indices of the round(rho n) largest R_i            # the elite set
            mu = mean_{i in E} theta_i
            sigma^2 = var_{i in E} theta_i + Z_k                   # extra noise keeps it searching
        return mu

    evolution strategies(f, theta, sigma, alpha):
        for k = 1, 2, ...:
            z_i ~ N(0, I),  i = 1 .. n/2                           # antithetic pairs theta +- sigma z_i
            g = 1/(n/2) sum_i (f(theta + sigma z_i) - f(theta - sigma z_i)) z_i / (2 sigma)
            theta = theta + alpha g
        return theta

Objectives.  Any callable ``f(theta) -> float`` works.  A noisy objective may also accept a
keyword ``seed`` (``f(theta, seed=s)``: the same seed gives the same noise, which is what common
random numbers need), and may offer ``f.batch(thetas, seeds=None) -> values`` to evaluate a
whole population at once; :func:`evaluate` uses it when it is there.  If the objective has a
``steps`` attribute (environment steps it has used), the histories report it.

The gradient estimators return a gradient.  The search methods (:func:`random_search`,
:func:`hill_climbing`, :func:`cem`, :func:`evolution_strategies`) return ``(theta, history)``:
the parameters they settle on and a pandas DataFrame, one row per iteration, with columns
``iteration``, ``evaluations`` (evaluations of f so far), ``step``
(environment steps so far; equal to ``evaluations`` for objectives that do not count steps),
``mean_objective`` (mean value of this iteration's evaluations), ``best_objective`` (best value
evaluated so far), ``wall_time`` (seconds, evaluations by ``eval_fn`` excluded) and, when
``eval_fn`` is given, ``eval_objective`` =
``eval_fn(current theta)`` (computed on the side: not counted in ``evaluations`` or ``step``;
repeated, not recomputed, while theta does not change).
The loops stop after ``n_iterations`` iterations, or earlier once ``target`` is reached or
``max_steps`` steps have been spent (a budget, to compare methods at equal cost).

The CartPole glue at the end (:func:`linear_policy`, :func:`episode_return`,
:func:`cartpole_returns`, :func:`cartpole_objective`) turns "a linear policy on CartPole-v1"
into such an objective, evaluating a whole population in one numpy-vectorised environment;
:func:`train_cartpole` trains that policy with each search method, with the settings of the book.
"""

import gymnasium as gym
import numpy as np

from pgcourse.history import History
from pgcourse.progress import progress as _progress

__all__ = [
    "evaluate",
    "random_search",
    "hill_climbing",
    "finite_difference_gradient",
    "cem_step",
    "cem",
    "decreasing_noise",
    "es_gradient",
    "evolution_strategies",
    "linear_policy",
    "episode_return",
    "cartpole_returns",
    "CartPoleObjective",
    "cartpole_objective",
    "DPS_METHODS",
    "train_cartpole",
]


# --- evaluating a black box ---------------------------------------------------------------------

def evaluate(f, thetas, seeds=None):
    """Values ``f(theta)`` for each row of ``thetas`` (shape (n, d)), as a float array (n,).

    Uses ``f.batch(thetas, seeds)`` when the objective has it (one vectorised call), otherwise
    calls ``f`` once per row, passing ``seed=seeds[i]`` only when seeds are given.
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    batch = getattr(f, "batch", None)
    if batch is not None:
        return np.asarray(batch(thetas, seeds), dtype=np.float64)
    if seeds is None:
        return np.array([float(f(theta)) for theta in thetas])
    return np.array([float(f(theta, seed=int(s))) for theta, s in zip(thetas, seeds)])


class _History:
    """The shared :class:`pgcourse.history.History` with the columns of a black-box search: counts
    the evaluations of f and the environment steps they used, and the best value so far."""

    def __init__(self, f, eval_fn, max_steps):
        self.f, self.eval_fn = f, eval_fn
        self.steps_at_start = getattr(f, "steps", None)
        self.evaluations = 0
        self.best = -np.inf
        self.last_eval = None
        # Every iteration spends at least one step, so eval_every_steps=1 evaluates after each.
        self.table = History(max_steps, evaluate=self._evaluate if eval_fn else None, eval_every_steps=1,
                            eval_column="eval_objective", progress_bar=False)
        self.table.start()

    def _evaluate(self, current, k):
        current = np.array(current, dtype=np.float64)
        # The same parameters as last time (e.g. no move was accepted) need no new evaluation.
        if self.last_eval is None or not np.array_equal(current, self.last_eval[0]):
            self.last_eval = (current, float(self.eval_fn(current)))
        return self.last_eval[1]

    def log(self, iteration, values, current):
        values = np.asarray(values, dtype=np.float64)
        self.evaluations += values.size
        self.best = max(self.best, float(values.max()))
        if self.steps_at_start is None:
            step = self.evaluations
        else:
            step = int(self.f.steps - self.steps_at_start)
        row = {
            "iteration": iteration,
            "evaluations": self.evaluations,
            "step": step,
            "mean_objective": float(values.mean()),
            "best_objective": self.best,
        }
        return self.table.log(row, learner=current)

    def done(self):
        """True once ``max_steps`` steps (see ``step`` in the history) have been used."""
        return self.table.done()

    def frame(self):
        return self.table.table()


# --- random search and hill climbing ------------------------------------------------------------

def random_search(f, dim, n_samples=1000, low=-1.0, high=1.0, batch_size=50, target=None,
                  max_steps=None, seed=None, eval_fn=None, progress=None):
    """Truly random search: try parameters drawn uniformly from a box, keep the best.

    Pseudocode::

        for k = 1, 2, ..., n_samples:
            theta_k ~ U([low, high]^dim);  R_k = f(theta_k)
            if R_k is the best so far: keep theta_k
            stop once R_k >= target (if a target is given)

    Candidates are drawn and evaluated ``batch_size`` at a time (one history row per batch):
    ``thetas = rng.uniform(low, high, size=(m, dim))``.  No assumption on ``f`` at all, and no
    use of what earlier samples taught: fine in a few dimensions, hopeless in many.

    Returns ``(best theta, history)``.
    """
    rng = np.random.default_rng(seed)
    history = _History(f, eval_fn, max_steps)
    best_theta, best_value = None, -np.inf
    n_batches = -(-n_samples // batch_size)
    for k in _progress(range(n_batches), desc="random search", enabled=progress):
        m = min(batch_size, n_samples - k * batch_size)
        thetas = rng.uniform(low, high, size=(m, dim))
        values = evaluate(f, thetas)
        i = int(np.argmax(values))
        if values[i] > best_value:
            best_theta, best_value = thetas[i].copy(), float(values[i])
        history.log(k, values, best_theta)
        if (target is not None and best_value >= target) or history.done():
            break
    return best_theta, history.frame()


def hill_climbing(f, theta0, sigma=0.1, n_iterations=100, n_neighbors=1, reevaluate=False,
                  target=None, max_steps=None, seed=None, eval_fn=None, progress=None):
    """Hill climbing: perturb the incumbent, move when the perturbation is at least as good.

    Pseudocode::

        theta, R = theta_0, f(theta_0)
        for k = 1, 2, ..., n_iterations:
            theta'_j = theta + sigma * eps_j,  eps_j ~ N(0, I),  j = 1 .. n_neighbors
            j* = argmax_j f(theta'_j)
            if f(theta'_{j*}) >= R:  theta, R = theta'_{j*}, f(theta'_{j*})

    Each iteration draws ``eps = rng.standard_normal((n_neighbors, d))``.  On a noisy objective a
    lucky evaluation of the incumbent can block all later moves; ``reevaluate=True`` evaluates
    the incumbent afresh alongside its neighbours each iteration, so that luck does not persist.

    Returns ``(incumbent theta, history)``.
    """
    rng = np.random.default_rng(seed)
    history = _History(f, eval_fn, max_steps)
    theta = np.array(theta0, dtype=np.float64)
    value = float(evaluate(f, theta[None])[0])
    history.log(0, [value], theta)
    for k in _progress(range(1, n_iterations + 1), desc="hill climbing", enabled=progress):
        neighbors = theta + sigma * rng.standard_normal((n_neighbors, theta.size))
        if reevaluate:
            values = evaluate(f, np.vstack([theta[None], neighbors]))
            value, values_nb = float(values[0]), values[1:]
        else:
            values = values_nb = evaluate(f, neighbors)
        j = int(np.argmax(values_nb))
        if values_nb[j] >= value:
            theta, value = neighbors[j].copy(), float(values_nb[j])
        history.log(k, values, theta)
        if (target is not None and value >= target) or history.done():
            break
    return theta, history.frame()


# --- finite differences -------------------------------------------------------------------------

def finite_difference_gradient(f, theta, eps=1e-3, central=False, seed=None):
    """Estimate grad f(theta) one coordinate at a time.

    Forward differences (``d + 1`` evaluations)::

        g_j = (f(theta + eps e_j) - f(theta)) / eps

    central differences (``2 d`` evaluations, error O(eps^2) instead of O(eps))::

        g_j = (f(theta + eps e_j) - f(theta - eps e_j)) / (2 eps)

    ``e_j`` is the j-th unit vector.  On a noisy objective, pass ``seed``: every evaluation then
    uses that same seed (common random numbers), so the differences see the change of theta and
    not a change of luck.  Uses no other randomness.
    """
    theta = np.asarray(theta, dtype=np.float64)
    steps = eps * np.eye(theta.size)
    if central:
        thetas = np.vstack([theta + steps, theta - steps])
    else:
        thetas = np.vstack([theta[None], theta + steps])
    seeds = None if seed is None else np.full(len(thetas), seed)
    values = evaluate(f, thetas, seeds)
    if central:
        return (values[: theta.size] - values[theta.size:]) / (2 * eps)
    return (values[1:] - values[0]) / eps


# --- the cross-entropy method -------------------------------------------------------------------

def cem_step(f, mu, sigma, n_samples=50, elite_frac=0.2, extra_noise=0.0, seed=None):
    """One iteration of the cross-entropy method with a diagonal Gaussian.

    Randomness, exactly: ``eps = rng.standard_normal((n_samples, d))`` drawn once, where
    ``rng = np.random.default_rng(seed)``; the samples are ``thetas = mu + sigma * eps``.

    Then ``values = f`` at each sample; the elite set is the ``n_elite = max(1, round(elite_frac
    * n_samples))`` samples with the largest values (ties broken by lower index:
    ``np.argsort(-values, kind="stable")[:n_elite]``); the refit is the elite mean and the
    elite standard deviation (``ddof=0``) with ``extra_noise`` added to the variance::

        mu_new    = mean(thetas[elite], axis=0)
        sigma_new = sqrt(var(thetas[elite], axis=0) + extra_noise)

    Returns ``(mu_new, sigma_new, thetas, values)``.
    """
    rng = np.random.default_rng(seed)
    mu = np.asarray(mu, dtype=np.float64)
    sigma = np.broadcast_to(np.asarray(sigma, dtype=np.float64), mu.shape)
    eps = rng.standard_normal((n_samples, mu.size))
    thetas = mu + sigma * eps
    values = evaluate(f, thetas)
    n_elite = max(1, round(elite_frac * n_samples))
    elite = thetas[np.argsort(-values, kind="stable")[:n_elite]]
    # Maximum-likelihood fit of a diagonal Gaussian to the elites; the extra variance keeps the
    # search from collapsing onto the first good region it finds (Szita & Lorincz, 2006).
    return elite.mean(axis=0), np.sqrt(elite.var(axis=0) + extra_noise), thetas, values


def decreasing_noise(start=5.0, decay=10.0):
    """The schedule ``Z_k = max(start - k / decay, 0)`` of extra variance for :func:`cem`."""
    return lambda k: max(start - k / decay, 0.0)


def cem(f, mu0, sigma0=1.0, n_samples=50, elite_frac=0.2, n_iterations=50, extra_noise=0.0,
        target=None, max_steps=None, seed=None, eval_fn=None, progress=None):
    """The cross-entropy method (Rubinstein 1999; noisy variant: Szita & Lorincz 2006).

    Pseudocode::

        mu, sigma = mu0, sigma0
        for k = 0, 1, ..., n_iterations - 1:
            theta_i ~ N(mu, diag(sigma^2)), R_i = f(theta_i), i = 1 .. n_samples
            E = the round(elite_frac * n_samples) samples with the largest R_i
            mu = mean_E theta_i;  sigma^2 = var_E theta_i + Z_k
        return mu

    ``extra_noise`` is ``Z_k``: a constant, or a function of the iteration ``k`` (e.g.
    :func:`decreasing_noise`).  Each iteration is one :func:`cem_step`, all drawing from one
    generator ``rng = np.random.default_rng(seed)``.  Stops early once the mean value of this
    iteration's samples reaches ``target``.

    Returns ``(mu, history)``; the history also records ``sigma_mean`` (mean of sigma).
    """
    rng = np.random.default_rng(seed)
    history = _History(f, eval_fn, max_steps)
    mu = np.array(mu0, dtype=np.float64)
    sigma = np.broadcast_to(np.asarray(sigma0, dtype=np.float64), mu.shape).copy()
    for k in _progress(range(n_iterations), desc="CEM", enabled=progress):
        z_k = extra_noise(k) if callable(extra_noise) else extra_noise
        mu, sigma, _, values = cem_step(f, mu, sigma, n_samples, elite_frac, z_k, seed=rng)
        history.log(k, values, mu)["sigma_mean"] = float(sigma.mean())
        if (target is not None and values.mean() >= target) or history.done():
            break
    return mu, history.frame()


# --- evolution strategies -----------------------------------------------------------------------

def es_gradient(f, theta, sigma=0.1, n_samples=50, antithetic=True, common_random_numbers=False,
                normalize=False, seed=None, return_values=False):
    """The evolution-strategies (Gaussian-smoothing) estimate of grad_theta E[f(theta + sigma z)].

    With ``theta_i = theta + sigma z_i`` and the score of ``N(theta, sigma^2 I)``,
    ``grad_theta log p(theta_i) = (theta_i - theta) / sigma^2 = z_i / sigma``:

    - plain (``antithetic=False``): draw ``z = rng.standard_normal((n_samples, d))`` once and
      return ``g = mean_i f(theta + sigma z_i) z_i / sigma``;
    - antithetic (default): draw ``z = rng.standard_normal((n_samples // 2, d))`` once, evaluate
      the pairs ``theta +- sigma z_i`` and return
      ``g = mean_i (f(theta + sigma z_i) - f(theta - sigma z_i)) z_i / (2 sigma)``.

    Both are unbiased for the gradient of the smoothed objective and cost ``n_samples``
    evaluations.  ``common_random_numbers=True`` (antithetic only) then draws
    ``seeds = rng.integers(0, 2**31 - 1, size=n_samples // 2)`` and evaluates both members of
    pair i with ``seed=seeds[i]``, so their noise cancels in the difference; ``f`` must accept a
    ``seed``.  ``normalize=True`` divides the values by their standard deviation first (a step
    size that does not depend on the scale of the returns, as in Mania et al. 2018; no longer an
    unbiased estimate).  ``rng = np.random.default_rng(seed)``.

    Returns ``g`` (shape (d,)), or ``(g, values)`` with ``return_values=True``.
    """
    rng = np.random.default_rng(seed)
    theta = np.asarray(theta, dtype=np.float64)
    if antithetic:
        if n_samples % 2:
            raise ValueError("antithetic sampling needs an even n_samples (pairs theta +- sigma z)")
        z = rng.standard_normal((n_samples // 2, theta.size))
        seeds = None
        if common_random_numbers:
            pair_seeds = rng.integers(0, 2**31 - 1, size=n_samples // 2)
            seeds = np.concatenate([pair_seeds, pair_seeds])
        values = evaluate(f, np.vstack([theta + sigma * z, theta - sigma * z]), seeds)
        plus, minus = values[: len(z)], values[len(z):]
        scale = values.std() + 1e-8 if normalize else 1.0
        g = ((plus - minus) / scale) @ z / (2 * sigma * len(z))
    else:
        if common_random_numbers:
            raise ValueError("common random numbers pair up evaluations: use antithetic=True")
        z = rng.standard_normal((n_samples, theta.size))
        values = evaluate(f, theta + sigma * z)
        scale = values.std() + 1e-8 if normalize else 1.0
        g = (values / scale) @ z / (sigma * n_samples)
    return (g, values) if return_values else g


def evolution_strategies(f, theta0, sigma=0.1, alpha=0.05, n_samples=50, n_iterations=100,
                         antithetic=True, common_random_numbers=False, normalize=True,
                         target=None, max_steps=None, seed=None, eval_fn=None,
                         progress=None):
    """Stochastic gradient ascent on the Gaussian-smoothed objective (Salimans et al. 2017).

    Pseudocode::

        theta = theta0
        for k = 1, 2, ..., n_iterations:
            g = es_gradient(f, theta, sigma, n_samples)     # n_samples evaluations
            theta = theta + alpha g

    All iterations draw from one generator ``rng = np.random.default_rng(seed)``.  Stops early
    once the mean value of this iteration's samples reaches ``target``.

    Returns ``(theta, history)``; the history also records ``grad_norm``.
    """
    rng = np.random.default_rng(seed)
    history = _History(f, eval_fn, max_steps)
    theta = np.array(theta0, dtype=np.float64)
    for k in _progress(range(n_iterations), desc="ES", enabled=progress):
        g, values = es_gradient(f, theta, sigma, n_samples, antithetic, common_random_numbers,
                                normalize, seed=rng, return_values=True)
        theta = theta + alpha * g
        history.log(k, values, theta)["grad_norm"] = float(np.linalg.norm(g))
        if (target is not None and values.mean() >= target) or history.done():
            break
    return theta, history.frame()


# --- a linear policy on CartPole-v1 -------------------------------------------------------------

CARTPOLE_DIM = 5  # 4 weights (cart position, cart velocity, pole angle, pole angular velocity) + bias


def linear_policy(theta, obs):
    """Deterministic linear policy for two actions: ``a = 1[theta[:d] . s + theta[d] > 0]``.

    The first d entries of ``theta`` weight the d components of the observation, the last is the
    bias (Chapter 1 writes a = 1[theta_{1:4}^T s + theta_5 > 0] for CartPole's d = 4).  Works on one
    observation (``theta`` (d+1,), ``obs`` (d,)) or a batch (``theta`` (n, d+1), ``obs`` (n, d)),
    returning an int or an int array (n,).
    """
    theta = np.asarray(theta, dtype=np.float64)
    obs = np.asarray(obs, dtype=np.float64)
    scores = np.sum(theta[..., :-1] * obs, axis=-1) + theta[..., -1]
    actions = (scores > 0).astype(np.int64)
    return int(actions) if actions.ndim == 0 else actions


def episode_return(env, theta, seed=None):
    """Return of one episode of :func:`linear_policy` with parameters ``theta`` in ``env``.

    ``env`` is a gymnasium environment with two actions, e.g. ``gym.make("CartPole-v1")``;
    ``env.reset(seed=seed)`` starts the episode.  A loop over steps: clear, but slow compared
    with :func:`cartpole_returns`, which gives the same returns for a whole population at once.
    """
    obs, _ = env.reset(seed=seed)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(linear_policy(theta, obs))
        total += float(reward)
        done = terminated or truncated
    return total


def _cartpole_start_states(seeds):
    """The start state that ``gym.make("CartPole-v1").reset(seed=s)`` gives, for each s: (n, 4)."""
    # Ask gymnasium itself (one bare CartPoleEnv, reset once per seed) rather than copy how it
    # draws the state: then a seed means the same episode here and in episode_return.
    env = gym.make("CartPole-v1").unwrapped
    states = []
    for s in seeds:
        env.reset(seed=int(s))
        states.append(np.array(env.state, dtype=np.float64))
    env.close()
    return np.stack(states)


def cartpole_returns(thetas, seeds, max_episode_steps=500):
    """Returns and lengths of one CartPole-v1 episode per row of ``thetas``, all at once.

    Row i runs :func:`linear_policy` with ``thetas[i]`` from the start state that
    ``gym.make("CartPole-v1").reset(seed=seeds[i])`` would give.  One numpy-vectorised
    ``CartPoleVectorEnv`` with a sub-environment per row does the work, stepping all rows with
    one numpy operation per time step until the longest episode ends; for long episodes that is
    many times faster than :func:`episode_return` in a loop.  Returns ``(returns, lengths)``,
    float and int arrays of shape (n,); ``lengths.sum()`` is the number of environment steps.
    """
    thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
    n = len(thetas)
    envs = gym.make_vec("CartPole-v1", num_envs=n, max_episode_steps=max_episode_steps)
    try:
        envs.reset()
        # CartPoleVectorEnv.reset takes a single seed for one generator shared by all rows, so
        # it cannot give row i the start of seed i (what common random numbers need); we
        # overwrite its start states with those (the only thing its reset draws at random).
        cart = envs.unwrapped
        cart.state = _cartpole_start_states(seeds).T.copy()
        obs = cart.state.T.astype(np.float32)
        returns = np.zeros(n)
        lengths = np.zeros(n, dtype=np.int64)
        alive = np.ones(n, dtype=bool)
        while alive.any():
            obs, rewards, terminated, truncated, _ = envs.step(linear_policy(thetas, obs))
            # Finished rows keep stepping (autoreset) until all are done; mask them out.
            returns += rewards * alive
            lengths += alive
            alive &= ~(terminated | truncated)
    finally:
        envs.close()
    return returns, lengths


class CartPoleObjective:
    """``J_hat(theta)`` = mean return of ``n_episodes`` CartPole-v1 episodes of a linear policy.

    A black-box objective for the methods above: call it on one ``theta`` (length 5), or use
    :meth:`batch` on a population.  Without explicit seeds, each evaluation draws a fresh
    episode seed from the objective's own generator (so a run is reproducible from the
    objective's seed and the method's seed); with ``seed=s``, the episodes use env seeds
    ``s, s + 1, ..., s + n_episodes - 1``.  ``steps`` and ``episodes`` count what was spent.
    """

    dim = CARTPOLE_DIM

    def __init__(self, n_episodes=1, seed=None, max_episode_steps=500):
        self.n_episodes = n_episodes
        self.max_episode_steps = max_episode_steps
        self.rng = np.random.default_rng(seed)
        self.steps = 0
        self.episodes = 0

    def batch(self, thetas, seeds=None):
        thetas = np.atleast_2d(np.asarray(thetas, dtype=np.float64))
        if seeds is None:
            seeds = self.rng.integers(0, 2**31 - 1 - self.n_episodes, size=len(thetas))
        episode_seeds = (np.asarray(seeds, dtype=np.int64)[:, None]
                         + np.arange(self.n_episodes)).ravel()
        returns, lengths = cartpole_returns(np.repeat(thetas, self.n_episodes, axis=0),
                                            episode_seeds, self.max_episode_steps)
        self.steps += int(lengths.sum())
        self.episodes += len(lengths)
        return returns.reshape(len(thetas), self.n_episodes).mean(axis=1)

    def __call__(self, theta, seed=None):
        return float(self.batch(np.asarray(theta)[None], None if seed is None else [seed])[0])


def cartpole_objective(n_episodes=1, seed=None, max_episode_steps=500):
    """A :class:`CartPoleObjective`: the mean return over ``n_episodes`` episodes, seeded."""
    return CartPoleObjective(n_episodes, seed, max_episode_steps)


DPS_METHODS = ("random search", "hill climbing", "CEM", "ES")


def train_cartpole(method, seed=0, max_steps=60_000, eval_episodes=10, progress=None):
    """Train the linear CartPole-v1 policy with one of :data:`DPS_METHODS`, settings of the book.

    Every candidate is evaluated on one episode; the adaptive methods evaluate 20 candidates per
    iteration, and every method runs until ``max_steps`` environment steps are spent:

    - random search: theta ~ U([-1, 1]^5) (logged every 100 samples);
    - hill climbing: 19 neighbours with sigma = 0.5, incumbent re-evaluated (20 evaluations);
    - CEM: n = 20, 20 % elites, sigma_0 = 1, constant extra variance Z = 0.1;
    - ES: 10 antithetic pairs, sigma = 0.5, step alpha = 0.5, returns divided by their std.

    The search starts from theta = 0 (except random search, which has no start).  After every
    iteration the current parameters are evaluated on ``eval_episodes`` separate episodes
    (``eval_objective`` in the history; not counted in ``step``).  ``seed`` is split with
    ``np.random.SeedSequence(seed).spawn(3)`` into independent streams for the method, the
    training episodes and the evaluation episodes.  Returns ``(theta, history)``.
    """
    method_seed, train_seed, eval_seed = np.random.SeedSequence(seed).spawn(3)
    f = cartpole_objective(n_episodes=1, seed=train_seed)
    common = dict(max_steps=max_steps, seed=np.random.default_rng(method_seed), progress=progress,
                  eval_fn=cartpole_objective(n_episodes=eval_episodes, seed=eval_seed))
    theta0 = np.zeros(CARTPOLE_DIM)
    # Each evaluation costs at least one step, so max_steps iterations never bind first.
    if method == "random search":
        # Random search does not adapt, so its batch size only sets how often it is logged.
        return random_search(f, CARTPOLE_DIM, n_samples=max_steps, batch_size=100, **common)
    if method == "hill climbing":
        return hill_climbing(f, theta0, sigma=0.5, n_iterations=max_steps, n_neighbors=19,
                             reevaluate=True, **common)
    if method == "CEM":
        return cem(f, theta0, sigma0=1.0, n_samples=20, elite_frac=0.2, n_iterations=max_steps,
                   extra_noise=0.1, **common)
    if method == "ES":
        return evolution_strategies(f, theta0, sigma=0.5, alpha=0.5, n_samples=20,
                                    n_iterations=max_steps, **common)
    raise ValueError(f"unknown method {method!r}; choose one of {DPS_METHODS}")
