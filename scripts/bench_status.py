#!/usr/bin/env python3
"""`attitude status` benchmark: how soon a killed process shows as down, what the live view
costs, and whether the CPU figure it shows agrees with the kernel's.

Each round starts the three services by hand at --rate Hz (release build), waits until
`status --json` shows them up, then SIGKILLs the fuser and times a `status --json --interval
0.1` started right after the kill until it prints the fuser as down. Before the kill, the
fuser's `cpu_percent` from status is set beside its exact CPU over the same seconds from
/proc/PID/task/*/schedstat. The live view (`status`, redrawn every second, output to a pipe)
is measured for its own CPU over 10 s.

    cargo build --release && python3 scripts/bench_status.py --rounds 5
"""
import argparse, json, os, signal, statistics, subprocess, sys, tempfile, time


def run_ns(pid):
    total = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
                total += int(f.read().split()[0])
        except OSError:
            pass
    return total


def status(a, prefix, *extra):
    out = subprocess.run([a.binary, "status", "--json", "--prefix", prefix, *extra],
                         capture_output=True, check=True, text=True).stdout
    return {p["name"]: p for p in json.loads(out)["processes"]}


def one_round(a, n):
    prefix = f"benchstatus{os.getpid()}-{n}"
    with tempfile.TemporaryDirectory() as d:
        common = ["--prefix", prefix]
        spawn = lambda *args: subprocess.Popen([a.binary, *args, *common], cwd=d,
                                               stdout=subprocess.DEVNULL,
                                               stderr=subprocess.DEVNULL)
        logger = spawn("logger", "--output", "s.mcap")
        fuser = spawn("fuser", "--wait-for-subscribers", "1")
        reader = spawn("imu-reader", "--rate", str(a.rate), "--duration", "120",
                       "--wait-for-subscribers", "2")
        try:
            deadline = time.monotonic() + 30
            while True:
                s = status(a, prefix)
                if all(s[r]["state"] == "up" and s[r]["rate_hz"] for r in
                       ("imu-reader", "fuser", "logger")):
                    break
                if time.monotonic() > deadline:
                    sys.exit(f"pipeline not up: {s}")
            # status's CPU figure against the kernel's, over one status window
            ns0, t0 = run_ns(fuser.pid), time.monotonic()
            s = status(a, prefix, "--interval", "2")
            kernel = 100.0 * (run_ns(fuser.pid) - ns0) * 1e-9 / (time.monotonic() - t0)
            shown = s["fuser"]["cpu_percent"]
            # the live view's own cost
            live = subprocess.Popen([a.binary, "status", "--prefix", prefix],
                                    stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
            time.sleep(1.0)
            l0, lt0 = run_ns(live.pid), time.monotonic()
            time.sleep(10.0)
            live_cpu = 100.0 * (run_ns(live.pid) - l0) * 1e-9 / (time.monotonic() - lt0)
            live.terminate()
            live.communicate()
            # kill the fuser; time until status says so
            fuser.send_signal(signal.SIGKILL)
            fuser.wait()
            k = time.monotonic()
            s = status(a, prefix, "--interval", "0.1")
            seen = time.monotonic() - k
            assert s["fuser"]["state"] == "down", s["fuser"]
            assert s["imu-reader"]["state"] == "up", s["imu-reader"]
        finally:
            for p in (reader, fuser, logger):
                if p.poll() is None:
                    p.terminate()
                    p.wait()
    return {"down_seen_s": seen, "cpu_shown": shown, "cpu_kernel": kernel, "live_cpu": live_cpu}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", default="target/release/attitude")
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--rounds", type=int, default=5)
    a = ap.parse_args()
    rounds = []
    for n in range(a.rounds):
        r = one_round(a, n)
        rounds.append(r)
        print(f"round {n}: down seen after {r['down_seen_s'] * 1e3:.0f} ms; fuser CPU shown "
              f"{r['cpu_shown']:.2f} % vs kernel {r['cpu_kernel']:.2f} %; live status "
              f"{r['live_cpu']:.3f} % CPU", flush=True)
    med = lambda k: statistics.median(r[k] for r in rounds)
    print(f"median: down seen after {med('down_seen_s') * 1e3:.0f} ms; fuser CPU shown "
          f"{med('cpu_shown'):.2f} % vs kernel {med('cpu_kernel'):.2f} %; live status "
          f"{med('live_cpu'):.3f} % CPU")


if __name__ == "__main__":
    main()
