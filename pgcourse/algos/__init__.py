"""Reference algorithms, one module each, all of one shape.

Every module defines a ``Config`` dataclass of documented defaults (a
:class:`pgcourse.algos.run.RunConfig`, so ``total_steps``, ``eval_every_steps``,
``eval_episodes``, ``stop_return`` and ``progress`` are always there) and
``train(env_id, config=Config(), seed=0) -> (policy, history)``, where ``history`` is a
pandas DataFrame with one row per iteration (``iteration``, ``step``, ``mean_return``,
``wall_time``, losses and diagnostics, ``eval_return`` where evaluated).  The set-up, the loop's
bookkeeping and the clean-up are :class:`pgcourse.algos.run.Run`'s; what the on-policy methods
share is in :mod:`pgcourse.algos.onpolicy`, what the off-policy ones share in
:mod:`pgcourse.algos.offpolicy`.  ``ALGORITHMS`` maps the names the command line
accepts to those modules.
"""

import importlib

# name -> module path; modules are imported on demand so that `import pgcourse` stays light.
_MODULES = {
    "reinforce": "pgcourse.algos.reinforce",
    "vpg": "pgcourse.algos.vpg",
    "a2c": "pgcourse.algos.a2c",
    "trpo": "pgcourse.algos.trpo",
    "ppo": "pgcourse.algos.ppo",
    "ddpg": "pgcourse.algos.ddpg",
    "svg0": "pgcourse.algos.svg0",
    "svg1": "pgcourse.algos.svg1",
    "svginf": "pgcourse.algos.svginf",
    "td3": "pgcourse.algos.td3",
    "sac": "pgcourse.algos.sac",
}


def get(name):
    """Return the algorithm module called ``name`` (e.g. ``"vpg"``)."""
    if name not in _MODULES:
        known = ", ".join(sorted(_MODULES)) or "none yet"
        raise ValueError(f"unknown algorithm {name!r}; known algorithms: {known}")
    return importlib.import_module(_MODULES[name])


ALGORITHMS = tuple(_MODULES)
