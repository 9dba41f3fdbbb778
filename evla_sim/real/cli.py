"""evla-real: run a policy on the real SO100 with its wrist DAVIS346, as evla-bench runs it in the sim.

Usage::

    evla-real --policy adapter_200lux --port /dev/ttyACM0 --robot-id my_follower --dry-run
    evla-real --policy adapter_200lux --port /dev/ttyACM0 --robot-id my_follower --max-steps 900
    evla-real --checkpoint policies/checkpoints/image_only --port /dev/ttyACM0 --dry-run
    evla-real --policy image_only --replay episode.aedat4 --fake-arm --dry-run   # no hardware at all

The policy is a recipe (a name in ``policies/`` or a recipe ``.json``, as ``evla-bench`` takes) or
a checkpoint folder of an E-VLA policy. It runs through the same rollout loop and event-frame
builder as in the sim, one action per control step at 30 Hz, paced by the camera's clock.

``--dry-run`` reads the arm and the camera and prints, at every step, the action the policy chose
and what would be sent after ``max_relative_target`` clipping; nothing is written to the servos
(their torque is left as it is). Without it the arm moves: keep a hand on the power switch.
``max_relative_target`` (default 10 degrees per step) is always on unless ``--no-motion-limit``.
Ctrl-C, the end of ``--max-steps``, a dropped camera stream or any error release the arm
(torque off).

``evla-real lerobot-record ...`` and ``evla-real lerobot-teleoperate ...`` run LeRobot's own
tools with the DAVIS346 camera type (``davis346``, :mod:`evla_sim.real.lerobot_camera`)
registered, e.g. ``--robot.cameras='{wrist: {type: davis346, output: aps}}'``; every other
argument is LeRobot's.

``--replay FILE.aedat4`` uses a recording instead of the live camera (``--replay-speed fast``:
as fast as the loop runs); ``--fake-arm`` simulated servos instead of the arm (LeRobot's own
follower code still runs). Exit status: 0 done, 1 the camera stream dropped, 2 bad arguments or a
device missing, 130 interrupted; 1 also when the arm stops answering mid-episode.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    from evla_sim.real.arm import DEFAULT_MAX_RELATIVE_TARGET, DEFAULT_ROBOT_ID

    p = argparse.ArgumentParser(
        prog="evla-real", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--policy", help="policy recipe: a name in policies/ or a recipe .json file")
    which.add_argument("--checkpoint", help="an E-VLA checkpoint folder (evla-train's output)")
    p.add_argument("--port", default=None, help="the follower's serial port (lerobot-find-port tells which)")
    p.add_argument("--robot-id", default=DEFAULT_ROBOT_ID, help="the follower's calibration name")
    p.add_argument("--calibration-dir", default=None, help="where lerobot-calibrate saved the calibration")
    p.add_argument(
        "--max-relative-target",
        type=float,
        default=DEFAULT_MAX_RELATIVE_TARGET,
        help="largest target change per step (degrees; gripper percent)",
    )
    p.add_argument("--no-motion-limit", action="store_true", help="turn max_relative_target off (explicit consent)")
    p.add_argument("--camera-serial", default=None, help="the DAVIS346's serial number (default: the only one)")
    p.add_argument("--exposure-s", type=float, default=0.010, help="APS exposure of the live camera (s)")
    p.add_argument("--camera-biases", default=None, help="a DAVIS346 bias file (JSON; see docs/real_robot.md)")
    p.add_argument("--replay", default=None, help="an AEDAT4 recording in place of the live camera")
    p.add_argument("--replay-speed", choices=["recorded", "fast"], default="recorded")
    p.add_argument("--fake-arm", action="store_true", help="simulated servos instead of the arm (no hardware)")
    p.add_argument("--task", default="", help="the language instruction given to the policy")
    p.add_argument("--max-steps", type=int, default=None, help="stop after this many control steps (30 Hz)")
    p.add_argument("--dry-run", action="store_true", help="print the actions instead of sending them")
    p.add_argument("--quiet", action="store_true", help="no per-step lines (without --dry-run)")
    return p


class StepCounter:
    """Counts the control steps (for the closing line, however the episode ends)."""

    steps = 0

    def on_reset(self, step) -> None:
        self.steps = 0

    def on_action(self, step, action) -> None:
        pass

    def on_step(self, step) -> None:
        self.steps = step.index

    def on_end(self, outcome) -> None:
        pass


class ActionPrinter:
    """Prints each step's chosen action and what was (or, in a dry run, would be) sent."""

    def __init__(self, dry_run: bool):
        self.verb = "would send" if dry_run else "sent"

    def on_reset(self, step) -> None:
        print(
            f"reset: state {_fmt(step.obs['state'])}",
        )

    def on_action(self, step, action) -> None:
        pass

    def on_step(self, step) -> None:
        sent = step.info.get("sent_action")
        print(
            f"step {step.index:4d} t={step.info['t_us'] / 1e3:8.1f} ms  action {_fmt(step.action)}  "
            f"{self.verb} {_fmt(sent)}  events {step.info['n_events']}",
            flush=True,
        )

    def on_end(self, outcome) -> None:
        pass


