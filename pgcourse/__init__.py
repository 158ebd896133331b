"""pgcourse: the reference package of the policy-gradient course."""

__version__ = "0.1.0"

# Importing the package registers the course environments (pgcourse/Chain-v0, ...) with gymnasium.
import pgcourse.envs  # noqa: E402,F401
from pgcourse.docs import pseudocode  # noqa: E402,F401
