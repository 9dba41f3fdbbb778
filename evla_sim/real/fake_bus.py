"""A simulated chain of six Feetech STS3215 servos behind LeRobot's real ``SO100Follower``: the
arm without the hardware, for tests and for trying the driver (``evla-real --fake-arm``).

Only the serial line is replaced: the follower's ``FeetechMotorsBus`` (LeRobot's own class)
keeps its calibration, normalisation (degrees, gripper 0-100), sign encoding, torque handling,
handshake and ``max_relative_target`` clipping, and the Feetech SDK (``scservo_sdk``) keeps
building and parsing the packets; :class:`FakeServoChain` is the SDK ``PortHandler`` whose bytes
reach simulated servos, which answer register by register in the STS3215 control table
(``lerobot.motors.feetech.tables``).

Servo model: each servo holds a register file; ``Goal_Position`` is clamped to the servo's
``Min/Max_Position_Limit`` as the firmware does; while ``Torque_Enable`` is 1 the present position
moves towards the goal by at most ``ticks_per_read`` encoder ticks (4096 per turn) at every
position read, and with torque off it stays where it is.

    robot = make_so100_follower(port="/dev/fake", robot_id="fake", calibration_dir=tmp)
    chain = install_fake_bus(robot)     # before robot.connect()
"""

from __future__ import annotations

from pathlib import Path

from evla_sim.robot import JOINT_NAMES

STS3215_MODEL_NUMBER = 777
RESOLUTION = 4096

# STS3215 registers the fake reads itself (address, length), from LeRobot's control table
_TABLE = {
    "Firmware_Major_Version": (0, 1),
    "Firmware_Minor_Version": (1, 1),
    "Model_Number": (3, 2),
    "Min_Position_Limit": (9, 2),
    "Max_Position_Limit": (11, 2),
    "Homing_Offset": (31, 2),
    "Torque_Enable": (40, 1),
    "Goal_Position": (42, 2),
    "Lock": (55, 1),
    "Present_Position": (56, 2),
}


def fake_calibration(half_range_deg: float = 150.0) -> dict:
    """A plausible SO100 calibration (``lerobot.motors.MotorCalibration`` per joint): each range
    centred on the encoder's middle (2048 ticks), +-``half_range_deg`` wide (wrist_roll the full
    turn, as LeRobot's calibration records it), homing offsets 0."""
    from lerobot.motors import MotorCalibration

    half = round(half_range_deg / 360 * (RESOLUTION - 1))
    calibration = {}
    for i, name in enumerate(JOINT_NAMES):
        lo, hi = (0, RESOLUTION - 1) if name == "wrist_roll" else (2048 - half, 2048 + half)
        calibration[name] = MotorCalibration(id=i + 1, drive_mode=0, homing_offset=0, range_min=lo, range_max=hi)
    return calibration


class FakeServo:
    """One STS3215: a 256-byte register file and a present position that follows the goal."""

    def __init__(self, motor_id: int, position: int, ticks_per_read: int):
        self.id = motor_id
        self.memory = bytearray(256)
        self.ticks_per_read = int(ticks_per_read)
        self.set("Model_Number", STS3215_MODEL_NUMBER)
        self.set("Firmware_Major_Version", 3)
        self.set("Firmware_Minor_Version", 10)
        self.set("Min_Position_Limit", 0)
        self.set("Max_Position_Limit", RESOLUTION - 1)
        self.position = int(position)
        self.set("Goal_Position", self.position)

    def get(self, name: str) -> int:
        return self.read(*_TABLE[name])

    def set(self, name: str, value: int) -> None:
        self.write(*_TABLE[name], value)

    def read(self, address: int, length: int) -> int:
        if address == _TABLE["Present_Position"][0]:
            self._move()
            self.write(address, 2, self.position)
        return int.from_bytes(self.memory[address : address + length], "little")

    def write(self, address: int, length: int, value: int) -> None:
        self.memory[address : address + length] = int(value).to_bytes(length, "little")

    def command(self, address: int, data: list[int]) -> None:
        """A write from the bus (little-endian bytes, as the SDK sends them)."""
        value = int.from_bytes(bytes(data), "little")
        if address == _TABLE["Goal_Position"][0]:  # the firmware clamps goals to the limits
            value = min(max(value, self.get("Min_Position_Limit")), self.get("Max_Position_Limit"))
        self.write(address, len(data), value)

    @property
    def torque_enabled(self) -> bool:
        return self.get("Torque_Enable") == 1

    def _move(self) -> None:
        if not self.torque_enabled:
            return
        goal = self.get("Goal_Position")
        step = max(-self.ticks_per_read, min(self.ticks_per_read, goal - self.position))
        self.position += step


