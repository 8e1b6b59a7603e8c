"""Pure parts of the MQTT package: URLs, topics, slots, backoff, ledger, JSON, fleet view."""

from __future__ import annotations

import json
import math
import random
import re
from pathlib import Path

import pytest

from quadinv_mav.config.spec import ConfigError
from quadinv_mav.control.types import ControlOutput, Reference
from quadinv_mav.mqtt.backoff import Backoff
from quadinv_mav.mqtt.jsonio import encode_json
from quadinv_mav.mqtt.ledger import AckLedger
from quadinv_mav.mqtt.monitor import FleetView, render_table
from quadinv_mav.mqtt.payloads import control_payload, state_payload
from quadinv_mav.mqtt.settings import BrokerSettings, TlsOptions, UrlOptions, parse_broker_url
from quadinv_mav.mqtt.slots import LatestSlots
from quadinv_mav.mqtt.topics import VehicleTopics, split_vehicle_topic


def test_broker_urls_give_host_port_credentials_and_tls() -> None:
    b = parse_broker_url("mqtt://localhost")
    assert (b.host, b.port, b.username, b.tls) == ("localhost", 1883, None, None)
    b = parse_broker_url("mqtts://pilot:s%40cret@broker.example:9000")
    assert (b.host, b.port, b.username, b.password) == ("broker.example", 9000, "pilot", "s@cret")
    assert b.tls == TlsOptions() and b.describe() == "mqtts://broker.example:9000"
    assert parse_broker_url("mqtts://h").port == 8883
    b = parse_broker_url("mqtt://u:p@h:1", username="v", password="q",
                         tls=TlsOptions(insecure=True))
    assert (b.username, b.password, b.tls) == ("v", "q", TlsOptions(insecure=True))


def pem_files(folder: Path, *names: str) -> list[str]:
    """Files that exist (parsing a URL checks that; their content is checked on connect)."""
    for name in names:
        (folder / name).write_text("-----BEGIN CERTIFICATE-----\n")
    return [str(folder / n) for n in names]


