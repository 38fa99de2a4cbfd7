#!/usr/bin/env python3
"""A flight controller for the tests: streams HIGHRES_IMU made from a CSV recording into the
pipeline's `mavlink:udpin:…` source, and answers its interval commands as PX4 does.

    mavlink_fc.py --to PORT --csv FILE --rate 200 --out SENT.json [--drop N]
                  [--reboot-at S] [--boot-pause S]

Sends a HEARTBEAT (a PX4 quadrotor, system 1 component 1) every 0.1 s until the reader asks
for a rate (MAV_CMD_SET_MESSAGE_INTERVAL), acknowledges it, answers
MAV_CMD_GET_MESSAGE_INTERVAL with MESSAGE_INTERVAL, then sends one HIGHRES_IMU per CSV row at
`--rate` (FLU/ENU rows converted to FRD), with a HEARTBEAT every second. Row `--drop` is
encoded (it takes its sequence number) but never sent: a message lost on the way. Writes what
it sent (the float32 values exactly as packed) and the commands it was given as JSON.

`--reboot-at S`: S seconds into the stream the flight controller reboots as a real one does:
silent for `--boot-pause` s (the rows of that time are not sent: the vehicle moves on
unmeasured), then from a new UDP port, its sequence numbers from 0 and `time_usec` from the
reboot (its time since boot), streaming at once (as PX4 does on an onboard link) and
answering commands again. Each sent row says which boot (`boot` 0 or 1) it came from.
"""
import argparse, csv, struct, sys, time

from mavlink_peer import (heartbeat as send_heartbeat, mavlink, parser, sender, sign_with,
                          udp_socket, write_json)


def f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--to", type=int, required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--out", required=True)
    ap.add_argument("--drop", type=int, default=-1)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--reboot-at", type=float, default=-1.0)
    ap.add_argument("--boot-pause", type=float, default=0.5)
    ap.add_argument("--key", default=None, help="sign and verify with this key (64 hex digits)")
    a = ap.parse_args()

    rows = list(csv.DictReader(open(a.csv)))

    def power_on():
        s = udp_socket()
        return s, sender(s, a.to, 1, 1)

    sock, mav = power_on()
    incoming = parser()
    if a.key:
        sign_with(mav, a.key, verify=incoming)
    commands, heard_from = [], set()

    def heartbeat():
        send_heartbeat(mav, mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)

    def serve():
        """Answers what the reader sent; True once it asked for a rate."""
        asked = False
        while True:
            try:
                data = sock.recv(65536)
            except (BlockingIOError, ConnectionRefusedError):
                return asked
            for m in incoming.parse_buffer(data) or []:
                heard_from.add((m.get_srcSystem(), m.get_srcComponent(), m.get_type()))
                if m.get_type() != "COMMAND_LONG":
                    continue
                commands.append(m.to_dict())
                if m.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
                    asked = True
                    mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED)
                elif m.command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
                    mav.command_ack_send(m.command, mavlink.MAV_RESULT_ACCEPTED)
                    mav.message_interval_send(int(m.param1), int(round(1e6 / a.rate)))

    start = time.monotonic()
    while not serve():
        if time.monotonic() - start > a.timeout:
            sys.exit("the reader never asked for a rate")
        heartbeat()
        time.sleep(0.1)

    sent, period = [], 1.0 / a.rate
    t0 = time.monotonic()
    next_heartbeat = t0 + 1.0
    reboot_row = int(round(a.reboot_at * a.rate)) if a.reboot_at >= 0 else -1
    boot_row = int(round((a.reboot_at + a.boot_pause) * a.rate))
    boot = 0
    for i, r in enumerate(rows):
        if i == reboot_row:
            sock.close()
        if reboot_row >= 0 and reboot_row <= i < boot_row:
            continue
        due = t0 + i * period
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        if i == boot_row and reboot_row >= 0:
            sock, mav = power_on()
            if a.key:
                sign_with(mav, a.key)
            boot = 1
            heartbeat()
            next_heartbeat = time.monotonic() + 1.0
        serve()
        if time.monotonic() >= next_heartbeat:
            heartbeat()
            next_heartbeat += 1.0
        t_ns = int(r["t_ns"])
        if boot == 1:
            # Time since the reboot, from the row's own time: the vehicle's clock started then.
            t_ns = t_ns - int(rows[reboot_row]["t_ns"])
        acc = [f32(float(r["acc_x"])), f32(-float(r["acc_y"])), f32(-float(r["acc_z"]))]
        gyr = [f32(float(r["gyr_x"])), f32(-float(r["gyr_y"])), f32(-float(r["gyr_z"]))]
        msg = mavlink.MAVLink_highres_imu_message(
            t_ns // 1000, *acc, *gyr, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
            0b111111, 0)
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        if i == a.drop:
            continue
        sock.sendto(buf, ("127.0.0.1", a.to))
        sent.append({"row": i, "time_usec": t_ns // 1000, "acc": acc, "gyr": gyr, "boot": boot})
    time.sleep(0.5)
    serve()
    write_json(a.out, {"sent": sent, "dropped": a.drop, "commands": commands,
                       "heard_from": sorted(list(x) for x in heard_from)})


if __name__ == "__main__":
    sys.exit(main())
