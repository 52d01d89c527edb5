"""PX4's MAVLink dialect: custom-mode encoding, mode names and the shared MAVLink constants.

Pure (no pymavlink import): the flight service, the simulated vehicle and the tests share it.

PX4 packs its flight mode into HEARTBEAT.custom_mode as ``union px4_custom_mode``
(``src/modules/commander/px4_custom_mode.h``): bytes 0-1 reserved, byte 2 the main mode,
byte 3 the sub mode, i.e. ``custom_mode = (sub << 24) | (main << 16)``. DO_SET_MODE carries the
same pair as floats: param1 = base mode with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 = main,
param3 = sub.

    >>> encode_custom_mode(Px4Mode.OFFBOARD)
    393216
    >>> Px4Mode.from_custom_mode(50593792).name_px4
    'AUTO.LOITER'
"""

from __future__ import annotations

import enum
import math

# --- ports (PX4 SITL conventions) -----------------------------------------------------------------

OFFBOARD_PORT_BASE = 14540  # offboard API (MAVSDK/companion) port: 14540 + instance
GCS_PORT = 14550  # ground-station port
SYSTEM_ID_BASE = 1  # PX4 SITL: MAV_SYS_ID = 1 + instance
AUTOPILOT_COMPONENT_ID = 1  # MAV_COMP_ID_AUTOPILOT1


class MainMode(enum.IntEnum):
    """PX4_CUSTOM_MAIN_MODE."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE_LEGACY = 8
    SIMPLE = 9
    TERMINATION = 10


class AutoSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_AUTO."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    RESERVED = 7
    FOLLOW_TARGET = 8
    PRECLAND = 9
    VTOL_TAKEOFF = 10


class PosctlSubMode(enum.IntEnum):
    """PX4_CUSTOM_SUB_MODE_POSCTL."""

    POSCTL = 0
    ORBIT = 1
    SLOW = 2


class Px4Mode(enum.Enum):
    """The flight modes by PX4's own names; value = (main mode, sub mode)."""

    MANUAL = (MainMode.MANUAL, 0)
    ALTCTL = (MainMode.ALTCTL, 0)
    POSCTL = (MainMode.POSCTL, PosctlSubMode.POSCTL)
    ORBIT = (MainMode.POSCTL, PosctlSubMode.ORBIT)
    ACRO = (MainMode.ACRO, 0)
    OFFBOARD = (MainMode.OFFBOARD, 0)
    STABILIZED = (MainMode.STABILIZED, 0)
    AUTO_READY = (MainMode.AUTO, AutoSubMode.READY)
    AUTO_TAKEOFF = (MainMode.AUTO, AutoSubMode.TAKEOFF)
    AUTO_LOITER = (MainMode.AUTO, AutoSubMode.LOITER)
    AUTO_MISSION = (MainMode.AUTO, AutoSubMode.MISSION)
    AUTO_RTL = (MainMode.AUTO, AutoSubMode.RTL)
    AUTO_LAND = (MainMode.AUTO, AutoSubMode.LAND)
    AUTO_FOLLOW_TARGET = (MainMode.AUTO, AutoSubMode.FOLLOW_TARGET)
    AUTO_PRECLAND = (MainMode.AUTO, AutoSubMode.PRECLAND)
    TERMINATION = (MainMode.TERMINATION, 0)

    @property
    def main(self) -> int:
        return int(self.value[0])

    @property
    def sub(self) -> int:
        return int(self.value[1])

    @property
    def name_px4(self) -> str:
        """PX4/QGC spelling: "OFFBOARD", "AUTO.LOITER", "POSCTL"..."""
        return self.name.replace("AUTO_", "AUTO.", 1)

    @property
    def custom_mode(self) -> int:
        return encode_custom_mode(self)

    @classmethod
    def from_name(cls, name: str) -> Px4Mode:
        """Parse "AUTO.LOITER", "auto_loiter", "Offboard"..."""
        key = name.strip().upper().replace(".", "_").replace("-", "_")
        try:
            return cls[key]
        except KeyError:
            raise ValueError(
                f"unknown PX4 mode {name!r} (choose from {', '.join(m.name_px4 for m in cls)})"
            ) from None

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Px4Mode | None:
        """The mode of a (main, sub) pair as PX4's commander reads DO_SET_MODE; None if unknown.

        POSCTL with an unknown sub mode is POSCTL; AUTO with sub 0 is AUTO.MISSION (as PX4)."""
        if main == MainMode.POSCTL:
            return cls.ORBIT if sub == PosctlSubMode.ORBIT else cls.POSCTL
        if main == MainMode.AUTO and sub == 0:
            return cls.AUTO_MISSION
        for m in cls:
            if m.main == main and (m.main != MainMode.AUTO or m.sub == sub):
                return m
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Px4Mode | None:
        main, sub = decode_custom_mode(custom_mode)
        if main == MainMode.POSCTL:
            return cls.ORBIT if sub == PosctlSubMode.ORBIT else cls.POSCTL
        for m in cls:
            if m.main == main and m.sub == sub:
                return m
        return None


