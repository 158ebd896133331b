"""Learning curves on CartPole-v1: REINFORCE without and with baselines, over 10 seeds.

All four methods take one Adam step (lr 0.01) per batch of 4 whole episodes and differ only
in the weights psi_t: plain REINFORCE (Algorithm 2, G_t), REINFORCE with normalised returns
(Algorithm 4), vanilla policy gradient with a fitted state-value baseline and normalised
advantages, A_t = G_t - V_phi(s_t) (Algorithm 5, ``vpg`` with ``lam=None``), and ``vpg`` with its
defaults (generalised advantage estimates, lam = 0.95). Small batches make the estimates noisy,
which is where baselines matter. Writes ``benchmarks/reinforce_vs_vpg.csv`` (method, seed,
step, mean_return, wall_time), which Chapter 4 plots after checking seed 0 against a live run
(``check``).

    python benchmarks/reinforce_vs_vpg.py [--seeds 10] [--steps 60000]
"""

import pathlib

import learning_curves

from pgcourse.algos import reinforce, vpg

BATCH = dict(episodes_per_batch=4, num_envs=4, lr=0.01)
METHODS = {
    "REINFORCE, G_t (Alg. 2)": (reinforce, dict(estimator="reward_to_go", **BATCH)),
    "REINFORCE, normalised G_t (Alg. 4)": (reinforce, dict(estimator="reward_to_go", normalize=True, **BATCH)),
    "VPG, G_t - V(s_t) (Alg. 5)": (vpg, dict(lam=None, **BATCH)),
    "VPG defaults (GAE, lam=0.95)": (vpg, dict(**BATCH)),
}
OUT = pathlib.Path(__file__).with_suffix(".csv")
STEPS = 60_000


def main():
    learning_curves.run(METHODS, OUT, __doc__.splitlines()[0], default_steps=STEPS)


def check(seed=0):
    """Re-run ``seed`` of every method and compare with the CSV (raises if it is out of date)."""
    return learning_curves.check(METHODS, OUT, STEPS, seed)


if __name__ == "__main__":
    main()