def _checksum(body) -> int:
    return ~sum(body) & 0xFF


INST_PING, INST_READ, INST_WRITE, INST_SYNC_READ, INST_SYNC_WRITE = 0x01, 0x02, 0x03, 0x82, 0x83
BROADCAST_ID = 0xFE


def _port_handler_base():
    try:
        import scservo_sdk
    except ImportError as err:
        raise ImportError("the fake SO100 bus needs LeRobot's feetech driver: pip install 'evla-sim[real]'") from err
    return scservo_sdk.PortHandler


class FakeServoChain(_port_handler_base()):
    """Six servos on one simulated serial line (ids 1-6, base to tip): a Feetech SDK
    ``PortHandler`` whose bytes go to simulated servos instead of a UART.

    The SDK's own ``PacketHandler``, ``GroupSyncRead`` and ``GroupSyncWrite`` build the
    instruction packets (header, id, length, instruction, parameters, checksum) and parse the
    status packets; the servos answer PING, READ, WRITE and SYNC READ with status packets and
    take SYNC WRITE silently, as STS3215s do (SCS protocol 0). A packet with a bad checksum is
    ignored (the SDK then times out), as on the real bus.

    Args:
        port: the port name it answers on (what the follower's config names).
        calibration: ``{joint: MotorCalibration}`` already stored in the servos (as after
            ``lerobot-calibrate``); None leaves them factory-fresh, which LeRobot reports as
            uncalibrated.
        positions: initial present positions in ticks, one per joint (default: each range's middle).
        ticks_per_read: the most a servo moves per position read (its speed).
        present: False simulates a port with no robot (opening it fails).
    """

    def __init__(
        self,
        port: str,
        calibration: dict | None = None,
        positions: dict[str, int] | None = None,
        ticks_per_read: int = 40,
        present: bool = True,
    ):
        super().__init__(port)
        self.present = present
        self.servos: dict[int, FakeServo] = {}
        for i, name in enumerate(JOINT_NAMES):
            cal = None if calibration is None else calibration[name]
            middle = 2048 if cal is None else (cal.range_min + cal.range_max) // 2
            servo = FakeServo(i + 1, (positions or {}).get(name, middle), ticks_per_read)
            if cal is not None:
                servo.set("Min_Position_Limit", cal.range_min)
                servo.set("Max_Position_Limit", cal.range_max)
                servo.set("Homing_Offset", cal.homing_offset)  # 0 in fake_calibration: no sign encoding
            self.servos[i + 1] = servo
        self._rx = bytearray()
        self.sync_reads = 0
        self.unplugged = False  # set True to make every servo fall silent (a cable pulled)

    def servo(self, joint: str) -> FakeServo:
        return self.servos[JOINT_NAMES.index(joint) + 1]

    @property
    def torque_enabled(self) -> dict[str, bool]:
        return {name: self.servo(name).torque_enabled for name in JOINT_NAMES}

    # --- the serial line (PortHandler) ---------------------------------------------------
    def setupPort(self, cflag_baud) -> bool:
        if not self.present:
            return False
        self.is_open = True
        self._rx.clear()
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def closePort(self) -> None:
        self.is_open = False

    def clearPort(self) -> None:
        pass

    def getBytesAvailable(self) -> int:
        return len(self._rx)

    def readPort(self, length: int) -> list[int]:
        out = list(self._rx[:length])
        del self._rx[:length]
        return out

    def writePort(self, packet) -> int:
        packet = bytes(packet)
        if self.is_open and not self.unplugged:
            self._answer(packet)
        return len(packet)

    # --- the servos ----------------------------------------------------------------------
    def _status(self, motor_id: int, params: bytes = b"") -> None:
        body = bytes([motor_id, len(params) + 2, 0]) + params
        self._rx += b"\xff\xff" + body + bytes([_checksum(body)])

    def _answer(self, packet: bytes) -> None:
        if len(packet) < 6 or packet[:2] != b"\xff\xff" or packet[-1] != _checksum(packet[2:-1]):
            return  # noise: no servo answers
        motor_id, inst, params = packet[2], packet[4], packet[5:-1]
        if inst == INST_SYNC_READ:
            self.sync_reads += 1
            address, length = params[0], params[1]
            for i in params[2:]:
                if i in self.servos:
                    self._status(i, self.servos[i].read(address, length).to_bytes(length, "little"))
            return
        if inst == INST_SYNC_WRITE:
            address, length = params[0], params[1]
            for k in range(2, len(params), length + 1):
                i = params[k]
                if i in self.servos:
                    self.servos[i].command(address, list(params[k + 1 : k + 1 + length]))
            return
        servo = self.servos.get(motor_id)
        if servo is None:
            return
        if inst == INST_PING:
            self._status(motor_id)
        elif inst == INST_READ:
            address, length = params[0], params[1]
            self._status(motor_id, servo.read(address, length).to_bytes(length, "little"))
        elif inst == INST_WRITE:
            servo.command(params[0], list(params[1:]))
            self._status(motor_id)