def encode_custom_mode(mode: Px4Mode | tuple[int, int]) -> int:
    """HEARTBEAT.custom_mode of a mode or (main, sub) pair: (sub << 24) | (main << 16)."""
    main, sub = (mode.main, mode.sub) if isinstance(mode, Px4Mode) else mode
    if not (0 <= main <= 255 and 0 <= sub <= 255):
        raise ValueError(f"main/sub mode out of range: {(main, sub)}")
    return ((int(sub) & 0xFF) << 24) | ((int(main) & 0xFF) << 16)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT.custom_mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(custom_mode: int) -> str:
    """PX4's name of a custom_mode, or "UNKNOWN(main,sub)"."""
    m = Px4Mode.from_custom_mode(custom_mode)
    if m is None:
        main, sub = decode_custom_mode(custom_mode)
        return f"UNKNOWN({main},{sub})"
    return m.name_px4


def set_mode_params(mode: Px4Mode) -> tuple[float, float, float]:
    """(param1, param2, param3) of MAV_CMD_DO_SET_MODE for ``mode``."""
    return float(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode.main), float(mode.sub)


def mode_from_set_mode(param1: float, param2: float, param3: float) -> Px4Mode | None:
    """The mode a DO_SET_MODE asks for (PX4 Commander's reading); None if none/invalid."""
    if not (math.isfinite(param1) and math.isfinite(param2) and math.isfinite(param3)):
        return None
    base = int(param1) & 0xFF
    if base & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        main, sub = int(param2), int(param3)
        if not (0 <= main <= 255 and 0 <= sub <= 255):
            return None
        return Px4Mode.from_main_sub(main, sub)
    if base & MAV_MODE_FLAG_AUTO_ENABLED:
        return Px4Mode.AUTO_MISSION
    if base & MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base & MAV_MODE_FLAG_GUIDED_ENABLED:
            return Px4Mode.POSCTL
        if base & MAV_MODE_FLAG_STABILIZE_ENABLED:
            return Px4Mode.STABILIZED
        return Px4Mode.MANUAL
    return None


