#!/usr/bin/env python3
"""Pipeline benchmark: runs `attitude run` (release build) at a given rate and reports the
end-to-end latency from the recording's summary, and CPU and peak RSS of each process read
from /proc while it runs.

CPU is the scheduler's exact run time of every thread (/proc/PID/task/*/schedstat, ns), as
`perf stat` counts it. The tick-sampled utime+stime of /proc/PID/stat is printed beside it:
it over-charges a process that wakes in step with the timer tick, as a 1 kHz reader does.

    cargo build --release && python3 scripts/bench_pipeline.py --rate 1000 --duration 20
    python3 scripts/bench_pipeline.py --rate 1000 --duration 12 --filter keel --filter paper --runs 3

With several --filter values the filters alternate within each round (keel, paper, keel, paper,
…), so that every filter sees the same machine load; the last lines are the medians per filter.
"""
import argparse, json, os, statistics, subprocess, sys, tempfile, time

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

def run_once(a, filt):
    """One `attitude run`; gives the summary's figures and each process's CPU % and peak RSS."""
    with tempfile.TemporaryDirectory() as d:
        out, js = os.path.join(d, "b.mcap"), os.path.join(d, "b.json")
        cmd = [a.binary, "run", "--rate", str(a.rate), "--duration", str(a.duration),
               "--prefix", f"bench{os.getpid()}", "--output", out, "--summary-json", js]
        cmd += ["--config", a.config] if a.config else []
        cmd += ["--filter", filt] if filt else []
        cmd += ["--profile", a.profile] if a.profile else []
        cmd += a.arg
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(2.0)  # start-up done
        first = {c: proc_stats(c) for c in children(p.pid)}
        t0 = time.monotonic()
        time.sleep(max(1.0, a.duration - 4.0))
        last = {c: proc_stats(c) for c in first if os.path.exists(f"/proc/{c}")}
        dt = time.monotonic() - t0
        roles = {c: role(c) for c in first}
        p.wait()
        s = json.load(open(js))
        size = os.path.getsize(out)
    procs = {}
    for c, ((ticks0, ns0), _) in first.items():
        if c in last:
            (ticks1, ns1), hwm = last[c]
            procs[roles[c]] = {"cpu_pct": 100.0 * (ns1 - ns0) * 1e-9 / dt,
                               "cpu_tick_pct": 100.0 * (ticks1 - ticks0) / CLK / dt,
                               "rss_mib": hwm / 1024}
    return {"filter": filt or "default", "latency": s["latency"],
            "imu_gaps": s["imu_logged"]["gaps"], "attitude_gaps": s["attitude_logged"]["gaps"],
            "logged": s["imu_logged"]["recorded"], "procs": procs,
            "bytes_per_sample": size / max(1, s["imu_logged"]["recorded"])}

def report(a, r):
    l = r["latency"]
    print(f"rate {a.rate:g} Hz, {a.duration:g} s, filter {r['filter']}: latency p50 "
          f"{l['p50_us']:.1f} us, p99 {l['p99_us']:.1f} us, max {l['max_us']:.1f} us; "
          f"imu gaps {r['imu_gaps']}, attitude gaps {r['attitude_gaps']}, logged {r['logged']}, "
          f"{r['bytes_per_sample']:.1f} B/sample")
    for name, p in r["procs"].items():
        print(f"  {name:<11} CPU {p['cpu_pct']:5.2f} % of a core "
              f"(tick-sampled {p['cpu_tick_pct']:5.2f} %), peak RSS {p['rss_mib']:.1f} MiB")

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=1000)
    ap.add_argument("--duration", type=float, default=20)
    ap.add_argument("--binary", default="target/release/attitude")
    ap.add_argument("--config", help="TOML file passed to attitude run (e.g. [fuser.realtime])")
    ap.add_argument("--filter", action="append", default=[],
                    help="filter to run (repeat to alternate several); default: the binary's")
    ap.add_argument("--profile", help="synthetic profile passed to attitude run")
    ap.add_argument("--runs", type=int, default=1, help="rounds; medians printed when > 1")
    ap.add_argument("--arg", action="append", default=[],
                    help="an extra argument for attitude run, e.g. --arg=--ros (repeat)")
    ap.add_argument("--json", help="also write every run's figures to this file")
    a = ap.parse_args()
    filters = a.filter or [None]
    runs = []
    for _ in range(a.runs):
        for f in filters:
            r = run_once(a, f)
            report(a, r)
            runs.append(r)
    if a.runs > 1:
        for f in filters:
            mine = [r for r in runs if r["filter"] == (f or "default")]
            med = lambda xs: statistics.median(xs)
            print(f"median of {len(mine)}, filter {f or 'default'}: p50 "
                  f"{med([r['latency']['p50_us'] for r in mine]):.1f} us, p99 "
                  f"{med([r['latency']['p99_us'] for r in mine]):.1f} us; gaps "
                  f"{sum(r['imu_gaps'] + r['attitude_gaps'] for r in mine)} in all")
            for name in mine[0]["procs"]:
                cpu = [r["procs"][name]["cpu_pct"] for r in mine if name in r["procs"]]
                print(f"  {name:<11} CPU {med(cpu):5.2f} % of a core "
                      f"({', '.join(f'{c:.2f}' for c in cpu)})")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(runs, f, indent=1)

if __name__ == "__main__":
    sys.exit(main())
