"""Lockstep time: the quanta a client grants, and the fast path of its setpoint datagram.

Typed for mypyc and compiled by setup.py (quadinv_mav/native.py chooses the twin): this is the
emulator's per-quantum glue, run 250 times per simulated second. :class:`Lockstep` owns

- :meth:`Lockstep.run_quantum`: the physics steps of one quantum with the telemetry that
  comes due, then the commander; the bridge's ``run_quantum`` (real time, idle grants, tests)
  is this method;
- :meth:`Lockstep.grant`: what a received setpoint does in lockstep: run the quantum and send
  the tick acknowledgement (strict), or, pipelined, send the quantum computed ahead and its
  tick, then compute the next one with the new setpoint and hold its output;
- :meth:`Lockstep.datagram`: the client's usual datagram (one SET_ATTITUDE_TARGET for us, no
  fault injection on) handled without the bridge's generic frame walk. It returns False for
  anything else, before any side effect, and the bridge's general path (which ends in
  :meth:`grant` too) handles it with the same result.

The bridge and its links (``bridge.SimBridge`` and ``bridge._Link``: asyncio objects, not
compiled) are duck-typed. A link has ``out`` (addr -> queued frames), ``peers`` (addr -> wall
time last heard), ``rx_frames``, ``transport`` and ``seq``; the bridge has ``faults``,
``params``, ``quanta``, ``setpoints_received``, ``_last_setpoint_wall``, ``_send_due()``
(telemetry through the fault injection) and ``_drain_events()``.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

from quadinv_mav import native
from sim_bridge.autopilot import Autopilot
from sim_bridge.inbound import attitude_target, single_frame_payload
from sim_bridge.streams import Framer, send_due

log = logging.getLogger("sim_bridge.bridge")

MAX_DATAGRAM = 1400
"""Largest datagram sent (bytes): MAVSDK reads datagrams into a 2 kB buffer; below an MTU."""
MAX_PEERS = 8
"""Talkers remembered per link (the bridge forgets the oldest beyond this)."""
_SET_ATTITUDE_TARGET = 82
_SYSTEM_TIME = 2
_TARGET_SYSTEM = 36
"""Offset of target_system in a SET_ATTITUDE_TARGET payload (after time, q, rates, thrust)."""

Held = list[tuple[Any, dict[Any, list[bytes]]]]


def flush_link(link: Any) -> None:
    """Send ``link``'s queued frames, several per datagram (as PX4 does), each datagram at most
    MAX_DATAGRAM bytes unless a single frame is longer."""
    out: dict[Any, list[bytes]] = link.out
    if not out:
        return
    link.out = {}
    t = link.transport
    if t is None or t.is_closing():
        return
    for addr, frames in out.items():
        try:
            start = 0
            size = 0
            for i in range(len(frames)):
                n = len(frames[i])
                if size and size + n > MAX_DATAGRAM:
                    t.sendto(b"".join(frames[start:i]), addr)
                    start = i
                    size = 0
                size += n
            if size:
                t.sendto(b"".join(frames[start:]), addr)
        except OSError as exc:
            log.debug("%s link: sendto %s failed: %s", link.name, addr, exc)


def restore(held: Held) -> None:
    """Put held frames back in front of whatever the links queued since."""
    for lk, out in held:
        newer: dict[Any, list[bytes]] = lk.out
        for a, frames in newer.items():
            q = out.get(a)
            if q is None:
                out[a] = frames
            else:
                q.extend(frames)
        lk.out = out


class Lockstep:
    """The quanta of one emulator (see the module docstring).

    ``builders``: msgid -> values of the streamed message now (TelemetryBuilder.builders);
    ``pipeline``: SimConfig.lockstep_pipeline."""

    def __init__(self, autopilot: Autopilot, links: list[Any],
                 builders: dict[int, Callable[[], list[Any]]], framer: Framer,
                 steps_per_quantum: int, sysid: int, att_crc_extra: bytes, boot_unix_us: int,
                 pipeline: bool) -> None:
        self.ap = autopilot
        self.links = links
        self.builders = builders
        self.framer = framer
        self.steps_per_quantum = steps_per_quantum
        self.sysid = sysid
        self.att_crc_extra = att_crc_extra
        self.boot_unix_us = boot_unix_us
        self.pipeline = pipeline
        self.next_due_us = 0
        """Simulated time of the next due stream (us); 0 = look now."""
        self.held: Held | None = None
        """Pipelined: the output of the quantum computed ahead, per link."""
        self.held_tick_us = 0
        self.estimate_model: Any = None
        """The reported-estimate model (sim_bridge/estimator.py), advanced once per quantum."""

    # --- quanta ------------------------------------------------------------------------------

    def run_quantum(self, bridge: Any) -> None:
        """Advance simulated time by one quantum, queueing the telemetry that comes due."""
        ap = self.ap
        model = self.estimate_model
        if model is not None and model.enabled:
            model.update(ap)  # at the quantum's start: its telemetry reports this output
        faults = bridge.faults
        if not faults.quiet() and (faults.active or faults.pending):
            for _ in range(self.steps_per_quantum):
                ap.step()
                if ap.time_us >= self.next_due_us:
                    bridge._send_due()
                if faults.pending:
                    faults.flush()
        else:  # no fault injection on: frames go straight to the links' queues
            links = self.links
            builders = self.builders
            framer = self.framer
            for _ in range(self.steps_per_quantum):
                ap.step()
                t = ap.time_us
                if t >= self.next_due_us:
                    self.next_due_us = send_due(links, t, ap.dt_us, builders, framer, None)
        cmd = ap.commander
        cmd.update(ap.time_s, ap.body.on_ground, True)
        if cmd.events:
            bridge._drain_events()
        bridge.quanta += 1

    def flush(self) -> None:
        for link in self.links:
            if link.out:
                flush_link(link)

    def tick(self, link: Any, addr: Any, t_us: int) -> None:
        """Queue the tick acknowledgement (SYSTEM_TIME at simulated ``t_us``) for ``addr``,
        last in its datagram; never subject to fault injection."""
        data = self.framer.frame_on(link, _SYSTEM_TIME, [self.boot_unix_us + t_us, t_us // 1000])
        out: dict[Any, list[bytes]] = link.out
        q = out.get(addr)
        if q is None:
            out[addr] = [data]
        else:
            q.append(data)

    def grant(self, bridge: Any, link: Any, addr: Any) -> None:
        """A setpoint from ``addr`` on ``link`` was just applied: grant its quantum."""
        if not self.pipeline:
            self.run_quantum(bridge)
            self.tick(link, addr, self.ap.time_us)
            self.flush()
            return
        # pipelined: with nothing held (the first setpoint, or after an idle grant) the quantum
        # is run first, as in strict lockstep
        if self.held is None:
            self.run_quantum(bridge)
            self.tick(link, addr, self.ap.time_us)
            self.flush()
        else:
            self._send_held(link, addr)
        self._run_ahead(bridge)

    def _send_held(self, link: Any, addr: Any) -> None:
        """Pipelined: send the quantum computed ahead and its tick (the client computes its
        next setpoint from here on)."""
        held = self.held
        assert held is not None
        self.held = None
        restore(held)
        self.tick(link, addr, self.held_tick_us)
        self.flush()

    def _run_ahead(self, bridge: Any) -> None:
        """Pipelined: run the next quantum with the setpoint now applied, holding its output."""
        self.run_quantum(bridge)
        links = self.links
        self.held = [(lk, lk.out) for lk in links]
        for lk in links:
            lk.out = {}
        self.held_tick_us = self.ap.time_us

    def release(self) -> None:
        """Pipelined: send what the quantum computed ahead produced, without a tick (before
        the emulator grants itself time, and at close)."""
        held = self.held
        if held is not None:
            self.held = None
            restore(held)
            self.flush()

    # --- the client's datagram -------------------------------------------------------------

    def datagram(self, bridge: Any, link: Any, data: bytes, addr: Any) -> bool:
        """Handle ``data`` when it is one SET_ATTITUDE_TARGET for us that is applied as it is
        (no fault injection on, a known or a ninth talker); False, with nothing done, for
        anything else."""
        payload = single_frame_payload(data, _SET_ATTITUDE_TARGET, self.att_crc_extra)
        if payload is None:
            return False
        if not bridge.faults.quiet():
            return False
        peers: dict[Any, float] = link.peers
        if len(peers) >= MAX_PEERS and addr not in peers:
            return False  # the general path forgets the oldest talker
        ahead = self.pipeline and self.held is not None
        if ahead:
            # what is held does not depend on this setpoint: send it before decoding this one,
            # once the datagram is known to grant a quantum (addressed to us or to all)
            target = payload[_TARGET_SYSTEM] if len(payload) > _TARGET_SYSTEM else 0
            if target != 0 and target != self.sysid:
                return False
            self._send_held(link, addr)
        sp = attitude_target(payload, self.sysid)
        if not ahead and (sp is None or isinstance(sp, str)):
            return False  # not for us, or rejected with a STATUSTEXT: the general path
        now = time.monotonic()
        peers[addr] = now
        link.rx_frames += 1
        ap = self.ap
        if isinstance(sp, str):
            bridge._reject_setpoint(sp)  # as the general path: still proof of life and time
        else:
            ap.setpoint = sp
        ap.commander.setpoint_received(ap.time_s)
        bridge.setpoints_received += 1
        bridge._last_setpoint_wall = now
        if ahead:
            self._run_ahead(bridge)
        else:
            self.grant(bridge, link, addr)
        return True


# The compiled twin (mypyc, built by setup.py from this very file) when it is present and
# current; this module's own definitions otherwise (quadinv_mav/native.py).
NATIVE = native.bind_twin(globals(), ("Lockstep", "flush_link", "restore"))
