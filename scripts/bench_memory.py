#!/usr/bin/env python3
"""Memory benchmark: peak RSS of every offline tool (and of a replay through the three
processes) on recordings of N samples, and their size.

For each N it makes a recording offline (no live run of hours): `attitude synth` (paper sim 2
at --rate Hz, N samples) then `attitude fuse` to MCAP (samples, attitudes, fuser metadata),
then runs each tool on it once and reads the tool's peak RSS from the kernel (`os.wait4`'s
`ru_maxrss`, as `/usr/bin/time -v` reports it) and its wall time. The files of each N are
deleted before the next (a 10 M-sample round needs about 5 GB of disk at its peak).

    cargo build --release && python3 scripts/bench_memory.py --samples 100000 10000000
    python3 scripts/bench_memory.py --binary /path/to/old/attitude --samples 100000 1000000 --old

`--old` skips what an older binary does not have (`summary`, and streamed synth: its synth
holds every sample, so keep N small there).
"""
import argparse, os, shutil, subprocess, sys, tempfile, time


def measure(cmd, cwd):
    """Runs `cmd`; returns (peak RSS in MiB, wall seconds). Fails loudly on a non-zero exit."""
    t0 = time.monotonic()
    p = subprocess.Popen(cmd, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    err = p.stderr.read()
    _, status, usage = os.wait4(p.pid, 0)
    p.returncode = os.waitstatus_to_exitcode(status)
    wall = time.monotonic() - t0
    if p.returncode != 0:
        sys.exit(f"{' '.join(cmd)} failed ({p.returncode}): {err.decode(errors='replace')}")
    return usage.ru_maxrss / 1024.0, wall


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, nargs="+", default=[100_000, 10_000_000])
    ap.add_argument("--rate", type=float, default=2000)
    ap.add_argument("--binary", default="target/release/attitude")
    ap.add_argument("--dir", default=None, help="where to write the files (default: a temp dir)")
    ap.add_argument("--old", action="store_true", help="an older binary: no `summary` command")
    ap.add_argument("--replay-only", action="store_true",
                    help="measure the replay only (and what makes its recording)")
    a = ap.parse_args()
    binary = os.path.abspath(a.binary)
    base = a.dir or tempfile.mkdtemp(prefix="bench-memory-")
    results = {}
    sizes = {}
    for n in a.samples:
        d = os.path.join(base, f"n{n}")
        os.makedirs(d, exist_ok=True)
        dur = str(n / a.rate)
        run = lambda *args: measure([binary, *args], d)
        print(f"== {n} samples ({float(dur):g} s at {a.rate:g} Hz) in {d}", flush=True)
        r = {}
        r["synth (MCAP)"] = run("synth", "--profile", "paper-sim2", "--rate", str(a.rate),
                                "--duration", dur, "-o", "raw.mcap")
        r["fuse x.mcap -o y.mcap"] = run("fuse", "raw.mcap", "-o", "rec.mcap")
        sizes[n] = os.path.getsize(os.path.join(d, "rec.mcap"))
        os.remove(os.path.join(d, "raw.mcap"))
        if not a.old:
            r["summary (run's summary)"] = run("summary", "rec.mcap")
        # The whole pipeline: peak RSS of the largest of its processes (wait4's ru_maxrss
        # covers the children `run` waited for).
        r["run --source replay: --speed max"] = run(
            "run", "--prefix", f"benchmem{os.getpid()}", "--source", "replay:rec.mcap",
            "--speed", "max", "-o", "rep.mcap")
        os.remove(os.path.join(d, "rep.mcap"))
        if a.replay_only:
            results[n] = r
            for tool, (rss, wall) in r.items():
                print(f"  {tool:<26} {rss:8.1f} MiB  {wall:8.2f} s", flush=True)
            sizes[n] = os.path.getsize(os.path.join(d, "rec.mcap"))
            shutil.rmtree(d)
            continue
        r["eval"] = run("eval", "rec.mcap")
        r["verify"] = run("verify", "rec.mcap")
        r["plot"] = run("plot", "rec.mcap", "-o", "p.png")
        r["export -o x.csv"] = run("export", "rec.mcap", "-o", "rec.csv")
        r["fuse x.mcap -o y.csv"] = run("fuse", "rec.mcap", "-o", "est.csv")
        os.remove(os.path.join(d, "est.csv"))
        r["import csv"] = run("import", "csv", "rec.csv", "-o", "imp.mcap")
        os.remove(os.path.join(d, "rec.csv"))
        os.remove(os.path.join(d, "imp.mcap"))
        results[n] = r
        for tool, (rss, wall) in r.items():
            print(f"  {tool:<26} {rss:8.1f} MiB  {wall:8.2f} s", flush=True)
        print(f"  recording: {sizes[n]} bytes, {sizes[n] / n:.1f} B/sample", flush=True)
        shutil.rmtree(d)
    ns = a.samples
    print()
    print("| tool | " + " | ".join(f"{n:,} samples" for n in ns) +
          (f" | ratio {ns[-1]:,} / {ns[0]:,}" if len(ns) > 1 else "") + " |")
    print("|---|" + "---|" * (len(ns) + (1 if len(ns) > 1 else 0)))
    for tool in results[ns[0]]:
        cells = [f"{results[n][tool][0]:.1f} MiB ({results[n][tool][1]:.1f} s)" for n in ns]
        if len(ns) > 1:
            cells.append(f"{results[ns[-1]][tool][0] / results[ns[0]][tool][0]:.2f}×")
        print(f"| {tool} | " + " | ".join(cells) + " |")
    print("| recording size | " + " | ".join(f"{sizes[n] / n:.1f} B/sample" for n in ns) +
          (" | |" if len(ns) > 1 else " |"))
    if not a.dir:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()
