"""The simulated DAVIS346 event camera (APS frames + DVS events), pure numpy/numba, no MuJoCo."""

from evla_sim.sensors.aps import ApsFrame
from evla_sim.sensors.config import ApsConfig, Davis346Config, DvsConfig
from evla_sim.sensors.davis import Davis346, SensorReading

__all__ = ["ApsConfig", "ApsFrame", "Davis346", "Davis346Config", "DvsConfig", "SensorReading"]
