#!/usr/bin/env python3
"""Heading and inclination error of an estimate on a BROAD trial, scored as BROAD scores them.

Usage: broad_heading.py TRIAL.csv ESTIMATE.csv

TRIAL.csv is one of ../shared/data/broad/ (truth q_*, column `movement`); ESTIMATE.csv is what
`attitude fuse TRIAL.csv -o ESTIMATE.csv` writes (one row per sample, q_w … q_z). Over the rows
with movement = 1 and a finite truth: the error rotation e = q_est ⊗ q_true⁻¹ (world frame) is
split into its rotation about the vertical (heading) and the rest (inclination); one constant
heading offset is removed (its circular mean), as BROAD does, since the truth's heading zero is
arbitrary. Prints JSON: heading RMSE and inclination RMSE, degrees. Standard library only.
"""
import csv
import json
import math
import sys


def mul(a, b):
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def conj(q):
    return (q[0], -q[1], -q[2], -q[3])


def main(trial_path, estimate_path):
    with open(trial_path) as f:
        trial = list(csv.DictReader(f))
    with open(estimate_path) as f:
        est = list(csv.DictReader(f))
    if len(est) != len(trial):
        sys.exit(f"{estimate_path}: {len(est)} rows, {trial_path}: {len(trial)}")
    heading, incl = [], []
    for t, e in zip(trial, est):
        if t["movement"] != "1":
            continue
        qt = tuple(float(t[k]) for k in ("q_w", "q_x", "q_y", "q_z"))
        if not all(math.isfinite(v) for v in qt):
            continue
        qe = tuple(float(e[k]) for k in ("q_w", "q_x", "q_y", "q_z"))
        d = mul(qe, conj(qt))
        # d = heading (about world z) ⊗ the rest: the heading part is the swing-twist twist.
        psi = 2.0 * math.atan2(d[3], d[0])
        h = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
        r = mul(conj(h), d)
        heading.append(psi)
        incl.append(2.0 * math.acos(min(1.0, abs(r[0]))))
    mean = math.atan2(sum(math.sin(p) for p in heading), sum(math.cos(p) for p in heading))
    wrapped = [math.remainder(p - mean, 2 * math.pi) for p in heading]
    rms = lambda v: math.sqrt(sum(x * x for x in v) / len(v))
    print(json.dumps({
        "rows": len(heading),
        "heading_rmse_deg": math.degrees(rms(wrapped)),
        "heading_offset_deg": math.degrees(mean),
        "inclination_rmse_deg": math.degrees(rms(incl)),
    }))


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    main(sys.argv[1], sys.argv[2])
