"""Broker connection settings: `mqtt://` / `mqtts://` URLs, credentials, TLS, topic names.

``mqtt://[user[:password]@]host[:port][?options]`` (default port 1883) or ``mqtts://...`` (TLS,
default port 8883). The query may carry the options of every tool that takes a broker URL
(``fly``/``demo``/``sim --mqtt``, ``mqtt-monitor``): ``prefix``, ``state_hz``, ``control_hz``,
``stats_hz``, ``ca_file``, ``cert_file``, ``key_file``, ``tls_insecure`` (see
:data:`URL_OPTIONS`); a tool ignores the ones that do not concern it, an unknown key is an
error. Explicit keyword options override what the URL says; a user name without a
password takes ``$QUADINV_MQTT_PASSWORD``, and ``mqtts://`` without TLS options trusts
``$QUADINV_MQTT_CA_FILE`` (else the system store). Error messages never repeat a password.
Vehicle ids and prefixes are validated so that they are one literal MQTT topic level each
(no ``/``, ``+``, ``#``).
"""

from __future__ import annotations

import os
import re
import ssl
from dataclasses import dataclass
from urllib.parse import parse_qsl, unquote, urlsplit

from quadinv_mav.config.spec import ConfigError

PASSWORD_ENV = "QUADINV_MQTT_PASSWORD"
"""Password used when a user name is given without one (keeps it out of argv and URLs)."""
CA_FILE_ENV = "QUADINV_MQTT_CA_FILE"
"""CA certificate file for ``mqtts://`` when no TlsOptions are given."""

_LEVEL_RE = re.compile(r"^[A-Za-z0-9_.\-]{1,64}$")


def check_topic_level(field: str, value: str) -> str:
    """Return ``value`` if it is a safe, literal topic level; else ConfigError naming ``field``."""
    if not isinstance(value, str) or not _LEVEL_RE.match(value):
        raise ConfigError(
            f"{field}: {value!r} must be 1-64 characters of letters, digits, '_', '.', '-' "
            "(no '/', '+', '#' or spaces)"
        )
    return value


def check_prefix(value: str) -> str:
    """A topic prefix: one or more literal levels separated by '/'."""
    if not isinstance(value, str) or not value:
        raise ConfigError(f"prefix: {value!r} must be a non-empty topic prefix")
    for level in value.split("/"):
        check_topic_level("prefix", level)
    return value


def check_positive(field: str, value: float, unit: str, max_value: float) -> float:
    """A finite number in (0, max_value], else ConfigError naming ``field``."""
    if isinstance(value, bool) or not isinstance(value, int | float) \
            or not 0.0 < value <= max_value:
        raise ConfigError(f"{field}: {value!r} {unit} must be in (0, {max_value:g}] {unit}")
    return float(value)


@dataclass(frozen=True)
class TlsOptions:
    """TLS for the broker connection; ``ca_file=None`` uses the system trust store."""

    ca_file: str | None = None
    cert_file: str | None = None
    key_file: str | None = None
    insecure: bool = False
    """Skip certificate and host-name verification (test brokers with self-signed certs)."""

    def check_files(self) -> None:
        """ConfigError naming the option if a given certificate or key file does not exist."""
        for name in ("ca_file", "cert_file", "key_file"):
            path = getattr(self, name)
            if path is not None and not os.path.isfile(path):
                raise ConfigError(f"mqtt tls {name}: {path!r} is not a readable file")

    def context(self) -> ssl.SSLContext:
        """The SSL context; ConfigError naming the file if a certificate cannot be loaded."""
        self.check_files()
        try:
            ctx = ssl.create_default_context(cafile=self.ca_file)
            if self.cert_file is not None:
                ctx.load_cert_chain(self.cert_file, self.key_file)
        except (OSError, ssl.SSLError) as exc:
            raise ConfigError(f"mqtt tls: cannot load certificates: {exc}") from None
        if self.insecure:
            ctx.check_hostname = False
            ctx.verify_mode = ssl.CERT_NONE
        return ctx


@dataclass(frozen=True)
class UrlOptions:
    """Topic prefix and telemetry rates (Hz) from a broker URL's query; None: not given."""

    prefix: str | None = None
    state_hz: float | None = None
    control_hz: float | None = None
    stats_hz: float | None = None


URL_OPTIONS = {
    "prefix": "topic prefix, e.g. lab/quadinv (default quadinv)",
    "state_hz": "state publish rate, Hz", "control_hz": "control publish rate, Hz",
    "stats_hz": "stats publish rate, Hz",
    "ca_file": "CA certificate file (turns TLS on)", "cert_file": "client certificate file",
    "key_file": "client key file", "tls_insecure": "true: skip certificate checks (tests only)",
}
_RATE_MAX_HZ = 1000.0


