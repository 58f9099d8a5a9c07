"""Zenoh sessions of the project: safe on one machine by default, open to others only by configuration.

Default (no file, no ZENOH_CONFIG): peer mode, no router, multicast scouting off, and
only the endpoints given (`tcp/127.0.0.1:PORT`); a peer with no `listen` endpoint
listens nowhere. A zenoh JSON5 file (`--zenoh-config FILE` or the ZENOH_CONFIG
environment variable) replaces the default entirely, for multi-host set-ups
(docs/telemetry.md); `listen`/`connect` endpoints given on the command line are still
added to it.
"""
from __future__ import annotations

import argparse
import json
import os

import zenoh

from bridge.config import ConfigError

CONFIG_ENV = "ZENOH_CONFIG"


def config(listen: list[str] = (), connect: list[str] = (), file: str | None = None) -> zenoh.Config:
    file = file or os.environ.get(CONFIG_ENV)
    try:
        if file:
            cfg = zenoh.Config.from_file(file)
        else:
            cfg = zenoh.Config()
            cfg.insert_json5("mode", '"peer"')
            cfg.insert_json5("scouting/multicast/enabled", "false")
        if listen or not file:
            cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect or not file:
            cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except zenoh.ZError as exc:
        raise ConfigError(f"zenoh configuration {file or '(default)'}: {exc}") from None
    return cfg


def open_session(args: argparse.Namespace) -> zenoh.Session:
    """A session for a process's `--listen`, `--connect` and `--zenoh-config` options; close it."""
    try:
        return zenoh.open(config(args.listen, args.connect, args.zenoh_config))
    except zenoh.ZError as exc:
        raise ConfigError(f"cannot open the zenoh session: {exc}") from None


def add_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable)")
    p.add_argument("--zenoh-config", metavar="FILE",
                   help=f"zenoh JSON5 configuration replacing the loopback default (or ${CONFIG_ENV})")


def loopback(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"
