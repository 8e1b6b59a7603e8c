"""MAVLink link layer: connection strings, asyncio transports, heartbeat, discovery, intervals.

See README.md in this folder. ``codec.py`` (fast codec) and ``tlog*.py`` belong to the logs part.
"""
