"""Zenoh sessions of the project: safe on one machine by default, open to others only by configuration.

Default (no file, no ZENOH_CONFIG): peer mode, no router, multicast scouting off, and
only the endpoints given (`tcp/127.0.0.1:PORT`); a peer with no `listen` endpoint
listens nowhere. A zenoh JSON5 file (`--zenoh-config FILE` or the ZENOH_CONFIG
environment variable) replaces the default entirely, for multi-host set-ups
(docs/telemetry.md); `listen`/`connect` endpoints given on the command line are added
after the file's own.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import socket
from typing import NamedTuple

import zenoh

from bridge.config import ConfigError

CONFIG_ENV = "ZENOH_CONFIG"
DEFAULT_PREFIX = "msv"


class PrefixKeys(NamedTuple):
    """The key families of one rig: samples `<p>/<sysid>/...`, raw frames `<p>-raw/...`,
    bridge stats `<p>-bridge/<name>/stats`, loggers' liveliness tokens `<p>-log/<name>`."""
    samples: str
    raw: str
    bridge: str
    log: str


def prefix_keys(prefix: str = DEFAULT_PREFIX) -> PrefixKeys:
    return PrefixKeys(prefix, f"{prefix}-raw", f"{prefix}-bridge", f"{prefix}-log")


# zenoh's link protocols: the first take HOST:PORT, the others a path or a device
PORT_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws")
OTHER_PROTOCOLS = ("unixsock-stream", "unixpipe", "serial", "vsock")
_RUST_WHERE = re.compile(r"\s+at\s+\S+\.rs:\d+\.?")


def zenoh_message(exc: BaseException) -> str:
    """A zenoh error on one line, without the Rust source paths and wrappers it carries."""
    text = " ".join(str(exc).split())
    m = re.search(r'msg: "(.*?)"(, location|\s*})', text)
    text = m.group(1) if m else text
    return _RUST_WHERE.sub("", text).strip().rstrip(".") or type(exc).__name__


def check_endpoint(option: str, endpoint: str, listen: bool) -> None:
    """ConfigError naming `option` unless `endpoint` is `<protocol>/<address>[?metadata][#config]`
    of a zenoh link protocol, with HOST:PORT (port 1..65535; 0 too when listening: any free one)
    for tcp, udp, tls, quic and ws; then zenoh's own parser must take it."""
    where = "command line"
    head = endpoint.split("?", 1)[0].split("#", 1)[0]
    protocol, slash, address = head.partition("/")
    if not slash or not protocol or not address:
        raise ConfigError(where, option, f"{endpoint!r}: expected PROTOCOL/ADDRESS, e.g. tcp/127.0.0.1:7447")
    if protocol not in PORT_PROTOCOLS + OTHER_PROTOCOLS:
        raise ConfigError(where, option, f"{endpoint!r}: unknown protocol {protocol!r}; "
                          f"zenoh's are {', '.join(PORT_PROTOCOLS + OTHER_PROTOCOLS)}")
    if protocol in PORT_PROTOCOLS:
        host, colon, port = address.rpartition(":")
        low = 0 if listen else 1
        if not colon or not host or host in ("[]",):
            raise ConfigError(where, option, f"{endpoint!r}: expected {protocol}/HOST:PORT")
        if not port.isdigit() or not low <= int(port) <= 65535:
            raise ConfigError(where, option, f"{endpoint!r}: port {port!r} is not a number {low}..65535")
    try:
        zenoh.Config().insert_json5(f"{'listen' if listen else 'connect'}/endpoints", json.dumps([endpoint]))
    except zenoh.ZError as exc:
        raise ConfigError(where, option, f"{endpoint!r}: {zenoh_message(exc)}") from None
    if listen and protocol in ("tcp", "udp") and int(port) != 0:
        why = _cannot_bind(protocol, host.strip("[]"), int(port))
        if why:
            raise ConfigError(where, option, f"{endpoint!r}: cannot listen there: {why}")


