"""``fdid signing``: make a MAVLink 2 signing key, and give it to the autopilot.

``fdid signing keygen FILE`` writes a new random 32-byte key (64 hex digits, mode 600).
``fdid signing send-key FILE --connect URL`` sends it to the autopilot with ``SETUP_SIGNING``
(ArduPilot and PX4 store it and sign from then on); do this over a link no one else can hear,
as the message carries the key in the clear. The daemon then uses the same file
(``signing: {key_file: FILE, require: true}``); see docs/daemon.md."""

from __future__ import annotations

import argparse
import logging
import time

from fdid.daemon import signing
from fdid.daemon.link import check_url
from fdid.errors import ConfigError, LinkError

log = logging.getLogger(__name__)


def add_arguments(p: argparse.ArgumentParser) -> None:
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    kg = sub.add_parser("keygen", help="write a new random key to FILE (refuses to overwrite)")
    kg.add_argument("file", metavar="FILE")
    sk = sub.add_parser(
        "send-key",
        help="send FILE's key to the autopilot with SETUP_SIGNING (over a private link)",
    )
    sk.add_argument("file", metavar="FILE")
    sk.add_argument("--connect", required=True, metavar="URL", help="the autopilot's link")
    sk.add_argument("--target-system", type=int, default=0, metavar="N",
                    help="the autopilot (default: the first heartbeat's)")  # fmt: skip
    sk.add_argument("--wait", type=float, default=10.0, metavar="S",
                    help="how long to wait for a heartbeat (default 10)")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    if args.action == "keygen":
        try:
            signing.write_key(args.file)
        except FileExistsError:
            raise ConfigError(f"{args.file}: exists; not overwritten") from None
        except OSError as e:
            raise ConfigError(f"{args.file}: cannot write ({e.strerror})") from None
        print(f"wrote a new signing key to {args.file} (mode 600)")
        return 0
    key = signing.load_key(args.file)
    return _send_key(key, check_url(args.connect), args.target_system, args.wait)


def _send_key(key: bytes, url: str, target: int, wait_s: float) -> int:
    from fdid import mav

    try:
        conn = mav.mavutil().mavlink_connection(url, source_system=255, source_component=190)
    except OSError as e:
        raise LinkError(f"{url}: cannot open ({e.strerror or e})") from None
    try:
        hb = conn.wait_heartbeat(timeout=wait_s)
        if hb is None:
            raise LinkError(f"{url}: no heartbeat within {wait_s:g} s")
        system = target or hb.get_srcSystem()
        stamp = signing.timestamp_now(time.time())
        conn.mav.setup_signing_send(system, hb.get_srcComponent(), list(key), stamp)
        print(f"sent SETUP_SIGNING to system {system}; the autopilot signs from now on")
    finally:
        conn.close()
    return 0
