"""The MAVLink dialect used by the link layer: pymavlink's MAVLink 2 ``common``.

Imported from ``pymavlink.dialects.v20`` directly, so MAVLink 2 does not depend on the
``MAVLINK20`` environment variable that ``mavutil`` reads.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

MAVLink = mavlink2.MAVLink
MAVLinkMessage = mavlink2.MAVLink_message

# Our identity: an onboard controller (companion computer) on the vehicle's own system.
DEFAULT_SYSID = 1
DEFAULT_COMPID = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER  # 191

MAV_AUTOPILOT_PX4 = mavlink2.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID = mavlink2.MAV_AUTOPILOT_INVALID
MAV_TYPE_GCS = mavlink2.MAV_TYPE_GCS
MAV_TYPE_ONBOARD_CONTROLLER = mavlink2.MAV_TYPE_ONBOARD_CONTROLLER

__all__ = ["DEFAULT_COMPID", "DEFAULT_SYSID", "MAVLink", "MAVLinkMessage", "mavlink2"]
