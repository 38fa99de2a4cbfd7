#!/usr/bin/env python3
"""MAVLink output latency: runs `attitude run` (release build) at 1 kHz with `--mavlink` to a
UDP sink on loopback and reports, from the run's summary, the latency from a sample being read
to its ATTITUDE_QUATERNION being sent (the MAVLink output's per-second p50/p99 reports, their
medians; the largest maximum), beside the pipeline's own read → attitude published.

    cargo build --release && python3 scripts/bench_mavlink.py --rate 1000 --duration 20 --runs 3
    python3 scripts/bench_mavlink.py --mavlink-rate 50          # the default rate

The sink drains its socket in a thread, so the kernel never has to drop a datagram for it.
"""
import argparse, json, os, socket, statistics, subprocess, tempfile, threading


def sink():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    count = [0]
    stop = threading.Event()

    def drain():
        while not stop.is_set():
            try:
                s.recv(65536)
                count[0] += 1
            except socket.timeout:
                pass

    t = threading.Thread(target=drain, daemon=True)
    t.start()
    return s.getsockname()[1], count, stop


def run_once(a):
    port, count, stop = sink()
    with tempfile.TemporaryDirectory() as d:
        out, js = os.path.join(d, "b.mcap"), os.path.join(d, "b.json")
        cmd = [a.binary, "run", "--rate", str(a.rate), "--duration", str(a.duration),
               "--prefix", f"mavbench{os.getpid()}", "--output", out, "--summary-json", js,
               "--mavlink", f"udpout:127.0.0.1:{port}", "--mavlink-rate", a.mavlink_rate]
        subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
        s = json.load(open(js))
    stop.set()
    m = s["mavlink"]
    return {"mav_p50": m["latency"]["p50_us"], "mav_p99": m["latency"]["p99_us"],
            "mav_max": m["latency"]["max_us"], "sent": m["sent"], "dropped": m["frames_dropped"],
            "fuse_p50": s["latency"]["p50_us"], "fuse_p99": s["latency"]["p99_us"],
            "datagrams": count[0]}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--binary", default=os.path.join(
        os.environ.get("CARGO_TARGET_DIR", "target"), "release", "attitude"))
    ap.add_argument("--rate", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=20.0)
    ap.add_argument("--mavlink-rate", default="full")
    ap.add_argument("--runs", type=int, default=3)
    a = ap.parse_args()
    rows = []
    for i in range(a.runs):
        r = run_once(a)
        rows.append(r)
        print(f"run {i + 1}: read → MAVLink sent p50 {r['mav_p50']:.1f} µs  p99 {r['mav_p99']:.1f} µs"
              f"  max {r['mav_max']:.1f} µs  (read → attitude published p50 {r['fuse_p50']:.1f}"
              f"  p99 {r['fuse_p99']:.1f})  sent {r['sent']}  dropped {r['dropped']}"
              f"  datagrams {r['datagrams']}", flush=True)
    med = lambda k: statistics.median(r[k] for r in rows)
    print(f"median of {a.runs}: read → MAVLink sent p50 {med('mav_p50'):.1f} µs  p99 "
          f"{med('mav_p99'):.1f} µs  max {med('mav_max'):.1f} µs; read → attitude published "
          f"p50 {med('fuse_p50'):.1f} µs  p99 {med('fuse_p99'):.1f} µs")


if __name__ == "__main__":
    main()
