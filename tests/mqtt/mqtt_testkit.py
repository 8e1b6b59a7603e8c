"""Test kit: a real mosquitto broker (free port, generated config, persistence on),
a small commander that really validates (geofence, speed limit) and records what it
applied, and helpers to send a command and wait for its ack.
"""

from __future__ import annotations

import asyncio
import contextlib
import getpass
import json
import math
import os
import shutil
import socket
import ssl
import subprocess
import threading
import time
from collections.abc import AsyncIterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import aiomqtt

from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.offboard.interfaces import (
    AbortCommand,
    Command,
    CommandResult,
    GotoCommand,
    HoldCommand,
    LandCommand,
    MissionCommand,
)

MOSQUITTO = shutil.which("mosquitto") or "/usr/sbin/mosquitto"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_test_certificates(workdir: Path) -> Path:
    """A throwaway CA and a server certificate for 127.0.0.1; returns the CA file."""
    def ssl_cmd(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=workdir)
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    ssl_cmd("req", "-x509", *ec, "-keyout", "ca.key", "-out", "ca.crt", "-days", "2",
            "-subj", "/CN=quadinv test CA")
    ssl_cmd("req", *ec, "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=127.0.0.1")
    (workdir / "san.ext").write_text("subjectAltName=IP:127.0.0.1\n")
    ssl_cmd("x509", "-req", "-in", "server.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
            "-CAcreateserial", "-out", "server.crt", "-days", "2", "-extfile", "san.ext")
    return workdir / "ca.crt"


def make_client_certificate(workdir: Path) -> tuple[Path, Path]:
    """A client certificate signed by the throwaway CA of ``make_test_certificates``."""
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for args in (["req", *ec, "-keyout", "client.key", "-out", "client.csr",
                  "-subj", "/CN=quadinv test vehicle"],
                 ["x509", "-req", "-in", "client.csr", "-CA", "ca.crt", "-CAkey", "ca.key",
                  "-CAcreateserial", "-out", "client.crt", "-days", "2"]):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=workdir)
    return workdir / "client.crt", workdir / "client.key"


class GatedBackoff(Backoff):
    """Retries only once the test opens the gate, so events happen in a known order.

    The link runs in the adapter's own thread and event loop, the test in its own: ``gate``
    and ``waiting`` are thread-safe events the test sets, clears and waits for with
    ``await backoff.wait_waiting()``."""

    def __init__(self) -> None:
        super().__init__(initial_s=0.01, max_s=0.05)
        self.gate = threading.Event()
        self.gate.set()
        self.waiting = threading.Event()

    async def sleep(self, delay_s: float) -> None:
        self.waiting.set()
        # in bounded waits, so a link stopped while the gate is shut leaves no thread behind
        while not await asyncio.to_thread(self.gate.wait, 0.1):
            pass
        await asyncio.sleep(delay_s)

    async def wait_waiting(self, timeout_s: float = 10.0) -> None:
        if not await asyncio.to_thread(self.waiting.wait, timeout_s):
            raise TimeoutError("the link did not start waiting to reconnect")


class Broker:
    """A mosquitto process we start, stop and restart on the same port and data directory."""

    def __init__(self, workdir: Path, *, users: dict[str, str] | None = None,
                 tls: bool = False, require_certificate: bool = False,
                 extra_conf: tuple[str, ...] = (), nice: int = 0) -> None:
        self.workdir = workdir
        self.port = free_port()
        self.proc: subprocess.Popen[bytes] | None = None
        self.conf = workdir / "mosquitto.conf"
        self.log = workdir / "mosquitto.log"
        self.users = dict(users or {})
        self.tls = tls
        self.nice = nice
        """Niceness added to the broker process (a broker that stands for another machine)."""
        (workdir / "data").mkdir(exist_ok=True)
        lines = [
            f"listener {self.port} 127.0.0.1",
            # As root, mosquitto would drop to user "mosquitto", who cannot write in tmp_path.
            *([f"user {getpass.getuser()}"] if os.geteuid() == 0 else []),
            "persistence true",
            f"persistence_location {workdir / 'data'}/",
            f"log_dest file {self.log}",
            "log_type all",
            "set_tcp_nodelay true",
            *extra_conf,
        ]
        if self.users:
            pwfile = workdir / "passwd"
            pwfile.write_text("")
            for user, pw in self.users.items():
                subprocess.run(["mosquitto_passwd", "-b", str(pwfile), user, pw], check=True,
                               capture_output=True)
            lines += ["allow_anonymous false", f"password_file {pwfile}"]
        else:
            lines.append("allow_anonymous true")
        if tls:
            self.ca_file = make_test_certificates(workdir)
            lines += [f"cafile {self.ca_file}", f"certfile {workdir / 'server.crt'}",
                      f"keyfile {workdir / 'server.key'}"]
            if require_certificate:  # mutual TLS: clients must show a certificate of our CA
                self.client_cert, self.client_key = make_client_certificate(workdir)
                lines.append("require_certificate true")
        self.conf.write_text("\n".join(lines) + "\n")

    def client(self, **kw: Any) -> aiomqtt.Client:
        """A plain test client for this broker (TLS and the first user when configured)."""
        if self.tls:
            kw.setdefault("tls_context", ssl.create_default_context(cafile=str(self.ca_file)))
        if self.users:
            user, pw = next(iter(self.users.items()))
            kw.setdefault("username", user)
            kw.setdefault("password", pw)
        kw.setdefault("socket_options", ((socket.IPPROTO_TCP, socket.TCP_NODELAY, 1),))
        return aiomqtt.Client("127.0.0.1", self.port, protocol=aiomqtt.ProtocolVersion.V5, **kw)

    @property
    def url(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://127.0.0.1:{self.port}"

    def start(self) -> None:
        assert self.proc is None
        nice = self.nice
        self.proc = subprocess.Popen([MOSQUITTO, "-c", str(self.conf)],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     preexec_fn=(lambda: os.nice(nice) and None) if nice
                                     else None)
        deadline = time.monotonic() + 10.0
        while True:
            if self.proc.poll() is not None:
                err = self.proc.stderr.read().decode() if self.proc.stderr else ""
                raise RuntimeError(f"mosquitto exited: {err} {self._log_tail()}")
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    return
            except OSError:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"mosquitto not listening: {self._log_tail()}") from None
                time.sleep(0.02)

    def stop(self) -> None:
        if self.proc is None:
            return
        self.proc.terminate()  # SIGTERM: mosquitto saves its persistence file
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
        if self.proc.stderr:
            self.proc.stderr.close()
        self.proc = None

    def _log_tail(self) -> str:
        try:
            return self.log.read_text()[-2000:]
        except OSError:
            return ""