def test_password_and_ca_file_can_come_from_the_environment(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    (ca,) = pem_files(tmp_path, "ca.pem")
    monkeypatch.setenv("QUADINV_MQTT_PASSWORD", "from env")
    monkeypatch.setenv("QUADINV_MQTT_CA_FILE", ca)
    b = parse_broker_url("mqtts://pilot@h")
    assert (b.username, b.password, b.tls) == ("pilot", "from env", TlsOptions(ca))
    assert parse_broker_url("mqtt://h").password is None  # no user: no password
    assert parse_broker_url("mqtt://pilot:url@h").password == "url"
    assert parse_broker_url("mqtts://h", tls=TlsOptions(insecure=True)).tls == \
        TlsOptions(insecure=True)


def test_the_url_query_carries_prefix_rates_and_tls_files(tmp_path: Path) -> None:
    b = parse_broker_url("mqtt://h:1884/?prefix=lab/quadinv&state_hz=20&stats_hz=0.5")
    assert (b.host, b.port, b.tls) == ("h", 1884, None)
    assert b.options == UrlOptions("lab/quadinv", state_hz=20.0, stats_hz=0.5)
    ca, cert, key, other = pem_files(tmp_path, "ca.pem", "c.pem", "k.pem", "b.pem")
    b = parse_broker_url(f"mqtt://h?ca_file={ca}&cert_file={cert}&key_file={key}")
    assert (b.port, b.tls) == (8883, TlsOptions(ca, cert, key))
    assert parse_broker_url("mqtts://h?tls_insecure=true").tls == TlsOptions(insecure=True)
    # explicit options win over the URL's
    assert parse_broker_url(f"mqtts://h?ca_file={ca}", tls=TlsOptions(other)).tls == \
        TlsOptions(other)
    assert parse_broker_url("mqtt://h").options == UrlOptions()
    # a file that is not there is an error when the URL is read, before any connection
    with pytest.raises(ConfigError, match=re.escape("mqtt tls cert_file: '/no/c.pem' is not")):
        parse_broker_url(f"mqtts://h?ca_file={ca}&cert_file=/no/c.pem")


@pytest.mark.parametrize(("url", "msg"), [
    ("localhost:1883", "is not mqtt://"), ("http://h", "scheme 'http'"),
    ("mqtt://h:99999", "invalid port"), ("mqtt://:1883", "no host"),
    ("mqtt://h/topic", "must not have a path"), ("mqtt://:pw@h", "without a username"),
    ("mqtt://[::1", "Invalid IPv6 URL"),
    ("mqtt://h?colour=red", "mqtt url colour: unknown option"),
    ("mqtt://h?password=x", "mqtt url password: unknown option"),
    ("mqtt://h?state_hz=fast", "mqtt url state_hz: 'fast' is not a number"),
    ("mqtt://h?state_hz=nan", "mqtt url state_hz: nan Hz must be in"),
    ("mqtt://h?control_hz=0", "mqtt url control_hz: 0.0 Hz must be in"),
    ("mqtt://h?stats_hz=1&stats_hz=2", "mqtt url stats_hz: given twice"),
    ("mqtt://h?prefix=a/%2B", "prefix: '\\+' must be"),
    ("mqtt://h?prefix", "is not key=value"),
    ("mqtts://h?tls_insecure=maybe", "tls_insecure: 'maybe' must be true or false"),
])
def test_bad_broker_urls_are_config_errors(url: str, msg: str) -> None:
    with pytest.raises(ConfigError, match=msg):
        parse_broker_url(url)


def test_errors_about_a_url_never_repeat_its_password() -> None:
    with pytest.raises(ConfigError) as info:
        parse_broker_url("mqtt://pilot:hunter2@h:99999")
    assert "hunter2" not in str(info.value) and "pilot:***@h:99999" in str(info.value)


def test_a_missing_or_bad_certificate_file_is_an_error_naming_it(tmp_path: Path) -> None:
    from quadinv_mav.mqtt.connection import MqttLink
    with pytest.raises(ConfigError, match=re.escape(
            "mqtt tls ca_file: '/no/such/ca.pem' is not a readable file")):
        MqttLink(BrokerSettings("h", 8883, tls=TlsOptions("/no/such/ca.pem")), client_id="t")
    not_pem = tmp_path / "ca.pem"
    not_pem.write_text("hello")
    with pytest.raises(ConfigError, match="mqtt tls: cannot load certificates"):
        MqttLink(parse_broker_url("mqtts://h", tls=TlsOptions(str(not_pem))), client_id="t")


@pytest.mark.parametrize("vid", ["", "a/b", "sys+", "#", "with space", "x" * 65])
def test_vehicle_ids_must_be_one_literal_topic_level(vid: str) -> None:
    with pytest.raises(ConfigError, match="vehicle_id"):
        VehicleTopics("quadinv", vid)


def test_topics_and_their_inverse() -> None:
    t = VehicleTopics("lab/quadinv", "sys7")
    assert (t.cmd, t.ack, t.status, t.topic("state")) == (
        "lab/quadinv/sys7/cmd", "lab/quadinv/sys7/ack", "lab/quadinv/sys7/status",
        "lab/quadinv/sys7/state")
    assert split_vehicle_topic("lab/quadinv", t.topic("stats")) == ("sys7", "stats")
    assert split_vehicle_topic("lab/quadinv", "lab/quadinv/sys7") is None
    assert split_vehicle_topic("quadinv", "other/sys7/state") is None
    with pytest.raises(ConfigError, match="prefix"):
        VehicleTopics("bad/+", "sys1")


def test_slots_send_the_latest_value_at_most_at_the_rate() -> None:
    slots = LatestSlots({"s": 10.0, "f": 100.0}, {"s": True})
    sent: dict[str, list[tuple[float, int]]] = {"s": [], "f": []}
    # 2 s of a 1 kHz producer, the publisher polling every ms.
    for k in range(2000):
        now = k / 1000.0
        slots.put("s", {"k": k})
        slots.put("f", {"k": k})
        for name, value, retain in slots.take_due(now):
            sent[name].append((now, value["k"]))
            assert retain is (name == "s")
    assert len(sent["s"]) in (20, 21) and len(sent["f"]) in (200, 201)
    gaps = [b[0] - a[0] for a, b in zip(sent["s"], sent["s"][1:], strict=False)]
    assert min(gaps) >= 0.1 - 0.001 - 1e-9  # on the 10 Hz grid, to the 1 ms poll
    assert max(gaps) <= 0.1 + 0.001 + 1e-9
    assert all(now * 1000 == k for now, k in sent["s"])  # always the newest value
    # every value but those sent and the last one (still waiting) was replaced unsent
    assert slots.counts()["s"]["superseded"] == 2000 - len(sent["s"]) - 1


def test_slots_wait_for_a_new_value_and_restart_their_grid_after_a_gap() -> None:
    slots = LatestSlots({"s": 10.0}, {})
    assert slots.delay_s(0.0) is None
    slots.put("s", {"v": 1})
    assert slots.take_due(5.0) == [("s", {"v": 1}, False)]
    assert slots.take_due(5.01) == []  # nothing new
    slots.put("s", {"v": 2})
    assert slots.delay_s(5.02) == pytest.approx(0.08)
    assert slots.take_due(5.05) == []
    assert slots.take_due(5.1) == [("s", {"v": 2}, False)]
    slots.put("unknown", {})
    assert slots.unknown == 1
    with pytest.raises(ValueError, match="rate"):
        LatestSlots({"s": 0.0}, {})


def test_backoff_grows_with_jitter_up_to_its_cap_and_resets() -> None:
    b = Backoff(initial_s=0.1, max_s=2.0, rng=random.Random(1))
    delays = [b.next_delay_s() for _ in range(10)]
    caps = [min(2.0, 0.1 * 2**i) for i in range(10)]
    assert all(c / 2 <= d <= c for d, c in zip(delays, caps, strict=True))
    assert len(set(delays)) == 10  # jittered
    b.reset()
    assert 0.05 <= b.next_delay_s() <= 0.1
    with pytest.raises(ValueError):
        Backoff(initial_s=3.0, max_s=2.0)


def test_ledger_remembers_the_latest_ids_and_tells_int_from_str() -> None:
    led = AckLedger(capacity=2)
    led.record(1, b"a", {"id": 1})
    led.record("1", b"b", {"id": "1"})
    assert led.lookup(1) == (b"a", {"id": 1}) and led.lookup("1") == (b"b", {"id": "1"})
    led.record(3, b"c", {"id": 3})
    assert led.lookup(1) is None and len(led) == 2


def test_encoding_turns_non_finite_floats_into_null() -> None:
    assert json.loads(encode_json({"a": (1.0, math.nan), "b": {"c": -math.inf}, "d": "x"})) == \
        {"a": [1.0, None], "b": {"c": None}, "d": "x"}


def test_state_and_control_payloads_carry_units_and_frames_in_their_names() -> None:
    s = state_payload(t_s=1.0, position_ned_m=(1.0, 2.0, -3.0), velocity_ned_m_s=(0.0, 0.0, 0.0),
                      q_ned_frd=(math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)),
                      mode="OFFBOARD", armed=True, battery_v=15.2)
    assert s["euler_deg"] == [0.0, 0.0, 90.0] and s["battery_v"] == 15.2
    out = ControlOutput(thrust_n=9.81, tau_nm=(0.0, 0.1, 0.0), eta_d_rad=(0.0, 0.0, 0.0),
                        eta_d_dot_rad_s=(0.0, 0.0, 0.0), eta_d_ddot_rad_s2=(0.0, 0.0, 0.0),
                        eta_ddot_cmd_rad_s2=(0.0, 0.0, 0.0), r1=(0.1, 0.2, 0.3, 0.4),
                        r2=(0.5, 0.6), v_r=(0.7, 0.8), rotor_speed_sum_rad_s=0.0,
                        thrust_saturated=True)
    c = control_payload(t_s=1.0, output=out, reference=Reference(pos_nwu_m=(1.0, 2.0, 3.0)),
                        position_ned_m=(1.0, -2.0, -2.0))
    assert c["ref_position_ned_m"] == [1.0, -2.0, -3.0]  # NWU (1, 2, 3) is NED (1, -2, -3)
    assert c["position_error_m"] == 1.0 and c["thrust_saturated"] is True
    assert (c["r1_z_nwu_m_s"], c["r1_eta_paper_rad_s"]) == (0.1, [0.2, 0.3, 0.4])
    assert (c["r2_xy_nwu_m_s"], c["v_r_paper_rad_s2"]) == ([0.5, 0.6], [0.7, 0.8])
    unitless = {"thrust_saturated", "tilt_saturated", "integrator_frozen"}
    units = ("_m", "_m_s", "_s", "_n", "_nm", "_rad", "_rad_s", "_rad_s2")
    assert all(k.endswith(units) for k in set(c) - unitless), sorted(c)
    json.dumps(c, allow_nan=False)