def _cannot_bind(protocol: str, host: str, port: int) -> str | None:
    """Why zenoh could not bind HOST:PORT (in use, not an address of this machine), tried as
    it will (SO_REUSEADDR) and let go at once; None if it can."""
    kind = socket.SOCK_STREAM if protocol == "tcp" else socket.SOCK_DGRAM
    try:
        family, _, _, _, address = socket.getaddrinfo(host, port, type=kind)[0]
        with socket.socket(family, kind) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(address)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def config(listen: list[str] = (), connect: list[str] = (), file: str | None = None,
           options: tuple[str, str] = ("--listen", "--connect")) -> zenoh.Config:
    """The session configuration: the file's (or the loopback default) with the endpoints
    added, each checked first (`check_endpoint`, naming ``options``)."""
    for endpoint in listen:
        check_endpoint(options[0], endpoint, listen=True)
    for endpoint in connect:
        check_endpoint(options[1], endpoint, listen=False)
    file = file or os.environ.get(CONFIG_ENV)
    try:
        if file:
            cfg = zenoh.Config.from_file(file)
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", '"peer"')
            cfg.insert_json5("scouting/multicast/enabled", "false")
        for section, extra in (("listen", listen), ("connect", connect)):
            _add_endpoints(cfg, section, list(extra), keep=bool(file))
    except zenoh.ZError as exc:
        raise ConfigError(file or "zenoh configuration", "endpoints" if not file else "zenoh",
                          zenoh_message(exc)) from None
    return cfg


def _add_endpoints(cfg: zenoh.Config, section: str, extra: list[str], keep: bool) -> None:
    """Set `section/endpoints` to `extra`, after the file's own list if `keep` (a file's
    per-mode map of endpoints is replaced by `extra` when there is any)."""
    mine = json.loads(cfg.get_json(f"{section}/endpoints")) if keep else []
    if keep and not extra:
        return
    merged = (mine if isinstance(mine, list) else []) + [e for e in extra if e not in (mine or [])]
    cfg.insert_json5(f"{section}/endpoints", json.dumps(merged))


def session_config(args: argparse.Namespace) -> zenoh.Config:
    """The configuration for a process's `--listen`, `--connect` and `--zenoh-config` options."""
    return config(args.listen, args.connect, args.zenoh_config)


def listen_endpoints(cfg: zenoh.Config) -> list[str]:
    """The endpoints a configuration listens on (a per-mode map of them: those of peers)."""
    found = json.loads(cfg.get_json("listen/endpoints"))
    return list(found.get("peer", []) if isinstance(found, dict) else found or [])


def open_session(args: argparse.Namespace, cfg: zenoh.Config | None = None) -> zenoh.Session:
    """A session for a process's options (or for `cfg`, made from them); close it."""
    try:
        return zenoh.open(cfg if cfg is not None else session_config(args))
    except zenoh.ZError as exc:
        raise ConfigError(args.zenoh_config or os.environ.get(CONFIG_ENV) or "zenoh session",
                          " ".join([*(f"--listen {e}" for e in args.listen), *(f"--connect {e}" for e in args.connect)])
                          or "listen/connect endpoints",
                          f"cannot open the session: {zenoh_message(exc)}") from None


def add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable)")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help=f"zenoh JSON5 configuration replacing the loopback default (or ${CONFIG_ENV})")
    p.add_argument("--key-prefix", default=DEFAULT_PREFIX, metavar="PREFIX",
                   help=f"first part of every key (default {DEFAULT_PREFIX}): one per rig on a shared network")


def concrete_key(key: str) -> bool:
    """A valid zenoh key that names one key: a frame whose name is a wildcard (`*`, `**`)
    must not be published to every key it matches."""
    try:
        zenoh.KeyExpr(key)
    except zenoh.ZError:
        return False
    return "*" not in key


def loopback(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"
