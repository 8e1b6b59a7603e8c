"""Bounds on what one MQTT command may ask of the flight, beyond the mission schema's ranges.

The flight (``offboard.Flight.submit``) checks a new trajectory against its geofence at 10
samples per second of the trajectory, in the event loop, before it accepts it; a command that
describes a near-endless trajectory (a goto at 1e-10 m/s, a mission of a thousand day-long
hovers) would stall the flight while that check runs. Over MQTT a command therefore describes
at most an hour of flight (more than any battery) and moves at least at 0.1 m/s.
"""

from __future__ import annotations

MIN_MOVE_SPEED_M_S = 0.1
"""Slowest mean speed of a goto or of a mission's move segment given by speed, m/s."""
MAX_COMMAND_DURATION_S = 3600.0
"""Longest trajectory one command may describe (a goto's duration, a mission's total), s."""
MAX_COMMAND_SEGMENTS = 100
"""Most segments of a commanded mission (default of ``intake.IntakeLimits``): the flight
builds and checks the trajectory in its control loop when it takes the command, ~20 us a
segment here (docs/MQTT.md)."""
