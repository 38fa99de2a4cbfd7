#!/usr/bin/env python3
"""A ground station for the tests: receives what `attitude mavlink` sends and writes every
message pymavlink decoded (and how many frames it could not) as JSON.

    mavlink_listen.py --udp | --tcp  --out FILE [--idle 3] [--timeout 120]

Prints `PORT <n>` on stdout once listening (on 127.0.0.1, a free port). UDP: stops after
`--idle` seconds without a datagram once one came. TCP: accepts one connection and reads until
the sender closes it. Bytes are taken as fast as they come and decoded afterwards, so a slow
decoder never loses a datagram; each message keeps the host's CLOCK_MONOTONIC arrival time.
"""
import argparse, socket, sys, time

from mavlink_peer import parser, udp_socket, write_json


def finite_or_text(v):
    """JSON has no NaN: non-finite floats (MAVLink's "unknown") are written as text."""
    if isinstance(v, float) and v != v or v in (float("inf"), float("-inf")):
        return str(v)
    if isinstance(v, list):
        return [finite_or_text(x) for x in v]
    return v


def main():
    ap = argparse.ArgumentParser()
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--udp", action="store_true")
    g.add_argument("--tcp", action="store_true")
    ap.add_argument("--out", required=True)
    ap.add_argument("--idle", type=float, default=3.0)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()

    chunks = []  # (arrival monotonic s, bytes)
    start = time.monotonic()
    if a.udp:
        sock = udp_socket(timeout=0.2, big_buffer=True)
        print("PORT", sock.getsockname()[1], flush=True)
        last = None
        while time.monotonic() - start < a.timeout:
            try:
                data = sock.recv(65536)
            except socket.timeout:
                if last is not None and time.monotonic() - last > a.idle:
                    break
                continue
            last = time.monotonic()
            chunks.append((last, data))
    else:
        server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        server.bind(("127.0.0.1", 0))
        server.listen(1)
        print("PORT", server.getsockname()[1], flush=True)
        server.settimeout(a.timeout)
        conn, _ = server.accept()
        conn.settimeout(a.timeout)
        while True:
            data = conn.recv(65536)
            if not data:
                break
            chunks.append((time.monotonic(), data))

    mav = parser()
    messages, bad = [], 0
    for t, data in chunks:
        for m in mav.parse_buffer(data) or []:
            if m.get_type() == "BAD_DATA":
                bad += 1
                continue
            d = {k: finite_or_text(v) for k, v in m.to_dict().items()}
            d["t"] = t
            d["seq"] = m.get_seq()
            d["sysid"] = m.get_srcSystem()
            d["compid"] = m.get_srcComponent()
            messages.append(d)
    write_json(a.out, {"bad_data": bad, "messages": messages})


if __name__ == "__main__":
    sys.exit(main())