def test_fleet_view_keeps_one_row_per_vehicle_and_ignores_garbage() -> None:
    v = FleetView("quadinv")
    v.ingest("quadinv/b/state", json.dumps({"sent_unix_s": 100.0, "mode": "HOLD", "armed": False,
                                            "position_ned_m": [1, 2, "x"]}))
    v.ingest("quadinv/a/status", b'{"status": "online"}')
    v.ingest("quadinv/a/stats", b'{"loop_rate_hz": NaN}')
    v.ingest("quadinv/a/control", b'{"position_error_m": 0.5}')
    v.ingest("quadinv/a/cmd", b'{"id": 1}')
    v.ingest("elsewhere/a/state", b"{}")
    rows = v.rows(now_unix_s=102.5)
    assert [r["vehicle_id"] for r in rows] == ["a", "b"]
    assert rows[0]["status"] == "online" and rows[0]["error_m"] == 0.5
    assert rows[0]["loop_rate_hz"] is None and v.bad_payloads == 1
    assert rows[1]["state_age_s"] == 2.5 and rows[1]["position_ned_m"] == [1.0, 2.0, None]
    table = render_table(rows)
    assert table.splitlines()[0].split() == ["vehicle", "status", "age_s", "mode", "armed",
                                             "position_ned_m", "error_m", "loop_hz"]
    assert "(1.0, 2.0, -)" in table and render_table([]) == "no vehicles seen"


