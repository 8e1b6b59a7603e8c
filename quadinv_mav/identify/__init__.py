"""Identify a vehicle from a flight log: hover thrust and thrust curve, linear drag, and the
autopilot's rate loop (bandwidth and dead time per axis). ``identify_vehicle(telemetry)``."""
