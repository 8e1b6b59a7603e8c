"""Bounds on what one MQTT command may ask of the flight, beyond the mission schema's ranges.

The flight (``offboard.Flight.submit``) builds a new trajectory and checks it against its
geofence and its tilt and thrust limits in its own event loop before it accepts it; the cost
grows with the number of segments (about 20 us a segment here, docs/MQTT.md). Over MQTT a
command therefore describes at most an hour of flight (more than any battery), moves at least
at 0.1 m/s, and a mission has at most ``MAX_COMMAND_SEGMENTS`` segments.
"""

from __future__ import annotations

MIN_MOVE_SPEED_M_S = 0.1
"""Slowest mean speed of a goto or of a mission's move segment given by speed, m/s."""
MAX_COMMAND_DURATION_S = 3600.0
"""Longest trajectory one command may describe (a goto's duration, a mission's total), s."""
MAX_COMMAND_SEGMENTS = 100
"""Most segments of a commanded mission (default of ``intake.IntakeLimits``): ~2 ms of the
flight's loop to build and check at 100 (docs/MQTT.md)."""