def install_fake_bus(robot, chain: FakeServoChain | None = None, calibrated: bool = True) -> FakeServoChain:
    """Put a :class:`FakeServoChain` under ``robot.bus`` (a LeRobot ``FeetechMotorsBus`` of a
    follower or leader, before ``connect()``) as its serial port, and return it. The bus keeps
    its SDK packet handler; its sync reader and writer are rebuilt on the new port. Without
    ``chain``, the servos hold the robot's calibration (``calibrated=True``, or
    :func:`fake_calibration` when the robot has none on file) or none."""
    import scservo_sdk as scs
    from lerobot.motors.feetech.feetech import patch_setPacketTimeout

    if chain is None:
        calibration = (robot.calibration or fake_calibration()) if calibrated else None
        chain = FakeServoChain(robot.bus.port, calibration=calibration)
    chain.setPacketTimeout = patch_setPacketTimeout.__get__(chain, scs.PortHandler)  # as LeRobot's bus does
    bus = robot.bus
    bus.port_handler = chain
    bus.sync_reader = scs.GroupSyncRead(chain, bus.packet_handler, 0, 0)
    bus.sync_writer = scs.GroupSyncWrite(chain, bus.packet_handler, 0, 0)
    return chain


def write_calibration_file(calibration_dir: str | Path, robot_id: str, calibration: dict | None = None) -> Path:
    """Write a LeRobot calibration file (``<dir>/<id>.json``, the format ``lerobot-calibrate``
    saves) for the fake arm; returns its path."""
    import draccus

    path = Path(calibration_dir) / f"{robot_id}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as f, draccus.config_type("json"):
        draccus.dump(calibration or fake_calibration(), f, indent=4)
    return path


def _with_calibration(device):
    """Give a LeRobot follower or leader a calibration file (:func:`fake_calibration`, as
    ``lerobot-calibrate`` would write it) when it has none, then put it on simulated servos."""
    if not device.calibration:
        write_calibration_file(device.calibration_dir, device.id)
        device._load_calibration()
        device.bus.calibration = device.calibration
    install_fake_bus(device)
    return device


def make_fake_follower(config):
    """LeRobot's ``SO100Follower`` for an :class:`~evla_sim.real.arm.ArmConfig`, on simulated
    servos that hold a calibration: the robot's file when there is one, else
    :func:`fake_calibration` (written to the config's calibration folder)."""
    from evla_sim.real.arm import make_so100_follower

    return _with_calibration(make_so100_follower(config))


def make_fake_leader(config):
    """LeRobot's ``SO100Leader`` for a :class:`~evla_sim.real.teleop.LeaderConfig`, on simulated
    servos, calibrated as :func:`make_fake_follower`'s. Its joints stay where they are unless a
    test moves them (``chain.servo(name).position``): nobody's hand is on it."""
    from evla_sim.real.teleop import make_so100_leader

    return _with_calibration(make_so100_leader(config))
