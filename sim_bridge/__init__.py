"""sim_bridge: an emulated PX4 autopilot over MAVLink 2 / UDP (lockstep or real time).

See sim_bridge/README.md for the in-process API and docs/SIM_BRIDGE.md for the behaviour.
"""

from sim_bridge.bridge import SimBridge, SimConfig

__all__ = ["SimBridge", "SimConfig"]
