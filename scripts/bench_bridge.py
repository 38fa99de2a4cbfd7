#!/usr/bin/env python3
"""Bridge benchmark: the fuser's latency (sample read -> attitude published) with and without
the bridge, in one session, runs alternating (without, with, without, with, ...) so both see
the same machine load; prints each run, the medians and their ratio, and the bridge's CPU.

"With" is the heaviest case: every sample and attitude out over Zenoh (`full` rates) through
a router (`attitude-bridge router`) to a ground logger that records them, and the Foxglove
server on (no client). Release builds of both binaries:

    cargo build --release --workspace
    python3 scripts/bench_bridge.py --rate 1000 --duration 20 --runs 3
"""
import argparse, os, socket, statistics, subprocess, sys, tempfile, time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_pipeline import run_once  # noqa: E402

def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rate", type=float, default=1000)
    ap.add_argument("--duration", type=float, default=20)
    ap.add_argument("--binary", default="target/release/attitude")
    ap.add_argument("--runs", type=int, default=3, help="rounds (one run without, one with)")
    ap.add_argument("--rates", default="full", help="the bridge's Zenoh rate limit (Hz or full)")
    ap.add_argument("--nice", type=int, default=10,
                    help="[bridge] nice, and the nice of the router and ground logger")
    a = ap.parse_args()
    bridge = os.path.join(os.path.dirname(a.binary), "attitude-bridge")
    rate = '"full"' if a.rates == "full" else a.rates
    with tempfile.TemporaryDirectory() as d:
        router = f"tcp/127.0.0.1:{free_port()}"
        plain = os.path.join(d, "plain.toml")
        with_bridge = os.path.join(d, "bridge.toml")
        open(plain, "w").write("[pipeline]\n")
        open(with_bridge, "w").write(
            f"[pipeline]\n[bridge]\nvehicle = \"bench\"\nnice = {a.nice}\n[bridge.foxglove]\n"
            f"listen = \"127.0.0.1:{free_port()}\"\n[bridge.zenoh]\nmode = \"client\"\n"
            f"connect = [\"{router}\"]\n[bridge.zenoh.rates]\nattitude = {rate}\nimu = {rate}\n")
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # The router and the ground logger stand for the ground station's processes: on the
        # vehicle's cores here, but no more favoured than the bridge (nice 10) would be there.
        ground_side = ["nice", "-n", str(a.nice)]
        rtr = subprocess.Popen([*ground_side, bridge, "router", "--listen", router], **quiet)
        ground = subprocess.Popen([*ground_side, bridge, "logger", "--vehicle", "bench",
                                   "--connect", router, "-o", os.path.join(d, "ground.mcap")],
                                  **quiet)
        time.sleep(1.0)
        results = {"without": [], "with": []}
        try:
            for _ in range(a.runs):
                for name, cfg in [("without", plain), ("with", with_bridge)]:
                    a.config, a.profile, a.arg = cfg, None, []
                    r = run_once(a, None)
                    l = r["latency"]
                    cpu = r["procs"].get("bridge", {}).get("cpu_pct")
                    print(f"{name:<8} p50 {l['p50_us']:7.1f} us  p99 {l['p99_us']:7.1f} us  "
                          f"max {l['max_us']:8.1f} us  gaps {r['imu_gaps'] + r['attitude_gaps']}"
                          + (f"  bridge CPU {cpu:.2f} % of a core" if cpu is not None else ""),
                          flush=True)
                    results[name].append(r)
        finally:
            for p in (ground, rtr):
                p.terminate()
                p.wait()
    med = lambda rs, k: statistics.median(r["latency"][k] for r in rs)
    for k in ("p50_us", "p99_us"):
        w, wo = med(results["with"], k), med(results["without"], k)
        print(f"median {k}: without {wo:.1f} us, with the bridge {w:.1f} us, ratio {w / wo:.2f}")
    cpus = [r["procs"]["bridge"]["cpu_pct"] for r in results["with"] if "bridge" in r["procs"]]
    if cpus:
        print(f"bridge CPU: median {statistics.median(cpus):.2f} % of a core")

if __name__ == "__main__":
    sys.exit(main())
