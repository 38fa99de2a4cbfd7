#!/usr/bin/env python3
"""An autopilot for the tests whose clock is not the host's: offset by `--offset` s from the
host's CLOCK_MONOTONIC and running `--drift-ppm` fast, as a flight controller's crystal does.
It listens on a UDP port for a pipeline's MAVLink output (`udpout:`), and:

- sends HEARTBEATs (system 1, component 1, `--autopilot px4|ardupilot`) once a second to
  whoever spoke to it;
- answers TIMESYNC requests (tc1 = 0) with tc1 = its time, ts1 mirrored, the target the
  requester, as PX4 and ArduPilot do;
- sends its own TIMESYNC requests every `--request-period` s and records the replies;
- optionally reboots at `--reboot-at` s: its clock starts again from 0 (at the same rate).

    mavlink_timesync_fc.py --out HEARD.json [--offset 123.456] [--drift-ppm 50]
                           [--autopilot ardupilot] [--duration 9] [--reboot-at S]

Prints `PORT n` once bound. Writes JSON: `h0_ns` (host time its clock's drift counts from),
`offset_ns`, `drift_ppm`, `reboot_ns` (host time of the reboot, or null), every message heard
(type, host arrival `t_ns`, the fields that matter) and its own exchanges (`sent_ns`,
`tc1`, `received_ns` on its own clock).
"""
import argparse, socket, sys, time

from mavlink_peer import Out, heartbeat, mavlink, parser, udp_socket, write_json


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--offset", type=float, default=123.456)
    ap.add_argument("--drift-ppm", type=float, default=50.0)
    ap.add_argument("--autopilot", choices=["px4", "ardupilot"], default="ardupilot")
    ap.add_argument("--duration", type=float, default=9.0)
    ap.add_argument("--request-period", type=float, default=0.5)
    ap.add_argument("--reboot-at", type=float, default=None)
    a = ap.parse_args()

    h0 = time.monotonic_ns()
    offset_ns = int(round(a.offset * 1e9))
    drift = a.drift_ppm * 1e-6
    reboot_ns = None if a.reboot_at is None else h0 + int(a.reboot_at * 1e9)

    def clock(h):
        """The autopilot's time (ns) at host time h."""
        if reboot_ns is not None and h >= reboot_ns:
            return int((h - reboot_ns) * (1.0 + drift)) + 1_000_000
        return h + offset_ns + int((h - h0) * drift)

    sock = udp_socket(timeout=0.01, big_buffer=True)
    out = Out(sock)
    kind = mavlink.MAV_AUTOPILOT_PX4 if a.autopilot == "px4" else mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    mav = mavlink.MAVLink(out, srcSystem=1, srcComponent=1)
    incoming = parser()
    print("PORT %d" % sock.getsockname()[1], flush=True)

    messages, exchanges, answered = [], [], 0
    pending = {}
    next_beat = next_request = time.monotonic_ns()
    end = h0 + int(a.duration * 1e9)
    while time.monotonic_ns() < end:
        now = time.monotonic_ns()
        if out.to is not None and now >= next_beat:
            heartbeat(mav, mavlink.MAV_TYPE_QUADROTOR, kind)
            next_beat += 1_000_000_000
        if out.to is not None and now >= next_request:
            ts1 = clock(time.monotonic_ns())
            pending[ts1] = True
            mav.timesync_send(0, ts1)
            next_request += int(a.request_period * 1e9)
        try:
            data, sender = sock.recvfrom(65536)
        except (socket.timeout, ConnectionRefusedError):
            continue
        t = time.monotonic_ns()
        out.to = sender
        for m in incoming.parse_buffer(data) or []:
            kind_of = m.get_type()
            if kind_of == "BAD_DATA":
                continue
            if kind_of == "TIMESYNC":
                if m.tc1 == 0:
                    # pymavlink's dialect predates TIMESYNC's target fields: the reply goes
                    # with none (0/0), as from an autopilot that predates them.
                    mav.timesync_send(clock(time.monotonic_ns()), m.ts1)
                    answered += 1
                elif m.ts1 in pending:
                    del pending[m.ts1]
                    exchanges.append({"sent": m.ts1, "tc1": m.tc1, "received": clock(t),
                                      "target": [getattr(m, "target_system", None),
                                                 getattr(m, "target_component", None)]})
                continue
            rec = {"type": kind_of, "t_ns": t, "sysid": m.get_srcSystem(),
                   "compid": m.get_srcComponent()}
            for field in ("time_usec", "time_boot_ms", "time_unix_usec", "q", "q1", "q2",
                          "q3", "q4"):
                if hasattr(m, field):
                    v = getattr(m, field)
                    rec[field] = list(v) if isinstance(v, (list, tuple)) else v
            messages.append(rec)
    write_json(a.out, {"h0_ns": h0, "offset_ns": offset_ns, "drift_ppm": a.drift_ppm,
                       "reboot_ns": reboot_ns, "answered": answered, "messages": messages,
                       "exchanges": exchanges})


if __name__ == "__main__":
    sys.exit(main())
