#!/usr/bin/env python3
"""Replay benchmark: records a synthetic session as fast as possible, then replays it at max
speed through the three processes (imu-reader → fuser → logger) and reports samples per
second end to end and the gaps of the new recording, read from its summary.

    cargo build --release && python3 scripts/bench_replay.py --samples 200000 --runs 3
"""
import argparse, json, os, statistics, subprocess, tempfile, time
from mcap.reader import make_reader  # pip install mcap

def stream_seconds(path):
    """Log time from the first to the last /imu/sample message: the replay's streaming phase."""
    with open(path, "rb") as f:
        first = last = None
        for _schema, _channel, msg in make_reader(f).iter_messages(topics=["/imu/sample"]):
            first = msg.log_time if first is None else first
            last = msg.log_time
    return (last - first) * 1e-9

def run(binary, args):
    subprocess.run([binary, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200_000)
    ap.add_argument("--rate", type=float, default=2000)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--binary", default="target/release/attitude")
    a = ap.parse_args()
    prefix = f"benchreplay{os.getpid()}"
    with tempfile.TemporaryDirectory() as d:
        src = os.path.join(d, "src.mcap")
        run(a.binary, ["run", "--prefix", prefix, "--flow", "as-fast-as-possible", "--as-fast-as-possible",
                       "--rate", str(a.rate), "--duration", str(a.samples / a.rate), "--output", src])
        rates, streams, gaps = [], [], []
        for i in range(a.runs):
            out, js = os.path.join(d, f"r{i}.mcap"), os.path.join(d, f"r{i}.json")
            t0 = time.monotonic()
            run(a.binary, ["run", "--prefix", prefix, "--source", f"replay:{src}", "--speed", "max",
                           "--output", out, "--summary-json", js])
            dt = time.monotonic() - t0
            s = json.load(open(js))
            n = s["samples_fused"]
            rates.append(n / dt)
            streams.append(n / stream_seconds(out))
            gaps.append((s["imu_logged"]["gaps"], s["attitude_logged"]["gaps"], n))
        print(f"replay at max speed, {a.samples} samples at {a.rate:g} Hz, {a.runs} runs:")
        print(f"  streaming (first to last sample logged): median {statistics.median(streams):,.0f} samples/s "
              f"(min {min(streams):,.0f}, max {max(streams):,.0f})")
        print(f"  whole command (load, start-up, replay, stop, summary): median {statistics.median(rates):,.0f} "
              f"samples/s (min {min(rates):,.0f}, max {max(rates):,.0f})")
        for g in gaps:
            print(f"  samples fused {g[2]}, imu gaps {g[0]}, attitude gaps {g[1]}")

if __name__ == "__main__":
    main()