def base_mode(mode: Px4Mode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it for a multicopter in ``mode``."""
    b = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        b |= MAV_MODE_FLAG_SAFETY_ARMED
    if mode in (Px4Mode.MANUAL, Px4Mode.STABILIZED, Px4Mode.ALTCTL):
        b |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | MAV_MODE_FLAG_STABILIZE_ENABLED
    elif mode in (Px4Mode.POSCTL, Px4Mode.ORBIT):
        b |= (
            MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
            | MAV_MODE_FLAG_STABILIZE_ENABLED
            | MAV_MODE_FLAG_GUIDED_ENABLED
        )
    elif mode == Px4Mode.ACRO:
        b |= MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif mode != Px4Mode.TERMINATION:  # AUTO.* and OFFBOARD
        b |= (
            MAV_MODE_FLAG_AUTO_ENABLED
            | MAV_MODE_FLAG_STABILIZE_ENABLED
            | MAV_MODE_FLAG_GUIDED_ENABLED
        )
    return b


def is_armed(base_mode_value: int) -> bool:
    return bool(int(base_mode_value) & MAV_MODE_FLAG_SAFETY_ARMED)


# --- MAVLink common constants (numeric, so this module needs no pymavlink) ----------------------

MAV_TYPE_QUADROTOR = 2
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_INVALID = 8

MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_TEST_ENABLED = 2
MAV_MODE_FLAG_AUTO_ENABLED = 4
MAV_MODE_FLAG_GUIDED_ENABLED = 8
MAV_MODE_FLAG_STABILIZE_ENABLED = 16
MAV_MODE_FLAG_HIL_ENABLED = 32
MAV_MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MAV_MODE_FLAG_SAFETY_ARMED = 128

MAV_STATE_BOOT = 1
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5


class MavResult(enum.IntEnum):
    """MAV_RESULT of COMMAND_ACK."""

    ACCEPTED = 0
    TEMPORARILY_REJECTED = 1
    DENIED = 2
    UNSUPPORTED = 3
    FAILED = 4
    IN_PROGRESS = 5
    CANCELLED = 6


class LandedState(enum.IntEnum):
    """MAV_LANDED_STATE of EXTENDED_SYS_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class MavCmd(enum.IntEnum):
    """The MAV_CMD ids the vehicle and the service use."""

    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_SET_MODE = 176
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_REPOSITION = 192
    DO_FLIGHTTERMINATION = 185
    PREFLIGHT_REBOOT_SHUTDOWN = 246
    COMPONENT_ARM_DISARM = 400
    INJECT_FAILURE = 420
    GET_HOME_POSITION = 410
    SET_MESSAGE_INTERVAL = 511
    REQUEST_MESSAGE = 512
    REQUEST_PROTOCOL_VERSION = 519
    REQUEST_AUTOPILOT_CAPABILITIES = 520


ARM_FORCE_MAGIC = 21196  # COMPONENT_ARM_DISARM param2: forced arm/disarm

MAV_SEVERITY_EMERGENCY = 0
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_ERROR = 3
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_NOTICE = 5
MAV_SEVERITY_INFO = 6

MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

# AUTOPILOT_VERSION.capabilities bits (MAV_PROTOCOL_CAPABILITY)
MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT = 1
MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT = 2
MAV_PROTOCOL_CAPABILITY_MISSION_INT = 4
MAV_PROTOCOL_CAPABILITY_COMMAND_INT = 8
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE = 16
MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET = 128
MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED = 256
MAV_PROTOCOL_CAPABILITY_MAVLINK2 = 8192

# SET_ATTITUDE_TARGET.type_mask bits
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_THRUST_BODY_SET = 32
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128
ATT_IGNORE_BODY_RATES = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_IGNORE_YAW_RATE

# SET_POSITION_TARGET_LOCAL_NED.type_mask bits (POSITION_TARGET_TYPEMASK)
POS_IGNORE_X, POS_IGNORE_Y, POS_IGNORE_Z = 1, 2, 4
POS_IGNORE_VX, POS_IGNORE_VY, POS_IGNORE_VZ = 8, 16, 32
POS_IGNORE_AX, POS_IGNORE_AY, POS_IGNORE_AZ = 64, 128, 256
POS_FORCE_SET = 512
POS_IGNORE_YAW = 1024
POS_IGNORE_YAW_RATE = 2048
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_OFFSET_NED = 9

# MAV_SYS_STATUS_SENSOR bits reported in SYS_STATUS
SENSOR_3D_GYRO = 1
SENSOR_3D_ACCEL = 2
SENSOR_3D_MAG = 4
SENSOR_ABSOLUTE_PRESSURE = 8
SENSOR_ANGULAR_RATE_CONTROL = 1 << 10
SENSOR_ATTITUDE_STABILIZATION = 1 << 11
SENSOR_YAW_POSITION = 1 << 12
SENSOR_Z_ALTITUDE_CONTROL = 1 << 13
SENSOR_XY_POSITION_CONTROL = 1 << 14
SENSOR_MOTOR_OUTPUTS = 1 << 15
SENSOR_AHRS = 1 << 21
SENSOR_BATTERY = 1 << 25
SENSOR_PREARM_CHECK = 1 << 28

# PX4 parameters that matter here: name -> (default, is_int). PX4 v1.16.0 defaults except where
# the simulated S500 differs (MPC_THR_HOVER: the S500 with its motor curve hovers near 0.65).
PX4_PARAMS: dict[str, tuple[float, bool]] = {
    "COM_OF_LOSS_T": (1.0, False),
    "COM_OBL_RC_ACT": (0, True),  # 0 Position, 1 Altitude, 2 Manual, 3 RTL, 4 Land, 5 Hold...
    "COM_DISARM_LAND": (2.0, False),
    "COM_DISARM_PRFLT": (10.0, False),
    "COM_FAIL_ACT_T": (5.0, False),
    "COM_RCL_EXCEPT": (0, True),
    "COM_ARM_WO_GPS": (1, True),
    "NAV_DLL_ACT": (0, True),
    "NAV_RCL_ACT": (2, True),
    "EKF2_EV_CTRL": (0, True),  # bits: 0 horizontal pos, 1 vertical pos, 2 velocity, 3 yaw
    "EKF2_EV_DELAY": (0.0, False),  # ms
    "EKF2_HGT_REF": (1, True),
    "EKF2_GPS_CTRL": (7, True),
    "PWM_MAIN_MIN1": (1000, True),
    "PWM_MAIN_MAX1": (2000, True),
    "MPC_XY_CRUISE": (5.0, False),
    "MPC_XY_VEL_MAX": (12.0, False),
    "MPC_Z_VEL_MAX_UP": (3.0, False),
    "MPC_Z_VEL_MAX_DN": (1.5, False),
    "MPC_TKO_SPEED": (1.5, False),
    "MPC_LAND_SPEED": (0.7, False),
    "MPC_THR_HOVER": (0.65, False),
    "MPC_TILTMAX_AIR": (45.0, False),
    "MPC_ACC_HOR_MAX": (5.0, False),
    "MIS_TAKEOFF_ALT": (2.5, False),
    "MC_ROLL_P": (6.5, False),
    "MC_PITCH_P": (6.5, False),
    "MC_YAW_P": (2.8, False),
    "MC_ROLLRATE_P": (0.15, False),
    "MC_PITCHRATE_P": (0.15, False),
    "MC_YAWRATE_P": (0.2, False),
    "MC_ROLLRATE_I": (0.2, False),
    "MC_PITCHRATE_I": (0.2, False),
    "MC_YAWRATE_I": (0.1, False),
    "MC_ROLLRATE_D": (0.003, False),
    "MC_PITCHRATE_D": (0.003, False),
    "MAV_SYS_ID": (1, True),
    "SYS_AUTOSTART": (10040, True),
    "SYS_HAS_GPS": (0, True),
    "SYS_FAILURE_EN": (0, True),  # MAV_CMD_INJECT_FAILURE is refused unless 1
    "CBRK_SUPPLY_CHK": (894281, True),
}

# COM_OBL_RC_ACT values -> the mode PX4 falls back to after offboard loss
OBL_ACTIONS: dict[int, Px4Mode] = {
    0: Px4Mode.POSCTL,
    1: Px4Mode.ALTCTL,
    2: Px4Mode.MANUAL,
    3: Px4Mode.AUTO_RTL,
    4: Px4Mode.AUTO_LAND,
    5: Px4Mode.AUTO_LOITER,
    6: Px4Mode.TERMINATION,
    7: Px4Mode.AUTO_LAND,  # disarm: treated as land here (never drop a vehicle in the lab)
}

# MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance, 0 = all)
FAILURE_UNIT_SENSOR_GYRO = 0
FAILURE_UNIT_SENSOR_ACCEL = 1
FAILURE_UNIT_SENSOR_VIO = 6
FAILURE_UNIT_SYSTEM_MOTOR = 101
FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL = 105
FAILURE_TYPE_OK = 0
FAILURE_TYPE_OFF = 1
FAILURE_TYPE_WRONG = 4
FAILURE_TYPE_DELAYED = 6
FAILURE_TYPE_INTERMITTENT = 7

# EKF2_EV_CTRL bits
EV_CTRL_HPOS = 1
EV_CTRL_VPOS = 2
EV_CTRL_VEL = 4
EV_CTRL_YAW = 8