@pytest.mark.parametrize(("kwargs", "msg"), [
    ({"state_hz": 0.0}, "state_hz: 0.0 Hz must be in"), ({"control_hz": math.nan}, "control_hz"),
    ({"stats_hz": True}, "stats_hz"), ({"connect_timeout_s": -1}, "connect_timeout_s"),
])
def test_adapter_options_are_validated_naming_the_field(kwargs: dict[str, object],
                                                        msg: str) -> None:
    from mqtt_testkit import FencedCommander

    from quadinv_mav.mqtt.adapter import MqttAdapter
    with pytest.raises(ConfigError, match=msg):
        MqttAdapter("mqtt://localhost", "sys1", FencedCommander(), **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="vehicle_id"):
        MqttAdapter("mqtt://localhost", "sys/1", FencedCommander())


def test_the_adapter_takes_prefix_and_rates_from_the_url_unless_given() -> None:
    from mqtt_testkit import FencedCommander

    from quadinv_mav.mqtt.adapter import MqttAdapter
    from quadinv_mav.mqtt.ground_truth import GroundTruthPublisher
    url = "mqtt://localhost?prefix=lab/q&state_hz=20&stats_hz=2"
    a = MqttAdapter(url, "sys1", FencedCommander())
    assert a.topics.cmd == "lab/q/sys1/cmd"
    assert a.rates_hz == {"state": 20.0, "control": 10.0, "stats": 2.0}
    b = MqttAdapter(url, "sys1", FencedCommander(), prefix="other", state_hz=5.0)
    assert b.topics.cmd == "other/sys1/cmd"
    assert b.rates_hz == {"state": 5.0, "control": 10.0, "stats": 2.0}
    c = MqttAdapter("mqtt://localhost", "sys1", FencedCommander())
    assert c.topics.cmd == "quadinv/sys1/cmd"
    assert c.rates_hz == {"state": 10.0, "control": 10.0, "stats": 1.0}
    assert GroundTruthPublisher(url, "sys1").topic == "lab/q/sys1/ground_truth"


async def test_cancel_and_wait_ends_a_task_that_swallowed_a_cancellation() -> None:
    """What Python 3.11's asyncio.wait_for may do inside aiomqtt (python/cpython#86296)."""
    import asyncio

    from quadinv_mav.mqtt.connection import cancel_and_wait
    swallowed = []

    async def stubborn() -> None:
        while True:
            try:
                await asyncio.sleep(10)
            except asyncio.CancelledError:
                if swallowed:
                    raise
                swallowed.append(True)  # carries on, as after a lost cancellation

    task = asyncio.create_task(stubborn())
    await asyncio.sleep(0)
    async with asyncio.timeout(5):
        await cancel_and_wait(task, retry_s=0.01)
    assert task.cancelled() and swallowed == [True]