@dataclass(frozen=True)
class BrokerSettings:
    host: str
    port: int
    username: str | None = None
    password: str | None = None
    tls: TlsOptions | None = None
    options: UrlOptions = UrlOptions()

    def describe(self) -> str:
        """``mqtt://host:port`` without credentials (for logs and errors)."""
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"


def _redacted(url: str) -> str:
    """The URL with its password replaced by ``***`` (for error messages)."""
    head, sep, rest = url.partition("://")
    userinfo, at, hostpart = rest.rpartition("@")
    if not sep or not at or ":" not in userinfo:
        return url
    return f"{head}://{userinfo.split(':', 1)[0]}:***@{hostpart}"


def _query_options(query: str, shown: str) -> tuple[UrlOptions, TlsOptions | None]:
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=True)
    except ValueError:
        raise ConfigError(f"mqtt url: query of {shown!r} is not key=value&...") from None
    given: dict[str, str] = {}
    for key, value in pairs:
        if key not in URL_OPTIONS:
            raise ConfigError(f"mqtt url {key}: unknown option (known: {', '.join(URL_OPTIONS)};"
                              " a password goes after the user name or in $" + PASSWORD_ENV + ")")
        if key in given:
            raise ConfigError(f"mqtt url {key}: given twice")
        given[key] = value
    rates: dict[str, float] = {}
    for key in ("state_hz", "control_hz", "stats_hz"):
        if key in given:
            try:
                hz = float(given[key])
            except ValueError:
                raise ConfigError(f"mqtt url {key}: {given[key]!r} is not a number") from None
            rates[key] = check_positive(f"mqtt url {key}", hz, "Hz", _RATE_MAX_HZ)
    prefix = check_prefix(given["prefix"]) if "prefix" in given else None
    tls = None
    if given.keys() & {"ca_file", "cert_file", "key_file", "tls_insecure"}:
        flag = given.get("tls_insecure", "false").lower()
        if flag not in ("true", "false", "1", "0"):
            raise ConfigError(f"mqtt url tls_insecure: {flag!r} must be true or false")
        tls = TlsOptions(given.get("ca_file") or None, given.get("cert_file") or None,
                         given.get("key_file") or None, insecure=flag in ("true", "1"))
    return UrlOptions(prefix, **rates), tls


def parse_broker_url(
    url: str,
    *,
    username: str | None = None,
    password: str | None = None,
    tls: TlsOptions | None = None,
) -> BrokerSettings:
    """Parse a broker URL; ``tls`` given (or TLS keys in the query) with an ``mqtt://`` URL
    turns TLS on as well."""
    if not isinstance(url, str) or "://" not in url:
        raise ConfigError(f"mqtt url: {url!r} is not mqtt://HOST[:PORT] or mqtts://HOST[:PORT]")
    shown = _redacted(url)
    try:
        parts = urlsplit(url)
    except ValueError as exc:  # e.g. an unclosed IPv6 bracket
        raise ConfigError(f"mqtt url: {shown!r}: {exc}") from None
    scheme = parts.scheme.lower()
    if scheme not in ("mqtt", "mqtts", "tcp", "ssl"):
        raise ConfigError(f"mqtt url: scheme {parts.scheme!r} is not mqtt or mqtts ({shown!r})")
    if parts.path not in ("", "/") or parts.fragment:
        raise ConfigError(f"mqtt url: {shown!r} must not have a path or fragment")
    options, url_tls = _query_options(parts.query, shown) if parts.query else (UrlOptions(), None)
    host = parts.hostname
    if not host:
        raise ConfigError(f"mqtt url: {shown!r} has no host")
    try:
        port = parts.port
    except ValueError:
        raise ConfigError(f"mqtt url: {shown!r} has an invalid port") from None
    if tls is None:
        tls = url_tls
    use_tls = scheme in ("mqtts", "ssl") or tls is not None
    if port is None:
        port = 8883 if use_tls else 1883
    if port == 0:
        raise ConfigError(f"mqtt url: port must be 1-65535, got 0 ({shown!r})")
    url_user = unquote(parts.username) if parts.username else None
    url_pw = unquote(parts.password) if parts.password else None
    user = username if username is not None else url_user
    pw = password if password is not None else url_pw
    if pw is None and user is not None:
        pw = os.environ.get(PASSWORD_ENV) or None
    if pw is not None and user is None:
        raise ConfigError("mqtt password: given without a username")
    if use_tls and tls is None:
        tls = TlsOptions(ca_file=os.environ.get(CA_FILE_ENV) or None)
    if use_tls and tls is not None:
        tls.check_files()  # so that a CLI can say so before it connects to anything
    return BrokerSettings(host, port, user, pw, tls if use_tls else None, options)
