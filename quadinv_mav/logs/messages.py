"""The MAVLink messages the replay decodes (summary, state timeline, commands).

Everything else in a log is framed, CRC-checked and counted, but not decoded.
"""

from __future__ import annotations

REPLAY_MESSAGES: tuple[str, ...] = (
    # summary: vehicles, modes, arming, firmware, text
    "HEARTBEAT", "AUTOPILOT_VERSION", "STATUSTEXT", "SYS_STATUS", "EXTENDED_SYS_STATE",
    # state timeline
    "LOCAL_POSITION_NED", "ATTITUDE", "ATTITUDE_QUATERNION", "ODOMETRY", "GLOBAL_POSITION_INT",
    "HIGHRES_IMU", "SYSTEM_TIME",
    # what the autopilot / offboard client commanded
    "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS",
    "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_ACTUATOR_CONTROL_TARGET",
)