@dataclass
class FencedCommander:
    """A commander with a real geofence and speed limit; records every applied command."""

    vehicle_id: str = "sys1"
    fence_half_width_m: float = 50.0
    max_altitude_m: float = 40.0
    max_speed_m_s: float = 8.0
    applied: list[Command] = field(default_factory=list)
    submitted: int = 0

    def _inside(self, p: tuple[float, float, float]) -> bool:
        return (abs(p[0]) <= self.fence_half_width_m and abs(p[1]) <= self.fence_half_width_m
                and -self.max_altitude_m <= p[2] <= 0.0)

    async def submit(self, command: Command) -> CommandResult:
        self.submitted += 1
        await asyncio.sleep(0)  # a real flight hands over to its loop
        if isinstance(command, GotoCommand):
            if not all(math.isfinite(v) for v in command.position_ned_m):
                return CommandResult(False, "position_ned_m: not finite")
            if not self._inside(command.position_ned_m):
                return CommandResult(False, f"position_ned_m {command.position_ned_m} is "
                                            "outside the geofence")
            if command.speed_m_s is not None and command.speed_m_s > self.max_speed_m_s:
                return CommandResult(False, f"speed_m_s {command.speed_m_s} > limit "
                                            f"{self.max_speed_m_s}")
        elif isinstance(command, MissionCommand):
            for i, seg in enumerate(command.mission["segment"]):
                p = seg.get("to_position_ned_m")
                if p is not None and not self._inside(tuple(p)):
                    return CommandResult(False, f"mission.segment[{i}] leaves the geofence")
        elif not isinstance(command, HoldCommand | LandCommand | AbortCommand):
            return CommandResult(False, f"unknown command {command!r}")
        self.applied.append(command)
        return CommandResult(True)


class GatedCommander(FencedCommander):
    """A FencedCommander that holds each command until ``gate`` is set; ``entered`` tells
    that one has arrived (a commander busy for as long as a test wants)."""

    def __init__(self) -> None:
        super().__init__()
        self.gate = asyncio.Event()
        self.entered = asyncio.Event()

    async def submit(self, command: Command) -> CommandResult:
        self.entered.set()
        await self.gate.wait()
        return await super().submit(command)

class AckWaiter:
    """Subscribes to acks (and anything else) and lets a test wait for specific messages."""

    def __init__(self, client: aiomqtt.Client) -> None:
        self.client = client
        self.messages: list[tuple[str, Any, bool]] = []
        self.qos: list[int] = []
        """The QoS each of ``messages`` was delivered with (the lower of publish and subscribe)."""
        self._new = asyncio.Event()

    async def pump(self) -> None:
        async for m in self.client.messages:
            try:
                body = json.loads(m.payload) if isinstance(m.payload, bytes | str) else None
            except ValueError:
                body = m.payload
            self.qos.append(int(m.qos))
            self.messages.append((str(m.topic), body, bool(m.retain)))
            self._new.set()

    async def wait_for(self, pred: Any, timeout_s: float = 10.0) -> tuple[str, Any, bool]:
        async with asyncio.timeout(timeout_s):
            while True:
                for msg in self.messages:
                    if pred(msg):
                        return msg
                self._new.clear()
                await self._new.wait()

    def acks(self, topic: str) -> list[dict[str, Any]]:
        return [b for t, b, _ in self.messages if t == topic]

    async def ack_for(self, topic: str, cid: Any, timeout_s: float = 10.0) -> dict[str, Any]:
        msg = await self.wait_for(
            lambda m: m[0] == topic and isinstance(m[1], dict) and m[1].get("id") == cid,
            timeout_s)
        return msg[1]  # type: ignore[no-any-return]


@contextlib.asynccontextmanager
async def observer(broker: Broker, *topics: str,
                   **client_kw: Any) -> AsyncIterator[tuple[aiomqtt.Client, AckWaiter]]:
    async with broker.client(**client_kw) as client:
        for t in topics:
            await client.subscribe(t, qos=1)
        waiter = AckWaiter(client)
        task = asyncio.create_task(waiter.pump(), name="test-observer")
        try:
            yield client, waiter
        finally:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, aiomqtt.MqttError):
                await task
