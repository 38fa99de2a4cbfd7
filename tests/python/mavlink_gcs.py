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
import socket, sys, time

from mavlink_peer import (decoded, heartbeat, mavlink, parser, sender, sender_arguments, sign_with,
                          udp_socket, write_json)


def main():
    ap = sender_arguments(sysid=255, duration=6.0,
                          key_help="sign and verify with this key (64 hex digits)")
    ap.add_argument("--speak", type=float, default=3.0)
    a = ap.parse_args()

    sock = udp_socket(timeout=0.05, big_buffer=True)
    mav = sender(sock, a.to, a.sysid, 190)
    incoming = parser()
    if a.key:
        sign_with(mav, a.key, verify=incoming)

    def beat():
        heartbeat(mav, mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID)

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
        for m in decoded(incoming, data):
            messages.append({"type": m.get_type(), "t": t, "sysid": m.get_srcSystem()})
    write_json(a.out, {"start": start, "messages": messages,
                       "goodsig": incoming.signing.goodsig_count,
                       "badsig": incoming.signing.badsig_count})


if __name__ == "__main__":
    sys.exit(main())
