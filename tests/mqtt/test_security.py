"""TLS and username/password against a real mosquitto configured for them."""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
from mqtt_testkit import Broker, FencedCommander, observer

from quadinv_mav.mqtt.adapter import MqttAdapter
from quadinv_mav.mqtt.connection import MqttConnectError
from quadinv_mav.mqtt.settings import TlsOptions
from quadinv_mav.offboard.interfaces import HoldCommand

pytestmark = [pytest.mark.io, pytest.mark.mqtt]


@pytest.fixture
def secure_broker(tmp_path: Path) -> Iterator[Broker]:
    for tool in ("openssl", "mosquitto_passwd"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is not installed (apt-get install -y openssl mosquitto)")
    b = Broker(tmp_path, users={"pilot": "s3cret pass"}, tls=True)
    b.start()
    try:
        yield b
    finally:
        b.stop()


async def test_commands_work_over_tls_with_a_password(secure_broker: Broker,
                                                      commander: FencedCommander) -> None:
    tls = TlsOptions(ca_file=str(secure_broker.ca_file))
    async with observer(secure_broker, "quadinv/sys1/ack") as (client, obs), \
            MqttAdapter(secure_broker.url, "sys1", commander, tls=tls, username="pilot",
                        password="s3cret pass"):
        await client.publish("quadinv/sys1/cmd", json.dumps({"id": 1, "command": "hold"}), qos=1)
        ack = await obs.ack_for("quadinv/sys1/ack", 1)
    assert ack["status"] == "accepted" and commander.applied == [HoldCommand()]


async def test_the_password_and_ca_can_come_from_the_environment(
        secure_broker: Broker, commander: FencedCommander, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("QUADINV_MQTT_PASSWORD", "s3cret pass")
    monkeypatch.setenv("QUADINV_MQTT_CA_FILE", str(secure_broker.ca_file))
    url = f"mqtts://pilot@127.0.0.1:{secure_broker.port}"  # what `fly --mqtt` is given
    async with MqttAdapter(url, "sys1", commander, connect_timeout_s=5.0) as adapter:
        assert adapter.link.connected.is_set()


async def test_a_wrong_password_is_a_clear_connect_error(secure_broker: Broker,
                                                         commander: FencedCommander) -> None:
    tls = TlsOptions(ca_file=str(secure_broker.ca_file))
    expected = r"mqtts://127\.0\.0\.1:\d+ within 1 s \(\[code:135\] Not authorized\)"
    with pytest.raises(MqttConnectError, match=expected):
        async with MqttAdapter(secure_broker.url, "sys1", commander, tls=tls,
                               username="pilot", password="wrong", connect_timeout_s=1.0):
            pass


async def test_an_untrusted_certificate_is_refused_unless_insecure(
        secure_broker: Broker, commander: FencedCommander) -> None:
    url = f"mqtts://pilot:s3cret%20pass@127.0.0.1:{secure_broker.port}"
    with pytest.raises(MqttConnectError, match=r"CERTIFICATE_VERIFY_FAILED|certificate verify"):
        async with MqttAdapter(url, "sys1", commander, connect_timeout_s=1.0):
            pass
    async with MqttAdapter(url, "sys1", commander, tls=TlsOptions(insecure=True)) as adapter:
        assert adapter.link.connected.is_set()


async def test_mutual_tls_with_a_client_certificate_given_in_the_url(
        tmp_path: Path, commander: FencedCommander) -> None:
    for tool in ("openssl", "mosquitto_passwd"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} is not installed (apt-get install -y openssl mosquitto)")
    broker = Broker(tmp_path, tls=True, require_certificate=True)
    broker.start()
    try:
        base = f"mqtts://127.0.0.1:{broker.port}?ca_file={broker.ca_file}"
        # paho only logs the broker's TLS alert; the error still says what went wrong
        with pytest.raises(MqttConnectError, match=r"within 1 s \(.*CERTIFICATE_REQUIRED"):
            async with MqttAdapter(base, "sys1", commander, connect_timeout_s=1.0):
                pass
        url = f"{base}&cert_file={broker.client_cert}&key_file={broker.client_key}"
        async with observer(broker, "quadinv/sys1/ack",
                            tls_context=TlsOptions(str(broker.ca_file), str(broker.client_cert),
                                                   str(broker.client_key)).context()) \
                as (client, obs), MqttAdapter(url, "sys1", commander):
            await client.publish("quadinv/sys1/cmd", json.dumps({"id": 1, "command": "hold"}),
                                 qos=1)
            ack = await obs.ack_for("quadinv/sys1/ack", 1)
    finally:
        broker.stop()
    assert ack["status"] == "accepted" and commander.applied == [HoldCommand()]
