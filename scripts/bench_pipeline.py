#!/usr/bin/env python3
"""Pipeline benchmark: runs `attitude run` (release build) at a given rate and reports the
end-to-end latency from the recording's summary, and CPU and peak RSS of each process read
from /proc while it runs.

CPU is the scheduler's exact run time of every thread (/proc/PID/task/*/schedstat, ns), as
`perf stat` counts it. The tick-sampled utime+stime of /proc/PID/stat is printed beside it:
it over-charges a process that wakes in step with the timer tick, as a 1 kHz reader does.

    cargo build --release && python3 scripts/bench_pipeline.py --rate 1000 --duration 20
"""
import argparse, json, os, subprocess, sys, tempfile, time

CLK = os.sysconf("SC_CLK_TCK")

def run_ns(pid):
    """Exact CPU time of all threads of `pid`, ns."""
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[0])
        except OSError:
            pass
    return total

def proc_stats(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    cpu_ticks = (int(fields[11]) + int(fields[12]), run_ns(pid))  # utime + stime; exact
    rss_kb = 0
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                rss_kb = int(line.split()[1])
    return cpu_ticks, rss_kb

def children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as f:
            return [int(p) for p in f.read().split()]
    except OSError:
        return []

def role(pid):
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return f.read().split(b"\0")[1].decode()
    except (OSError, IndexError):
        return "?"

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=1000)
    ap.add_argument("--duration", type=float, default=20)
    ap.add_argument("--binary", default="target/release/attitude")
    ap.add_argument("--config", help="TOML file passed to attitude run (e.g. [fuser.realtime])")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        out, js = os.path.join(d, "b.mcap"), os.path.join(d, "b.json")
        p = subprocess.Popen([a.binary, "run", "--rate", str(a.rate), "--duration", str(a.duration),
                              "--prefix", f"bench{os.getpid()}", "--output", out, "--summary-json", js]
                             + (["--config", a.config] if a.config else []),
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(2.0)  # start-up done
        first = {c: proc_stats(c) for c in children(p.pid)}
        t0 = time.monotonic()
        time.sleep(max(1.0, a.duration - 4.0))
        last = {c: proc_stats(c) for c in first if os.path.exists(f"/proc/{c}")}
        dt = time.monotonic() - t0
        roles = {c: role(c) for c in first}
        p.wait()
        s = json.load(open(js))
    print(f"rate {a.rate:g} Hz, {a.duration:g} s: latency p50 {s['latency']['p50_us']:.1f} us, "
          f"p99 {s['latency']['p99_us']:.1f} us, max {s['latency']['max_us']:.1f} us; "
          f"imu gaps {s['imu_logged']['gaps']}, logged {s['imu_logged']['recorded']}")
    for c, ((ticks0, ns0), _) in first.items():
        if c in last:
            (ticks1, ns1), hwm = last[c]
            print(f"  {roles[c]:<11} CPU {100.0 * (ns1 - ns0) * 1e-9 / dt:5.2f} % of a core "
                  f"(tick-sampled {100.0 * (ticks1 - ticks0) / CLK / dt:5.2f} %), "
                  f"peak RSS {hwm / 1024:.1f} MiB")

if __name__ == "__main__":
    sys.exit(main())
