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
import argparse, json, os, random, socket, sys, time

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
    ap.add_argument("--sysid", type=int, default=77)
    ap.add_argument("--duration", type=float, default=2.0)
    ap.add_argument("--rate", type=float, default=50.0)
    ap.add_argument("--garbage", action="store_true")
    ap.add_argument("--imu", action="store_true")
    ap.add_argument("--key", default=None, help="sign with this (wrong) key, 64 hex digits")
    a = ap.parse_args()

    to = ("127.0.0.1", a.to)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    mav = mavlink.MAVLink(Out(sock, to), srcSystem=a.sysid, srcComponent=1)
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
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
            for m in parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA":
                    heard.append([m.get_srcSystem(), m.get_srcComponent(), m.get_type()])

    start = time.monotonic()
    i = 0
    while time.monotonic() - start < a.duration:
        if a.garbage:
            junk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            if i % 2 == 0:
                junk = bytes([0xFD]) + junk
            sock.sendto(junk, to)
        mav.heartbeat_send(mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4, 0, 0,
                           mavlink.MAV_STATE_ACTIVE)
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
    with open(a.out, "w") as f:
        json.dump({"heard": heard, "datagrams": datagrams, "sent": sent, "start": start,
                   "end": end}, f)


if __name__ == "__main__":
    sys.exit(main())
