"""How much a critic overestimates on Pendulum-v1: DDPG's critic against the return its policy
earns, and the same for DDPG with each of TD3's three changes alone and for TD3 itself.
Writes ``book/data/overestimation.csv`` (one row per 1,000 environment steps of every run).

At every row of a run, ``probe`` takes ``PROBE_STATES`` transitions (s, a) from the replay buffer
(with its own seeded generator and fresh simulators, drawing nothing from the run's generators)
and records

* ``q_estimate``: the mean of the critic's Q_phi(s, mu_theta(s)) over those states (for TD3, its
  first critic, the one the actor climbs), and
* ``q_true``: the mean of the discounted return sum_t gamma^t r_t that the deterministic policy
  mu_theta really earns from each of them, by running it from that state of the simulator
  (Pendulum is deterministic, so one rollout per state is exact) for ``HORIZON`` steps
  (the rest of the infinite sum is gamma^600 < 0.0025 times the value of the state reached: at
  most 4 in size, since no step costs more than 16.3, and about 0 once the pendulum is held up);
* ``q_estimate_stored`` and ``q_true_stored``: the same at the stored action a, which the behaviour
  policy drew and the current actor did not pick by climbing the current critic (the true value
  takes a first, then follows mu_theta).

The gap at the stored action is the critic's error where the current critic was not maximised
(how far its fit lags behind the returns); the gap at mu_theta(s) minus that one is what the
actor's choice adds.

Every run is deterministic given its seed, and a run with a smaller step budget is a prefix of
the full run, so a reader of the cache can re-run the first rows of one seed of every method and
compare (``check``).

    python benchmarks/overestimation.py [--seeds 5]
"""

import argparse
import dataclasses
import pathlib

import gymnasium as gym
import numpy as np
import pandas as pd
import torch

from pgcourse.algos import td3
from pgcourse.reproduce import check_prefix, record_numerics

OUT = pathlib.Path(__file__).resolve().parents[1] / "book" / "data" / "overestimation.csv"
ENV = "Pendulum-v1"
TOTAL_STEPS = 10_000
PROBE_STATES = 20
HORIZON = 600
OFF = dict(twin_critics=False, target_noise=0.0, policy_delay=1)  # TD3 with its changes off: DDPG
METHODS = {
    "DDPG": OFF,
    "DDPG + clipped double-Q": {**OFF, "twin_critics": True},
    "DDPG + target smoothing": {**OFF, "target_noise": 0.2},
    "DDPG + delayed updates": {**OFF, "policy_delay": 2},
    "TD3": {},
}
COLUMNS = ["step", "mean_return", "q_estimate", "q_true", "q_estimate_stored", "q_true_stored"]


def pendulum_state(obs):
    """The simulator state (theta, theta_dot) of a Pendulum observation (cos theta, sin theta, theta_dot)."""
    return np.array([np.arctan2(obs[1], obs[0]), obs[2]])


def true_values(actor, states, gamma, first_actions=None, horizon=HORIZON):
    """sum_{t < horizon} gamma^t r_t of the deterministic ``actor`` run from each of ``states``
    (Pendulum observations), all at once in one simulator per state; with ``first_actions``, the
    first step takes those actions instead of the actor's."""
    envs = [gym.make(ENV).unwrapped for _ in states]
    obs = np.array(states, dtype=np.float32)
    for env, o in zip(envs, obs):
        env.reset(seed=0)
        env.state = pendulum_state(o)
    values = np.zeros(len(envs))
    for t in range(horizon):
        if t == 0 and first_actions is not None:
            actions = np.asarray(first_actions)
        else:
            with torch.no_grad():
                actions = actor(torch.as_tensor(obs)).numpy()
        steps = [env.step(a) for env, a in zip(envs, actions)]
        obs = np.array([s[0] for s in steps], dtype=np.float32)
        values += gamma ** t * np.array([s[1] for s in steps])
    return values


def make_probe(seed, gamma):
    """The ``probe(actor, critic, buffer)`` of a run: the critic's estimate and the true value, at
    the actor's action and at the stored one, on PROBE_STATES buffer transitions drawn with a
    generator of its own (seeded by ``seed``)."""
    rng = np.random.default_rng([seed, 2018])

    def probe(actor, critic, buffer):
        if len(buffer) == 0:
            return dict.fromkeys(COLUMNS[2:], np.nan)
        index = rng.integers(0, len(buffer), size=PROBE_STATES)
        states, stored = buffer.data["obs"][index], buffer.data["actions"][index]
        with torch.no_grad():
            obs = torch.as_tensor(states)
            q = critic(obs, actor(obs)).mean().item()
            q_stored = critic(obs, torch.as_tensor(stored)).mean().item()
        return {"q_estimate": q, "q_true": float(true_values(actor, states, gamma).mean()),
                "q_estimate_stored": q_stored,
                "q_true_stored": float(true_values(actor, states, gamma, first_actions=stored).mean())}

    return probe


def run(method, seed, total_steps=TOTAL_STEPS):
    """The history of ``method`` for ``seed``, only COLUMNS."""
    config = td3.Config(total_steps=total_steps, progress=False, **METHODS[method])
    config = dataclasses.replace(config, probe=make_probe(seed, config.gamma))
    _, history = td3.train(ENV, config, seed=seed)
    return history.reindex(columns=COLUMNS).assign(method=method, seed=seed)[["method", "seed", *COLUMNS]]


def check(cached, method, seed=0, total_steps=3_000, csv=OUT):
    """Re-run the first ``total_steps`` of ``method``/``seed``; raise if ``cached`` (read from ``csv``)
    disagrees. Returns how it matched (``pgcourse.reproduce.check_prefix``)."""
    columns = [c for c in COLUMNS if c != "q_estimate"] + ["q_estimate"]  # last: the value whose spread counts
    return check_prefix(csv, f"{method} (seed {seed})", run(method, seed, total_steps),
                        cached[cached.method == method], seed, columns, rerun="python benchmarks/overestimation.py", rtol=1e-5, atol=1e-4)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--out", type=pathlib.Path, default=OUT)
    args = parser.parse_args()
    frames = []
    for seed in range(args.seeds):  # seeds outer: a change of load affects every method alike
        for method in METHODS:
            frames.append(run(method, seed))
            print(method, seed, frames[-1].tail(1).to_dict("records"), flush=True)
            pd.concat(frames).to_csv(args.out, index=False)
    record_numerics(args.out)


if __name__ == "__main__":
    main()
