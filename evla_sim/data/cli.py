"""evla-record: record scripted-expert demonstrations as a LeRobot dataset (v3.0).

Usage::

    evla-record --out data/demos                      # the paper's mix, all three tasks (~720 episodes)
    evla-record --out data/pp --task EVLA/PickPlace-v0 --episodes-per-lux 10 --recovery 4
    evla-record --out data/pp --task EVLA/PickPlace-v0 --episodes-per-lux 10 --recovery 4 --resume
    evla-record --out data/dark --lux 20 --episodes-per-lux 6 --recovery 0   # any lux levels
    evla-record --out data/demos --plan               # print the plan, record nothing
    evla-record --out data/mk --expert markovian      # the Markovian expert (an oracle for DAgger)
    evla-record --out data/dagger1 --expert markovian --dagger-policy image_only_200lux \
        --max-episode-steps 600 --seed 1              # DAgger: the policy acts, the expert labels
    evla-record export-aedat4 --dataset data/demos --episode 0 --out ep0.aedat4
    evla-record attach-events --dataset data/demos_edited --source data/demos
    evla-record --real --port /dev/ttyACM0 --leader-port /dev/ttyACM1 --out data/real \\
        --instruction "Pick up the red cube and place it in the cup." --episodes 10

The paper's mix: for each task, demonstrations at 200, 100, 75 and 40 lux, half from the home
arm pose and half from a random pose, plus 20 recovery episodes from random poses at 200 lux.
Failed expert attempts are not saved (they are counted, logged in ``meta/evla_sim/episodes.jsonl``
and retried with a new seed). ``--action-noise-deg`` records DART episodes (:mod:`evla_sim.data.dart`);
``--dagger-policy`` DAgger episodes, every one kept (:mod:`evla_sim.data.dagger`). A killed recording loses at most the episode in progress;
``--resume`` continues it, or appends the new slots of a larger plan.

``--real`` records teleoperated demonstrations on the real SO100 (a leader arm drives the
follower, the wrist DAVIS346 films) in exactly this dataset format; see
:mod:`evla_sim.data.real_recorder` and the ``evla_sim.real`` driver.

``export-aedat4`` writes one recorded episode's raw events and APS frames to an AEDAT4 file
(iniVation's DV format, through dv-processing: the ``real`` extra); see
:mod:`evla_sim.data.aedat4_export`.

``attach-events`` gives a dataset that ``lerobot-edit-dataset`` wrote from evla-sim datasets
(``delete_episodes``, ``split``, ``merge``: they copy neither the raw events nor
``meta/evla_sim/``) those files back; see :mod:`evla_sim.data.attach_events`.

Read the dataset with LeRobot (``LeRobotDataset(repo_id, root=OUT)``) and the raw events with
``evla_sim.data.EventStore(OUT)``. Exit status: 0 done, 1 some episode slots given up (every
expert attempt failed), 2 bad arguments or output folder, 130 interrupted.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections import Counter
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    from evla_sim.data.plan import PAPER_LUX, PAPER_RECOVERY_EPISODES, PAPER_RECOVERY_LUX
    from evla_sim.events import REPRESENTATIONS
    from evla_sim.experts.build import EXPERT_KINDS

    p = argparse.ArgumentParser(
        prog="evla-record", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--out", required=True, help="dataset folder (new or empty, or an existing one with --resume)")
    p.add_argument("--repo-id", default="evla-sim/demos", help="LeRobot repo id stored in the dataset")
    p.add_argument("--task", nargs="+", default=None, help="task ids (default: all EVLA/* tasks)")
    p.add_argument("--lux", nargs="+", type=float, default=list(PAPER_LUX), help="lux levels of the demonstrations")
    p.add_argument(
        "--episodes-per-lux",
        type=int,
        default=None,
        help="demonstrations per task and lux level, half from home, half from random poses "
        "(default: the paper's counts, Pick-Place 72, Sorting 56, Stacking 37)",
    )
    p.add_argument(
        "--recovery", type=int, default=PAPER_RECOVERY_EPISODES, help="recovery episodes (random arm pose) per task"
    )
    p.add_argument("--recovery-lux", type=float, default=PAPER_RECOVERY_LUX)
    p.add_argument("--max-attempts", type=int, default=3, help="expert attempts per episode slot (new seed each)")
    p.add_argument(
        "--max-episode-steps", type=int, default=None, help="override the tasks' time limits (control steps at 30 Hz)"
    )
    p.add_argument(
        "--action-noise-deg",
        type=float,
        default=0.0,
        help="DART noise injection: the env executes the expert's arm targets plus Gaussian noise of this "
        "standard deviation (degrees), the dataset stores the expert's own actions (default 0: none)",
    )
    p.add_argument(
        "--expert",
        default="timed",
        choices=list(EXPERT_KINDS),
        help="the scripted expert: 'timed' (minimum-jerk plan, the default), 'markovian' (every action a "
        "function of the state) or 'markovian_settled' (the same, closing and opening the jaw only with the arm at rest)",
    )
    p.add_argument(
        "--dagger-policy",
        default=None,
        help="DAgger: this policy recipe (name or file) drives the arm and the Markovian expert (--expert "
        "markovian) labels every visited state; episodes are kept whether or not the policy succeeds (cut them "
        "with --max-episode-steps)",
    )
    p.add_argument(
        "--dagger-beta",
        type=float,
        default=0.0,
        help="with --dagger-policy: the probability that a step executes the expert's action instead (default 0)",
    )
    p.add_argument(
        "--action-noise-correlation-s",
        type=float,
        default=0.0,
        help="correlation time of the DART noise (s): 0 (default) draws it afresh every control step, > 0 "
        "makes it an Ornstein-Uhlenbeck process whose offset carries the arm off the expert's path",
    )
    p.add_argument(
        "--width",
        type=int,
        default=346,
        help="frame width in pixels (default: the DAVIS346's 346; a policy trained by lerobot-train reads "
        "the frames at the recorded size, e.g. 128 x 96 for --policy.type=evla)",
    )
    p.add_argument("--height", type=int, default=260, help="frame height in pixels (default: the DAVIS346's 260)")
    p.add_argument("--exposure-s", type=float, default=0.010, help="APS exposure (s)")
    p.add_argument("--no-bayer", action="store_true", help="monochrome sensor (default: RGGB colour, as in the paper)")
    p.add_argument("--device-seed", type=int, default=346, help="the simulated camera unit")
    p.add_argument("--event-window", default="recent_count", choices=["recent_count", "fixed_count", "fixed_duration"])
    p.add_argument("--event-window-size", type=int, default=2000, help="events, or microseconds for fixed_duration")
    p.add_argument("--representation", default="count", choices=list(REPRESENTATIONS))
    p.add_argument(
        "--image-writer-threads",
        type=int,
        default=2,
        help="threads writing frame PNGs while the env steps (0: in the recording thread)",
    )
    p.add_argument("--seed", type=int, default=0, help="base seed mixed into every episode's seed")
    p.add_argument("--resume", action="store_true", help="append to the dataset at --out")
    p.add_argument("--plan", action="store_true", help="print the episode plan and exit")
    p.add_argument("--json", default=None, help="write the recording report (counts, frames/s, sizes) here")
    p.add_argument("--no-progress", action="store_true")
    real = p.add_argument_group(
        "real robot (--real): teleoperated demonstrations with a leader arm, in the same dataset format"
    )
    real.add_argument("--real", action="store_true", help="record the real SO100 and DAVIS346, driven by a leader arm")
    real.add_argument("--instruction", default=None, help="the episodes' language instruction (required with --real)")
    real.add_argument("--episodes", type=int, default=1, help="real episodes to record")
    real.add_argument("--episode-time-s", type=float, default=30.0, help="length of a real episode (s)")
    real.add_argument("--port", default=None, help="the follower's serial port")
    real.add_argument("--leader-port", default=None, help="the leader arm's serial port")
    real.add_argument("--robot-id", default="evla_follower", help="the follower's calibration name")
    real.add_argument("--leader-id", default="evla_leader", help="the leader's calibration name")
    real.add_argument("--calibration-dir", default=None, help="where lerobot-calibrate saved both calibrations")
    real.add_argument("--max-relative-target", type=float, default=10.0, help="per-step target limit (degrees)")
    real.add_argument("--no-motion-limit", action="store_true", help="turn max_relative_target off (explicit consent)")
    real.add_argument("--camera-serial", default=None, help="the DAVIS346's serial number")
    real.add_argument("--camera-biases", default=None, help="a DAVIS346 bias file (JSON)")
    real.add_argument("--replay", default=None, help="an AEDAT4 recording in place of the live camera")
    real.add_argument("--fake-arms", action="store_true", help="simulated follower and leader servos (no hardware)")
    return p


def _record_real(args) -> int:
    """``evla-record --real``: exit 0 done, 2 bad arguments or a device missing, 130 interrupted."""
    from evla_sim.data.real_recorder import RealRecorder
    from evla_sim.data.recorder import RecordingError
    from evla_sim.data.settings import RecordingSettings
    from evla_sim.data.writer import quiet_lerobot_output
    from evla_sim.events import EventFrameSpec
    from evla_sim.real.arm import RealDeviceError
    from evla_sim.real.camera import CameraNotFoundError
    from evla_sim.real.cli import build_env
    from evla_sim.real.teleop import LeaderArmPolicy, LeaderConfig, make_so100_leader
    from evla_sim.robot import CONTROL_HZ

    quiet_lerobot_output()
    env = leader = None
    try:
        if not args.instruction:
            raise ValueError("--real needs --instruction (the language instruction stored with every frame)")
        if args.episodes < 1 or not args.episode_time_s > 0:
            raise ValueError(
                f"--episodes must be >= 1 and --episode-time-s > 0; got {args.episodes}, {args.episode_time_s}"
            )
        steps = max(1, round(args.episode_time_s * CONTROL_HZ))
        env_args = argparse.Namespace(**vars(args))
        env_args.__dict__.update(
            fake_arm=args.fake_arms, dry_run=False, replay_speed="recorded", task=args.instruction, max_steps=steps
        )
        env = build_env(env_args)
        leader_config = LeaderConfig(
            port=args.leader_port or ("/dev/evla-fake-leader" if args.fake_arms else ""),
            leader_id=args.leader_id,
            calibration_dir=env.arm.config.calibration_dir if args.fake_arms else args.calibration_dir,
        )
        if args.fake_arms:
            from evla_sim.real.fake_bus import make_fake_leader

            teleop = make_fake_leader(leader_config)
        else:
            teleop = make_so100_leader(leader_config)
        leader = LeaderArmPolicy(leader_config, teleop)
        leader.connect()
        cam = env.sensor_config
        settings = RecordingSettings(
            width=cam.width,
            height=cam.height,
            exposure_s=cam.exposure_s,
            bayer=cam.bayer,
            event_frame=EventFrameSpec(
                window=args.event_window, window_size=args.event_window_size, representation=args.representation
            ),
            max_episode_steps=steps,
        )
        recorder = RealRecorder(
            Path(args.out), env, leader, settings, repo_id=args.repo_id, resume=args.resume,
            image_writer_threads=args.image_writer_threads,
        )  # fmt: skip
    except (ValueError, ImportError, RecordingError, RealDeviceError, CameraNotFoundError) as err:
        print(f"evla-record: error: {err}", file=sys.stderr)
        for device in (leader, env):
            if device is not None:
                device.close()
        return 2
    try:
        report = recorder.record_episodes(args.episodes, progress=not args.no_progress)
    except KeyboardInterrupt:
        print("\nevla-record: interrupted; the episode in progress was dropped, the arm released.", file=sys.stderr)
        return 130
    finally:
        leader.close()
        env.close()
    print(report.format())
    return 0


def _export_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="evla-record export-aedat4",
        description="Write one recorded episode's raw events and APS frames to an AEDAT4 file.",
    )
    p.add_argument("--dataset", required=True, help="an evla-record dataset folder")
    p.add_argument("--episode", type=int, required=True, help="episode index")
    p.add_argument("--out", required=True, help="the new .aedat4 file")
    return p


def export_aedat4_main(argv: list[str]) -> int:
    """``evla-record export-aedat4``: exit 0 done, 2 bad arguments, a missing dataset or extra."""
    args = _export_parser().parse_args(argv)
    from evla_sim.data.aedat4_export import export_episode_aedat4
    from evla_sim.data.writer import quiet_lerobot_output

    quiet_lerobot_output()
    try:
        summary = export_episode_aedat4(Path(args.dataset), args.episode, Path(args.out))
    except (ValueError, ImportError, FileNotFoundError) as err:  # RecordingError is a ValueError
        print(f"evla-record export-aedat4: error: {err}", file=sys.stderr)
        return 2
    print(summary.format())
    return 0


def _attach_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="evla-record attach-events",
        description="Give a dataset that LeRobot's edit tools wrote (lerobot-edit-dataset delete_episodes, split, "
        "merge) the raw events and evla-sim metadata of the evla-sim dataset(s) it was made from.",
    )
    p.add_argument("--dataset", required=True, help="the dataset lerobot-edit-dataset wrote")
    p.add_argument("--source", required=True, nargs="+", help="the evla-sim dataset(s) it was made from")
    return p


def attach_events_main(argv: list[str]) -> int:
    """``evla-record attach-events``: exit 0 done, 2 bad arguments or datasets."""
    args = _attach_parser().parse_args(argv)
    from evla_sim.data.attach_events import attach_events
    from evla_sim.data.integrity import DatasetError

    try:
        n = attach_events(Path(args.dataset), [Path(s) for s in args.source])
    except DatasetError as err:
        print(f"evla-record attach-events: error: {err}", file=sys.stderr)
        return 2
    print(f"attached the raw events and evla-sim metadata of {n} episodes to {args.dataset}")
    return 0


def main(argv: list[str] | None = None) -> int:
    os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports MuJoCo
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["export-aedat4"]:
        return export_aedat4_main(argv[1:])
    if argv[:1] == ["attach-events"]:
        return attach_events_main(argv[1:])
    args = _parser().parse_args(argv)
    if args.real:
        return _record_real(args)

    from evla_sim.data.plan import paper_mix
    from evla_sim.data.recorder import Recorder, RecordingError
    from evla_sim.data.settings import RecordingSettings
    from evla_sim.data.writer import quiet_lerobot_output
    from evla_sim.envs import registered_ids
    from evla_sim.events import EventFrameSpec

    known = registered_ids()
    tasks = args.task or list(known)
    bad = [t for t in tasks if t not in known]
    try:
        if bad:
            raise ValueError(f"unknown task(s) {bad}; known: {', '.join(known)}")
        slots = paper_mix(tasks, tuple(args.lux), args.episodes_per_lux, args.recovery, args.recovery_lux)
        if not slots:
            raise ValueError(
                f"the plan has no episodes (--episodes-per-lux {args.episodes_per_lux}, --recovery {args.recovery}): "
                "nothing to record"
            )
        settings = RecordingSettings(
            width=args.width,
            height=args.height,
            exposure_s=args.exposure_s,
            bayer=not args.no_bayer,
            device_seed=args.device_seed,
            event_frame=EventFrameSpec(
                window=args.event_window, window_size=args.event_window_size, representation=args.representation
            ),
            base_seed=args.seed,
            max_attempts=args.max_attempts,
            max_episode_steps=args.max_episode_steps,
            action_noise_deg=args.action_noise_deg,
            action_noise_correlation_s=args.action_noise_correlation_s,
            expert=args.expert,
            dagger_policy=args.dagger_policy,
            dagger_beta=args.dagger_beta,
        )
    except ValueError as err:
        print(f"evla-record: error: {err}", file=sys.stderr)
        return 2
    if args.plan:
        groups = Counter((s.task, s.lux, s.arm_pose, s.kind) for s in slots)
        for (task, lux, pose, kind), n in groups.items():
            print(f"{task:<20} {lux:>6g} lux  {pose:<6} {kind:<8} {n:>4}")
        print(f"{len(slots)} episodes")
        return 0

    quiet_lerobot_output()
    try:
        recorder = Recorder(
            Path(args.out),
            settings,
            repo_id=args.repo_id,
            resume=args.resume,
            image_writer_threads=args.image_writer_threads,
        )
    except (RecordingError, ValueError, ImportError) as err:  # ImportError: names the extra to install
        print(f"evla-record: error: {err}", file=sys.stderr)
        return 2
    try:
        report = recorder.record(slots, progress=not args.no_progress)
    except KeyboardInterrupt:
        print(
            "\nevla-record: interrupted; the episode in progress was dropped. Continue with the same "
            "command plus --resume.",
            file=sys.stderr,
        )
        return 130
    print(report.format())
    if args.json:
        from evla_sim.records import write_atomic

        path = Path(args.json)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(path, (json.dumps(report.to_dict(), indent=2) + "\n").encode())
        print(f"wrote {args.json}")
    given_up = sum(t.given_up_slots for t in report.tasks.values())
    if given_up:
        print(
            f"evla-record: {given_up} episode slot(s) given up after --max-attempts {args.max_attempts} failed "
            "expert attempts each (meta/evla_sim/episodes.jsonl says why); the dataset lacks them",
            file=sys.stderr,
        )
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
