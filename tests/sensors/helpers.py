"""Small builders shared by the sensor tests."""

import dataclasses

import numpy as np

from evla_sim.sensors import ApsConfig, Davis346, Davis346Config, DvsConfig

H, W = 260, 346


def camera(seed=0, bayer=False, aps=None, dvs=None, **kwargs) -> Davis346:
    config = Davis346Config(bayer=bayer, aps=aps or ApsConfig(), dvs=dvs or DvsConfig(), **kwargs)
    return Davis346(config, rng=np.random.default_rng(seed))


def quiet_dvs(**changes) -> DvsConfig:
    """DVS without noise or mismatch, so event counts are exact."""
    return dataclasses.replace(DvsConfig(noise=False, threshold_sigma=0.0), **changes)


def quiet_aps(**changes) -> ApsConfig:
    """APS without temporal or fixed-pattern noise."""
    return dataclasses.replace(ApsConfig(noise=False, fixed_pattern_noise=False), **changes)
