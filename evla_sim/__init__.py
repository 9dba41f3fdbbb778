"""evla-sim: a simulation benchmark for event-augmented VLA robot policies.

Importing the package registers the EVLA/* Gymnasium ids (without importing MuJoCo).
"""

from evla_sim import envs as _envs  # noqa: F401  (registers EVLA/*)

__version__ = "0.1.0"
