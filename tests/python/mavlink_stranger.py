#!/usr/bin/env python3
"""A stranger on the link, for the tests: from its own UDP port, sends a pipeline's `udpin`
port what a hostile or mistaken peer would, and records what came back to it.

    mavlink_stranger.py --to PORT --out HEARD.json [--sysid 77] [--duration 2]
                        [--garbage] [--imu] [--rate 50]

Every 1/rate s: with `--garbage` a datagram of random bytes (some starting with a MAVLink
start byte), a HEARTBEAT (a PX4 quadrotor autopilot, component 1) and with `--imu` a
HIGHRES_IMU (level, still), all valid MAVLink 2 from system `--sysid`. Prints `READY` once
bound. Writes every message it received as JSON (`heard`: [sysid, compid, type]), how many it sent
of each kind (`sent`), and when it started and stopped sending (CLOCK_MONOTONIC s).
"""
import random, sys, time

from mavlink_peer import (decoded, heartbeat, mavlink, parser, sender, sender_arguments, sign_with,
                          udp_socket, write_json)


def main():
    ap = sender_arguments(sysid=77, duration=2.0,
                          key_help="sign with this (wrong) key, 64 hex digits")
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--garbage", action="store_true")
    ap.add_argument("--imu", action="store_true")
    a = ap.parse_args()

    to = ("127.0.0.1", a.to)
    sock = udp_socket()
    mav = sender(sock, a.to, a.sysid, 1)
    incoming = parser()
    if a.key:
        sign_with(mav, a.key)
    print("READY", flush=True)
    rng = random.Random(7)
    heard, datagrams, sent = [], 0, 0

    def take():
        nonlocal datagrams
        while True:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return
            datagrams += 1
            for m in decoded(incoming, data):
                heard.append([m.get_srcSystem(), m.get_srcComponent(), m.get_type()])

    start = time.monotonic()
    i = 0
    while time.monotonic() - start < a.duration:
        if a.garbage:
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if i % 2 == 0:
                junk = bytes([0xFD]) + junk
            sock.sendto(junk, to)
        heartbeat(mav, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
        if a.imu:
            mav.highres_imu_send(int((time.monotonic() - start) * 1e6), 0.0, 0.0, -9.80665,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0b111111, 0)
        sent += 1
        take()
        i += 1
        time.sleep(1.0 / a.rate)
    end = time.monotonic()
    time.sleep(0.3)
    take()
    write_json(a.out, {"heard": heard, "datagrams": datagrams, "sent": sent, "start": start,
                       "end": end})


if __name__ == "__main__":
    sys.exit(main())
