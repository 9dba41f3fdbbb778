"""evla-real end to end on an AEDAT4 replay and the fake arm (LeRobot's real follower over
simulated servos): a committed learned recipe in a dry run and for real, and its errors."""

import json
import re

import numpy as np
import pytest

from evla_sim.real.cli import main


def test_dry_run_prints_the_actions_and_sends_nothing(replay_file, capsys, one_torch_thread):
    assert main(["--policy", "image_only_200lux", "--replay", str(replay_file[0]), "--fake-arm", "--dry-run",
                 "--max-steps", "4", "--replay-speed", "fast"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    steps = re.findall(r"step +(\d+) t= *([\d.]+) ms  action \[(.*?)\]  would send \[(.*?)\]", out)
    assert [int(s[0]) for s in steps] == [1, 2, 3, 4]
    assert [float(s[1]) for s in steps] == pytest.approx([33.3, 66.7, 100.0, 133.3], abs=0.05)
    for _, _, _, sent in steps:  # nothing moved: every would-send stays within 10 deg of the start
        start = np.array([0, 0, 0, 0, -0.04, 50.0])
        assert np.all(np.abs(np.array(sent.split(), float) - start) <= 10.0 + 1e-3)
    assert "4 steps" in out and "time limit" in out


def test_a_recipe_drives_the_fake_arm_until_the_replay_ends(replay_file, capsys, one_torch_thread):
    assert main(["--policy", "adapter_200lux", "--replay", str(replay_file[0]), "--fake-arm",
                 "--replay-speed", "fast"]) == 0  # fmt: skip
    out = capsys.readouterr().out
    assert "12 steps" in out and "the replay ended" in out and " sent [" in out


def test_errors_are_named(replay_file, tmp_path, capsys):
    replay = str(replay_file[0])
    assert main(["--policy", "scripted_expert", "--replay", replay, "--fake-arm"]) == 2
    assert "scripted expert" in capsys.readouterr().err
    assert main(["--policy", "no_such_recipe", "--replay", replay, "--fake-arm"]) == 2
    assert "unknown policy recipe 'no_such_recipe'" in capsys.readouterr().err
    assert main(["--policy", "image_only", "--replay", str(tmp_path / "gone.aedat4"), "--fake-arm"]) == 2
    assert "gone.aedat4" in capsys.readouterr().err
    assert main(["--policy", "image_only", "--replay", replay]) == 2
    assert "--port is required" in capsys.readouterr().err
    port = str(tmp_path / "ttyACM7")
    code = main(["--policy", "image_only", "--replay", replay, "--port", port, "--calibration-dir", str(tmp_path)])
    assert code == 2 and "ttyACM7" in capsys.readouterr().err
    # camera settings are judged with --replay too, which does not use them
    for bad in ("0", "nan", "5"):
        assert main(["--policy", "image_only", "--replay", replay, "--fake-arm", "--exposure-s", bad]) == 2
        assert f"--exposure-s must be in (0, 1] seconds; got {float(bad)!r}" in capsys.readouterr().err
    biases = tmp_path / "biases.json"
    for content, reason in (({"coarse_fine": {"Onn": [1, 1]}}, "unknown coarse_fine bias 'Onn'"),
                            ({"voltage": {"ApsOverflowLevel": 99}}, "must be an integer 0-63; got 99")):  # fmt: skip
        biases.write_text(json.dumps(content))
        assert main(["--policy", "image_only", "--replay", replay, "--fake-arm", "--camera-biases", str(biases)]) == 2
        assert reason in capsys.readouterr().err


@pytest.mark.parametrize(
    "blocked, argv",
    [
        (["dv_processing"], ["--policy", "image_only", "--replay", "r.aedat4", "--fake-arm"]),
        (["lerobot"], ["--policy", "image_only", "--port", "/dev/ttyACM0", "--replay", "r.aedat4"]),
    ],
)
def test_a_missing_extra_is_named(tmp_path, blocked, argv):
    from tests.test_missing_extras import run_blocked

    out = run_blocked(blocked, "evla_sim.real.cli", argv, tmp_path)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "evla-sim[real]" in out.stderr and "Traceback" not in out.stderr


def test_lerobot_tools_run_with_the_davis346_camera_type(replay_file, tmp_path):
    """LeRobot's own lerobot-teleoperate parses a robot with a davis346 camera and builds it; it
    stops at the (absent) leader arm's port."""
    argv = [
        "lerobot-teleoperate",
        "--robot.type=so100_follower",
        "--robot.port=/dev/evla-no-follower",
        f"--robot.calibration_dir={tmp_path}",
        f"--robot.cameras={{wrist: {{type: davis346, replay: {replay_file[0]}}}}}",
        "--teleop.type=so100_leader",
        "--teleop.port=/dev/evla-no-leader",
        f"--teleop.calibration_dir={tmp_path}",
    ]
    with pytest.raises(ConnectionError, match="evla-no-leader"):
        main(argv)


def test_ctrl_c_exits_130_with_the_arm_released(replay_file, monkeypatch, capsys, one_torch_thread):
    from evla_sim import rollout
    from evla_sim.real import fake_bus

    chains = []
    real_install = fake_bus.install_fake_bus

    def keep(robot, *args, **kwargs):
        chains.append(real_install(robot, *args, **kwargs))
        return chains[-1]

    def interrupted_after_reset(env, policy, **kwargs):
        env.reset()
        assert all(chains[0].torque_enabled.values())
        raise KeyboardInterrupt

    monkeypatch.setattr(fake_bus, "install_fake_bus", keep)
    monkeypatch.setattr(rollout, "run_episode", interrupted_after_reset)
    assert main(["--policy", "image_only_200lux", "--replay", str(replay_file[0]), "--fake-arm"]) == 130
    assert "interrupted; the arm was released" in capsys.readouterr().err
    assert not any(chains[0].torque_enabled.values()) and not chains[0].is_open
