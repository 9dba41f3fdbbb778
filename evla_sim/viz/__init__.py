"""Viewing rollouts in Rerun: :class:`RolloutLogger`, :func:`log_episode_to_rrd` and ``evla-view``.

    from evla_sim.viz import log_episode_to_rrd
    log_episode_to_rrd("ep.rrd", "EVLA/PickPlace-v0", {"lux": 20}, seed=3, options={"config": 3})

then ``evla-view ep.rrd``. Needs the ``viz`` extra (rerun-sdk); importing this package does not
import Rerun (the logger imports it when it is made).
"""

from evla_sim.viz.rerun_log import LoggerConfig, RolloutLogger, log_episode_to_rrd, run_logged_episode

__all__ = ["LoggerConfig", "RolloutLogger", "log_episode_to_rrd", "run_logged_episode"]
