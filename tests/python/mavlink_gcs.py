#!/usr/bin/env python3
"""A ground station for the tests that speaks first: sends HEARTBEATs (MAV_TYPE_GCS, system
`--sysid`, component 190) from its own UDP port to a pipeline's `udpin` port, and records what
comes back.

    mavlink_gcs.py --to PORT --out HEARD.json [--sysid 255] [--speak 3] [--duration 6]
                   [--key HEX]

With `--key` it signs what it sends and takes only frames signed with that key.

Prints `READY` once its first heartbeat went. Sends one heartbeat every 0.5 s for `--speak` s,
listens for `--duration` s in all, and writes every message it decoded with the host's
CLOCK_MONOTONIC arrival time (`t`, s) as JSON, with its `start`.
"""
import argparse, json, socket, sys, time

from pymavlink.dialects.v20 import common as mavlink


def sign_with(mav, key_hex, verify=None):
    """MAVLink 2 signing with the 64-hex-digit key: `mav` signs what it sends (timestamps from
    now, 10 µs since 2015), `verify` (a parser) takes only frames signed with the key."""
    key = bytes.fromhex(key_hex)
    mav.signing.secret_key = key
    mav.signing.link_id = 0
    mav.signing.timestamp = int((time.time() - 1420070400) * 100000)
    mav.signing.sign_outgoing = True
    if verify is not None:
        verify.signing.secret_key = key


class Out:
    def __init__(self, sock, to):
        self.sock, self.to = sock, to

    def write(self, buf):
        self.sock.sendto(buf, self.to)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--to", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--sysid", type=int, default=255)
    ap.add_argument("--speak", type=float, default=3.0)
    ap.add_argument("--duration", type=float, default=6.0)
    ap.add_argument("--key", default=None, help="sign and verify with this key (64 hex digits)")
    a = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    mav = mavlink.MAVLink(Out(sock, ("127.0.0.1", a.to)), srcSystem=a.sysid, srcComponent=190)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    if a.key:
        sign_with(mav, a.key, verify=parser)

    def beat():
        mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                           mavlink.MAV_STATE_ACTIVE)

    start = time.monotonic()
    beat()
    print("READY", flush=True)
    next_beat = start + 0.5
    messages = []
    while time.monotonic() - start < a.duration:
        now = time.monotonic()
        if now < start + a.speak and now >= next_beat:
            beat()
            next_beat += 0.5
        try:
            data = sock.recv(65536)
        except (socket.timeout, ConnectionRefusedError):
            continue
        t = time.monotonic()
        for m in parser.parse_buffer(data) or []:
            if m.get_type() != "BAD_DATA":
                messages.append({"type": m.get_type(), "t": t, "sysid": m.get_srcSystem()})
    with open(a.out, "w") as f:
        json.dump({"start": start, "messages": messages,
                   "goodsig": parser.signing.goodsig_count,
                   "badsig": parser.signing.badsig_count}, f)


if __name__ == "__main__":
    sys.exit(main())
