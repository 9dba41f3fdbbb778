"""The real-robot driver: LeRobot's SO100 follower and a wrist DAVIS346 (dv-processing) behind
the sim envs' observation and action interface, so that a policy runs on the arm unchanged.

* :mod:`~evla_sim.real.aedat4`: AEDAT4 files both ways (a sim episode out, a recording in);
* :mod:`~evla_sim.real.camera`: event-camera sources (live DAVIS346, AEDAT4 replay);
* :mod:`~evla_sim.real.arm`: the follower arm with the driver's safety rules;
* :mod:`~evla_sim.real.env`: :class:`~evla_sim.real.env.RealSo100Env`, the Gymnasium env;
* :mod:`~evla_sim.real.teleop`: the SO100 leader arm as a policy (teleoperated demonstrations);
* :mod:`~evla_sim.real.fake_bus`: simulated STS3215 servos on a simulated serial line under
  LeRobot's real follower and leader (tests, ``evla-real --fake-arm``);
* :mod:`~evla_sim.real.lerobot_camera`: the DAVIS346 as a LeRobot camera plugin;
* :mod:`~evla_sim.real.cli`: ``evla-real``.

Needs the ``real`` extra (``pip install 'evla-sim[real]'``: LeRobot's feetech driver and
dv-processing), imported only when a device or file is opened.
"""


def __getattr__(name: str):
    # LeRobot's make_cameras_from_configs looks the camera class up in the package above its
    # config's module (lerobot.utils.import_utils.make_device_from_device_class)
    if name == "Davis346Camera":
        from evla_sim.real.lerobot_camera import Davis346Camera

        return Davis346Camera
    raise AttributeError(f"module 'evla_sim.real' has no attribute {name!r}")
