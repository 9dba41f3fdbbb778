"""Viewing rollouts in Rerun: :class:`RolloutLogger`, :func:`log_episode_to_rrd` and ``evla-view``.

    from evla_sim.viz import log_episode_to_rrd
    log_episode_to_rrd("ep.rrd", "EVLA/PickPlace-v0", {"lux": 20}, seed=3, options={"config": 3})

then ``evla-view ep.rrd``. Needs the ``viz`` extra (rerun-sdk); importing this package does not
import Rerun (the logger imports it when it is made), nor MuJoCo: the names below load on first
use, so the ``evla-view`` entry point can choose the GL backend before MuJoCo is imported.
"""

__all__ = ["LoggerConfig", "RolloutLogger", "log_episode_to_rrd", "run_logged_episode"]


def __getattr__(name: str):
    if name in __all__:
        from evla_sim.viz import rerun_log

        return getattr(rerun_log, name)
    raise AttributeError(f"module 'evla_sim.viz' has no attribute {name!r}")