class _NoClipWarnings(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "had to be clamped" not in str(record.msg)


def _fmt(values) -> str:
    return "[" + " ".join(f"{float(v):7.2f}" for v in values) + "]"


def _checkpoint_policy(env, checkpoint: str):
    import json

    from evla_sim.events import EventFrameSpec
    from evla_sim.policies.evla.rollout_policy import make_evla_policy

    config = Path(checkpoint) / "config.json"
    if not config.is_file():
        raise ValueError(f"{checkpoint!r} is not an E-VLA checkpoint folder (no config.json)")
    raw = json.loads(config.read_text()).get("event_frame")
    spec = None if raw is None else EventFrameSpec.from_dict(raw)
    return make_evla_policy(env, event_frame=spec, checkpoint=str(checkpoint))


def build_policy(args, env):
    """The policy named by ``--policy`` (a recipe) or ``--checkpoint``, for ``env``."""
    if args.checkpoint is not None:
        return _checkpoint_policy(env, args.checkpoint)
    from evla_sim.policies.recipes import load_recipe, make_policy

    recipe = load_recipe(args.policy)
    if recipe.kind == "scripted":
        raise ValueError(
            f"policy recipe {recipe.name!r} is the scripted expert, which reads the simulator's object "
            f"state; it cannot drive the real arm (use a learned policy's recipe or --checkpoint)"
        )
    return make_policy(recipe, env)


def build_env(args):
    """The real env of the arguments (arm, camera source)."""
    from evla_sim.real.arm import ArmConfig, So100Arm, make_so100_follower
    from evla_sim.real.camera import Aedat4Replay, Davis346Live
    from evla_sim.real.env import RealSo100Env

    if args.port is None and not args.fake_arm:
        raise ValueError("--port is required (the follower's serial port; `lerobot-find-port` tells which)")
    if args.max_steps is not None and args.max_steps < 1:
        raise ValueError(f"--max-steps must be >= 1; got {args.max_steps}")
    if not 0 < args.exposure_s <= 1.0:  # NaN fails too; checked with --replay as well, which ignores it
        raise ValueError(f"--exposure-s must be in (0, 1] seconds; got {args.exposure_s!r}")
    if getattr(args, "camera_biases", None) is not None:
        from evla_sim.real.camera import load_biases

        load_biases(args.camera_biases)  # a bad file is named before the arm or a replay opens
    calibration_dir = args.calibration_dir
    if args.fake_arm and calibration_dir is None:
        import tempfile

        calibration_dir = tempfile.mkdtemp(prefix="evla-fake-arm-")  # keep LeRobot's folder untouched
    config = ArmConfig(
        port=args.port or "/dev/evla-fake-arm",
        robot_id=args.robot_id,
        calibration_dir=calibration_dir,
        max_relative_target=None if args.no_motion_limit else args.max_relative_target,
        allow_unlimited_motion=args.no_motion_limit,
    )
    if args.fake_arm:
        from evla_sim.real.fake_bus import make_fake_follower

        robot = make_fake_follower(config)
    else:
        robot = make_so100_follower(config)
    arm = So100Arm(config, robot, dry_run=args.dry_run)
    if args.replay is not None:
        camera = Aedat4Replay(args.replay, realtime=args.replay_speed == "recorded")
    else:
        camera = Davis346Live(
            serial=args.camera_serial, exposure_s=args.exposure_s, bias_file=getattr(args, "camera_biases", None)
        )
    return RealSo100Env(arm, camera, task=args.task, max_episode_steps=args.max_steps)


LEROBOT_TOOLS = {
    "lerobot-record": "lerobot.scripts.lerobot_record",
    "lerobot-teleoperate": "lerobot.scripts.lerobot_teleoperate",
}
"""LeRobot command-line tools ``evla-real`` runs with the DAVIS346 camera registered."""


def run_lerobot_tool(tool: str, argv: list[str]) -> int:
    """Run LeRobot's ``tool`` (a key of :data:`LEROBOT_TOOLS`) on ``argv`` with the ``davis346``
    camera type registered (LeRobot finds plugins only in ``lerobot_camera_*`` distributions)."""
    import importlib

    import evla_sim.real.lerobot_camera  # noqa: F401  (registers the camera type)

    module = importlib.import_module(LEROBOT_TOOLS[tool])
    saved = sys.argv
    sys.argv = [tool, *argv]  # LeRobot's tools parse sys.argv themselves
    try:
        module.main()
    finally:
        sys.argv = saved
    return 0


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] and argv[0] in LEROBOT_TOOLS:
        return run_lerobot_tool(argv[0], argv[1:])
    args = _parser().parse_args(argv)
    # LeRobot logs every max_relative_target clip on the root logger; the step lines show them
    logging.getLogger().addFilter(_NoClipWarnings())

    from evla_sim.real.arm import RealDeviceError
    from evla_sim.real.camera import CameraNotFoundError, CameraStreamError
    from evla_sim.rollout import run_episode

    env = None
    try:
        env = build_env(args)
        policy = build_policy(args, env)
    except (ValueError, ImportError, RealDeviceError, CameraNotFoundError) as err:
        print(f"evla-real: error: {err}", file=sys.stderr)
        if env is not None:
            env.close()
        return 2
    counter = StepCounter()
    observers = [counter] + ([] if (args.quiet and not args.dry_run) else [ActionPrinter(args.dry_run)])
    start = time.perf_counter()
    status, end = 0, None
    try:
        end = run_episode(env, policy, observers=observers).end
    except KeyboardInterrupt:
        print("\nevla-real: interrupted; the arm was released (torque off).", file=sys.stderr)
        status = 130
    except CameraStreamError as err:
        if args.replay is not None and "ended" in str(err):
            end = "the replay ended"
        else:
            print(f"evla-real: the camera stream dropped: {err}; the arm was released (torque off).", file=sys.stderr)
            status = 1
    except (RealDeviceError, CameraNotFoundError) as err:
        print(f"evla-real: error: {err}", file=sys.stderr)
        status = 2
    except ConnectionError as err:  # LeRobot's bus: a servo stopped answering mid-episode
        print(
            f"evla-real: the arm stopped answering ({str(err).strip()}); if its torque is still on, "
            f"switch the arm's power off",
            file=sys.stderr,
        )
        status = 1
    finally:
        env.close()
    if end is not None:
        wall = time.perf_counter() - start
        rate = counter.steps / wall if wall > 0 else float("inf")
        print(f"evla-real: {counter.steps} steps in {wall:.1f} s ({rate:.1f} Hz); ended: {end}; arm released")
    return status


if __name__ == "__main__":
    sys.exit(main())
