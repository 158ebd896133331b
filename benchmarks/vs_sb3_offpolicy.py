"""Time to a mean evaluation return of -200 on Pendulum-v1: pgcourse's DDPG, TD3 and SAC against
Stable-Baselines3's.

    python benchmarks/vs_sb3_offpolicy.py [--seeds 0 1 2] [--algos pgcourse-ddpg sb3-td3 sb3-ddpg]
    python benchmarks/vs_sb3_offpolicy.py --seeds 20 21 22 23 24 --algos pgcourse-td3 sb3-td3 pgcourse-sac sb3-sac

Every run is evaluated the same way, every 1,000 environment steps: the mean return of 20
fresh episodes of the deterministic policy each time (:class:`pgcourse.history.PolicyEvaluation`);
a run is "solved" at the first evaluation >= -200 and stops there, or gives up at 30,000 steps.
Time is training time only (evaluations excluded), with one torch thread.  Seeds are interleaved
(seed 0 of every algorithm, then seed 1, ...), so a change in the machine's load affects all
algorithms alike.  Prints one line per run, then per algorithm the number solved, the medians
of steps and seconds, and the ratio of each pgcourse algorithm's median time to the median of
its SB3 counterpart (of every SB3 run for DDPG, whose nearest peer is either).  pgcourse runs
with each algorithm's defaults.

SB3 uses the rl-baselines3-zoo hyperparameters for Pendulum-v1 (the same for TD3 and DDPG; SAC's
are the zoo's learning rate of 1e-3 on SB3's defaults), written out here so that nothing is
downloaded.  Needs ``pip install stable-baselines3`` (the ``bench`` extra).
"""

import argparse
import time

import gymnasium as gym
import numpy as np
import torch

import pgcourse  # noqa: F401
from pgcourse import algos
from pgcourse.history import PolicyEvaluation

ENV = "Pendulum-v1"
GOAL = -200.0
MAX_STEPS = 30_000
EVAL_EVERY = 1_000
EVAL_EPISODES = 20

# rl-baselines3-zoo, hyperparams/td3.yml and ddpg.yml, Pendulum-v1
ZOO_PENDULUM = dict(
    gamma=0.98,
    buffer_size=200_000,
    learning_starts=10_000,
    gradient_steps=-1,  # as many gradient steps as environment steps ...
    train_freq=(1, "episode"),  # ... taken at the end of every episode
    learning_rate=1e-3,
    policy_kwargs=dict(net_arch=[400, 300]),
)
ZOO_NOISE_STD = 0.1  # noise_type: normal
# rl-baselines3-zoo, hyperparams/sac.yml, Pendulum-v1: learning_rate 1e-3, the rest SB3's defaults
ZOO_SAC_PENDULUM = dict(learning_rate=1e-3)


def run_pgcourse(algo_name, seed):
    module = algos.get(algo_name)
    config = module.Config(total_steps=MAX_STEPS, eval_every_steps=EVAL_EVERY,
                           eval_episodes=EVAL_EPISODES, stop_return=GOAL, progress=False)
    _, history = module.train(ENV, config, seed=seed)
    solved = history[history["eval_return"] >= GOAL]
    if len(solved) == 0:
        return None, None, history["eval_return"].max()
    row = solved.iloc[0]
    return int(row["step"]), float(row["wall_time"]), float(row["eval_return"])


def run_sb3(algo_name, seed):
    import stable_baselines3 as sb3
    from stable_baselines3.common.noise import NormalActionNoise

    env = gym.make(ENV)
    if algo_name == "sac":  # explores by sampling its own policy
        model = sb3.SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0, **ZOO_SAC_PENDULUM)
    else:
        algo = {"td3": sb3.TD3, "ddpg": sb3.DDPG}[algo_name]
        n_actions = env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(n_actions), ZOO_NOISE_STD * np.ones(n_actions))
        model = algo("MlpPolicy", env, action_noise=noise, seed=seed, device="cpu", verbose=0, **ZOO_PENDULUM)
    evaluator = PolicyEvaluation(ENV, EVAL_EPISODES, seed)  # the same episodes as pgcourse's run

    def policy(obs):  # the deterministic actor, as pgcourse's evaluate expects
        action, _ = model.predict(obs.numpy(), deterministic=True)
        return torch.as_tensor(action)

    wall, steps, best, k = 0.0, 0, -np.inf, 0
    while steps < MAX_STEPS:
        start = time.perf_counter()
        model.learn(EVAL_EVERY, reset_num_timesteps=False)
        wall += time.perf_counter() - start
        steps = model.num_timesteps
        score = evaluator(policy, k)
        k += 1
        best = max(best, score)
        if score >= GOAL:
            return steps, wall, score
    return None, None, best


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=list(range(10)))
    choices = [f"{lib}-{name}" for lib in ("pgcourse", "sb3") for name in ("ddpg", "td3", "sac")]
    p.add_argument("--algos", nargs="+", choices=choices, default=["pgcourse-ddpg", "sb3-td3", "sb3-ddpg"])
    args = p.parse_args()
    torch.set_num_threads(1)
    results = {a: [] for a in args.algos}
    for seed in args.seeds:
        for algo in args.algos:
            library, name = algo.split("-", 1)
            run = run_pgcourse if library == "pgcourse" else run_sb3
            steps, seconds, score = run(name, seed)
            results[algo].append((steps, seconds))
            where = f"solved at {steps} steps, {seconds:.1f} s" if steps else "not solved"
            print(f"{algo:14s} seed {seed}: {where} (eval {score:.1f})", flush=True)

    print(f"\ntime to a mean evaluation return >= {GOAL:.0f} (training time, one torch thread)")
    medians = {}
    for algo, runs in results.items():
        # an unsolved run counts as infinitely slow, so the median is honest about failures
        steps = [s if s else np.inf for s, _ in runs]
        seconds = [t if t else np.inf for _, t in runs]
        medians[algo] = float(np.median(seconds))
        solved = sum(s is not None for s, _ in runs)
        print(f"{algo:14s} solved {solved}/{len(runs)}, median {np.median(steps):.0f} steps, "
              f"{np.median(seconds):.1f} s")
    for ours in [a for a in medians if a.startswith("pgcourse-")]:
        name = ours.removeprefix("pgcourse-")
        peers = [a for a in medians if a.startswith("sb3-") and (a == f"sb3-{name}" or name == "ddpg")]
        for peer in peers:
            print(f"ratio {ours} / {peer}: {medians[ours] / medians[peer]:.3f}")


if __name__ == "__main__":
    main()
