"""Small environments from the lectures, registered with gymnasium on import.

========================================  =========================================  ============
id                                        class                                      time limit
========================================  =========================================  ============
``pgcourse/Chain-v0``                     :class:`pgcourse.envs.chain.ChainEnv`      100 steps
``pgcourse/AliasedGridworld-v0``          :class:`~.gridworld.AliasedGridworldEnv`   100 steps
``pgcourse/RockPaperScissors-v0``         :class:`~.rps.RockPaperScissorsEnv`        100 rounds
``pgcourse/PointMass-v0``                 :class:`~.pointmass.PointMassEnv`          100 steps
========================================  =========================================  ============

Use them like any gymnasium environment::

    import gymnasium as gym
    import pgcourse  # registers the ids

    env = gym.make("pgcourse/AliasedGridworld-v0", render_mode="ansi")
    obs, info = env.reset(seed=0)

The time limits are added by ``gymnasium.make`` (a ``TimeLimit`` wrapper that *truncates* the
episode); pass ``max_episode_steps=...`` to ``gymnasium.make`` to change them. Entry points are
strings, so each module is imported only when its environment is first made.
"""

import gymnasium

from pgcourse.envs.gridworld import AliasedGridworldEnv
from pgcourse.envs.rps import RockPaperScissorsEnv

_ENVIRONMENTS = {
    "pgcourse/Chain-v0": ("pgcourse.envs.chain:ChainEnv", 100),
    "pgcourse/AliasedGridworld-v0": ("pgcourse.envs.gridworld:AliasedGridworldEnv", 100),
    "pgcourse/RockPaperScissors-v0": ("pgcourse.envs.rps:RockPaperScissorsEnv", 100),
    # differentiable: its dynamics are also the torch function pointmass.model_step (Chapter 9)
    "pgcourse/PointMass-v0": ("pgcourse.envs.pointmass:PointMassEnv", 100),
}

for _env_id, (_entry_point, _max_steps) in _ENVIRONMENTS.items():
    # Re-importing (e.g. importlib.reload) must not register twice: gymnasium would warn.
    if _env_id not in gymnasium.registry:
        gymnasium.register(id=_env_id, entry_point=_entry_point, max_episode_steps=_max_steps)

ENV_IDS = tuple(_ENVIRONMENTS)


def __getattr__(name):
    # ChainEnv lives in its own module; import it only when asked for.
    if name == "ChainEnv":
        from pgcourse.envs.chain import ChainEnv

        return ChainEnv
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["AliasedGridworldEnv", "RockPaperScissorsEnv", "ChainEnv", "ENV_IDS"]
