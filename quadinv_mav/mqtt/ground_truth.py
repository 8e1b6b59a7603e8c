"""The emulator's ground truth on ``<prefix>/<vehicle>/ground_truth`` (retained, QoS 0).

``GroundTruthPublisher`` is an async context manager; the emulator calls ``publish(...)``
(never blocks, latest value wins) as often as it likes, and the link sends at ``rate_hz``.
Use the same vehicle id as the flight's adapter so the monitor puts both in one row; the
prefix, when not given, is the URL's ``?prefix=`` (else ``quadinv``), like the adapter's.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Mapping
from typing import Any

from quadinv_mav.frames import Quat, Vec3
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.connection import MqttLink, cancel_and_wait
from quadinv_mav.mqtt.payloads import ground_truth_payload
from quadinv_mav.mqtt.settings import TlsOptions, check_positive, parse_broker_url
from quadinv_mav.mqtt.topics import DEFAULT_PREFIX, VehicleTopics

log = logging.getLogger(__name__)


class GroundTruthPublisher:
    def __init__(
        self,
        url: str,
        vehicle_id: str,
        *,
        prefix: str | None = None,
        rate_hz: float = 10.0,
        username: str | None = None,
        password: str | None = None,
        tls: TlsOptions | None = None,
        connect_timeout_s: float = 5.0,
        backoff: Backoff | None = None,
    ) -> None:
        check_positive("rate_hz", rate_hz, "Hz", 1000.0)
        check_positive("connect_timeout_s", connect_timeout_s, "s", 3600.0)
        broker = parse_broker_url(url, username=username, password=password, tls=tls)
        prefix = prefix if prefix is not None else broker.options.prefix or DEFAULT_PREFIX
        self.topics = VehicleTopics(prefix, vehicle_id)
        self.topic = self.topics.topic("ground_truth")
        self.vehicle_id = vehicle_id
        self._connect_timeout_s = connect_timeout_s
        self.link = MqttLink(
            broker,
            client_id=f"quadinv-{prefix.replace('/', '-')}-{vehicle_id}-truth",
            latest={self.topic: (rate_hz, True)},
            stamp=self._stamp,
            persistent=False,
            backoff=backoff,
        )
        self._runner: asyncio.Task[None] | None = None

    def _stamp(self, raw: Mapping[str, Any]) -> Mapping[str, Any]:
        # The payload is built here, at the publish rate, not at every emulator step.
        return {**ground_truth_payload(**raw), "vehicle_id": self.vehicle_id,
                "sent_unix_s": round(time.time(), 3)}

    def publish(self, *, t_s: float, position_ned_m: Vec3, velocity_ned_m_s: Vec3,
                q_ned_frd: Quat, omega_frd_rad_s: Vec3) -> None:
        """Offer the newest true state (t_s: simulated time, s); returns at once."""
        self.link.put_latest(self.topic, {
            "t_s": t_s, "position_ned_m": position_ned_m, "velocity_ned_m_s": velocity_ned_m_s,
            "q_ned_frd": q_ned_frd, "omega_frd_rad_s": omega_frd_rad_s})

    async def __aenter__(self) -> GroundTruthPublisher:
        self._runner = asyncio.create_task(self.link.run(), name=f"mqtt-truth-{self.vehicle_id}")
        try:
            await self.link.wait_connected(self._connect_timeout_s)
        except BaseException:
            await self._stop()
            raise
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self._stop()

    async def _stop(self) -> None:
        if self._runner is not None:
            runner, self._runner = self._runner, None
            await self.link.stop()
            await cancel_and_wait(runner)
