#!/usr/bin/env python3
"""Comparison table: every `attitude` filter and the public peers, on the same files.

Runs the real binary (`attitude fuse FILE.csv -o OUT.csv --filter NAME`) for each of our
filters and, in-process, the public peers: VQF (causal 6D/9D and offline), RIANN, Madgwick's
Fusion (default and its advanced_example settings) and ahrs' Mahony, Madgwick and EKF. Each
estimate is scored against the file's truth; the result is a Markdown table (stdout and
`--out`) and, with `--json`, every number behind it.

    python3 scripts/compare_filters.py --setup                      # first time: venv + peers
    python3 scripts/compare_filters.py --synthetic DIR --out table.md --json table.json
    python3 scripts/compare_filters.py --self-test                  # the metric tests

Inputs are CSV files (or directories of them) with the columns `attitude fuse` reads:
`t_s` (or `t_ns`), `gyr_x gyr_y gyr_z` (rad/s), `acc_x acc_y acc_z` (m/s², specific force),
optional `mag_x mag_y mag_z`, and the truth `q_w q_x q_y q_z` (Hamilton, scalar first,
body → world with z up; NaN where there is none), optional `true_bias_x true_bias_y
true_bias_z` (rad/s). A directory with a `manifest.json` (as `attitude synth` writes it:
file, scenario, rate_hz, seed, has_mag per entry) is read through the manifest.

Metrics (per file and filter; the definitions are in the functions below and tested by
`--self-test`):
- inclination error: the angle between the true and the estimated vertical (the world's up
  axis seen in the body frame), degrees; RMSE and max over the samples that have a truth;
- heading error, only where the filter uses a magnetometer: the twist about the world's
  vertical of the relative rotation q_est ⊗ q_true⁻¹ (world frame), wrapped to ±180°;
  RMSE over the samples that have a truth;
- bias error: RMS over the last half of the file of |b_est − b_true| (°/s), where the filter
  outputs a gyro-bias estimate and the truth is known;
- NaN: samples whose estimate is missing or not finite (they are left out of the errors);
- samples/s: ours from `attitude bench --json` if the binary has it (else the wall time of
  `attitude fuse`, process start and CSV I/O included, and labelled so); each peer's update
  over the whole file, timed in-process.

Peers are converted to one convention (Hamilton, scalar first, body → ENU) by a fixed
world-frame rotation per peer; `--self-test` checks each conversion on a tilted, static pose
with a known field.

The venv: `--setup` creates `$CARGO_TARGET_DIR/compare-venv` (default `target/compare-venv`)
with `python3 -m venv`, installs `scripts/requirements-compare.txt` and re-runs the script
in it; later runs find the venv and re-run in it by themselves. The system Python is never
installed into.
"""
import argparse
import hashlib
import json
import math
import os
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
import unittest
import zlib
from dataclasses import dataclass, field
from pathlib import Path

try:  # absent in the system Python; the script re-runs itself in its venv first
    import numpy as np
except ImportError:
    np = None

REPO = Path(__file__).resolve().parent.parent
REQUIREMENTS = REPO / "scripts" / "requirements-compare.txt"
IN_VENV_ENV = "COMPARE_FILTERS_VENV"

# Known, approximate gyro biases of shared files that carry no bias truth column (rad/s).
# The data README states this one as "about (−0.002, 0.020, 0.078) rad/s" at turn-on, so the
# bias error against it is marked approximate in the table.
APPROX_BIAS_RADPS = {
    "euroc_V1_02_medium_first40s.csv": (-0.002, 0.020, 0.078),
}

# Our filters say per estimate whether they have a heading reference (AttitudeStatus
# HEADING_OBSERVED in the `status` column); `--no-heading` can still force one off.
HEADING_OBSERVED = 1 << 6
DEFAULT_NO_HEADING = ""


# ---------------------------------------------------------------------------------------
# The venv
# ---------------------------------------------------------------------------------------

def target_dir() -> Path:
    return Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))


def venv_dir() -> Path:
    return target_dir() / "compare-venv"


def venv_python() -> Path:
    return venv_dir() / "bin" / "python"


def requirements_digest() -> str:
    return hashlib.sha256(REQUIREMENTS.read_bytes()).hexdigest()


def setup_venv() -> None:
    """Creates the venv if missing and installs the pinned peers if the requirements changed."""
    stamp = venv_dir() / "requirements.sha256"
    if not venv_python().exists():
        print(f"creating venv {venv_dir()}", file=sys.stderr)
        subprocess.run([sys.executable, "-m", "venv", str(venv_dir())], check=True)
    if stamp.exists() and stamp.read_text().strip() == requirements_digest():
        return
    subprocess.run([str(venv_python()), "-m", "pip", "install", "--quiet",
                    "--disable-pip-version-check", "-r", str(REQUIREMENTS)], check=True)
    stamp.write_text(requirements_digest() + "\n")


def enter_venv(argv, setup: bool) -> None:
    """Re-runs this script in its venv unless already there (never returns if it re-runs)."""
    if os.environ.get(IN_VENV_ENV) == "1":
        return
    if setup:
        setup_venv()
    if not venv_python().exists():
        sys.exit(f"no venv at {venv_dir()}: run `python3 {Path(__file__).relative_to(REPO)} "
                 "--setup` once (it installs scripts/requirements-compare.txt there)")
    env = dict(os.environ, **{IN_VENV_ENV: "1"})
    args = [a for a in argv if a != "--setup"]
    os.execve(str(venv_python()), [str(venv_python()), str(Path(__file__).resolve())] + args, env)


# ---------------------------------------------------------------------------------------
# Quaternions (Hamilton, scalar first, arrays of shape (n, 4)) and the metrics
# ---------------------------------------------------------------------------------------

def quat_mul(a, b):
    aw, ax, ay, az = np.moveaxis(np.asarray(a, float), -1, 0)
    bw, bx, by, bz = np.moveaxis(np.asarray(b, float), -1, 0)
    return np.stack([aw * bw - ax * bx - ay * by - az * bz,
                     aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw], axis=-1)


def quat_conj(q):
    return np.asarray(q, float) * np.array([1.0, -1.0, -1.0, -1.0])


def quat_normalize(q):
    q = np.asarray(q, float)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def quat_about(axis, angle_deg):
    """The rotation by `angle_deg` about `axis` (any length)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    half = math.radians(angle_deg) / 2.0
    return np.concatenate([[math.cos(half)], math.sin(half) * axis])


def up_in_body(q_body_to_world):
    """The world's up axis (z) in body coordinates: R(q)ᵀ e_z, the third row of R(q)."""
    w, x, y, z = np.moveaxis(quat_normalize(q_body_to_world), -1, 0)
    return np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=-1)


def inclination_error_deg(q_true, q_est):
    """Angle between the true and the estimated vertical, degrees, per sample.

    Both quaternions rotate body → world (z up). The vertical is the world's up axis seen in
    the body frame, so the error does not depend on heading, nor on the sign of q."""
    c = np.sum(up_in_body(q_true) * up_in_body(q_est), axis=-1)
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def heading_error_deg(q_true, q_est):
    """Heading error, degrees in (−180, 180], per sample.

    The relative rotation q_d = q_est ⊗ q_true⁻¹ is the world-frame rotation that takes the
    true attitude to the estimate. Split it into a twist about the world's vertical and a
    swing about a horizontal axis (q_d = twist ⊗ swing); the twist angle, 2·atan2(q_d.z,
    q_d.w), is the heading error. It is zero for a pure inclination error, equals the yaw
    difference when only yaw differs, and is the same for q and −q (after wrapping)."""
    d = quat_mul(quat_normalize(q_est), quat_conj(quat_normalize(q_true)))
    angle = np.degrees(2.0 * np.arctan2(d[..., 3], d[..., 0]))
    return wrap_deg(angle)


def wrap_deg(a):
    """Wraps degrees to (−180, 180]."""
    w = np.mod(np.asarray(a, float) + 180.0, 360.0) - 180.0
    return np.where(w == -180.0, 180.0, w)


def rms(x):
    x = np.asarray(x, float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def bias_error_dps(bias_est_radps, bias_true_radps):
    """RMS over the last half of the samples of |b_est − b_true|, °/s (NaN-free samples only)."""
    est = np.asarray(bias_est_radps, float)
    true = np.broadcast_to(np.asarray(bias_true_radps, float), est.shape)
    half = slice(len(est) // 2, None)
    err = np.linalg.norm(est[half] - true[half], axis=-1)
    err = err[np.isfinite(err)]
    return math.degrees(rms(err)) if err.size else float("nan")


def score(rec, est):
    """Every metric for one estimate of one recording (see the module doc)."""
    q = est.q
    finite_est = np.all(np.isfinite(q), axis=1)
    has_truth = np.all(np.isfinite(rec.q_true), axis=1)
    if rec.scored is not None:
        # The data set's own metric leaves some rows out (BROAD: `movement` = 0).
        has_truth &= rec.scored
    use = has_truth & finite_est
    out = {"nan": int(np.count_nonzero(~finite_est)),
           "truth_samples": int(np.count_nonzero(has_truth))}
    if np.any(use):
        inc = inclination_error_deg(rec.q_true[use], q[use])
        out["incl_rmse_deg"] = rms(inc)
        out["incl_max_deg"] = float(np.max(inc))
    if est.uses_mag and np.any(use):
        h = heading_error_deg(rec.q_true[use], q[use])
        if rec.scored is not None:
            # BROAD scores heading after removing one constant offset (the circular mean).
            r = np.radians(h)
            h = wrap_deg(np.degrees(r - np.arctan2(np.mean(np.sin(r)), np.mean(np.cos(r)))))
        out["heading_rmse_deg"] = rms(h)
    if est.bias_radps is not None and rec.bias_true is not None:
        out["bias_err_dps"] = bias_error_dps(est.bias_radps, rec.bias_true)
        out["bias_approx"] = rec.bias_approx
    return out


# ---------------------------------------------------------------------------------------
# Recordings
# ---------------------------------------------------------------------------------------

@dataclass
class Recording:
    name: str
    path: Path
    group: str
    t_s: "np.ndarray"
    gyr: "np.ndarray"          # rad/s
    acc: "np.ndarray"          # m/s²
    mag: "np.ndarray | None"   # any unit
    q_true: "np.ndarray"       # body → world (z up), NaN where no truth
    bias_true: "np.ndarray | None" = None  # rad/s, (n, 3) or (3,)
    bias_approx: bool = False
    rate_hz: float = 0.0
    scenario: str = ""
    scored: "np.ndarray | None" = None  # rows the data set's metric scores (`movement` = 1)

    @property
    def n(self) -> int:
        return len(self.t_s)

    @property
    def groups(self):
        gs = [self.group]
        if self.group == "synthetic":
            gs.append(f"synthetic @ {self.rate_hz:g} Hz")
        return gs


def read_csv(path: Path, group: str, rate_hz=None, scenario="") -> Recording:
    with open(path) as f:
        header = [h.strip().lower() for h in f.readline().split(",")]
    col = {h: i for i, h in enumerate(header)}
    data = np.genfromtxt(path, delimiter=",", skip_header=1, dtype=float, filling_values=np.nan)
    data = np.atleast_2d(data)

    def cols(names, required=True):
        if all(n in col for n in names):
            return np.ascontiguousarray(data[:, [col[n] for n in names]])
        if required:
            raise ValueError(f"{path}: missing column(s) {', '.join(names)}")
        return None

    if "t_ns" in col:
        t = data[:, col["t_ns"]] * 1e-9
    elif "t_s" in col:
        t = data[:, col["t_s"]]
    else:
        raise ValueError(f"{path}: no t_s or t_ns column")
    gyr = cols(["gyr_x", "gyr_y", "gyr_z"])
    acc = cols(["acc_x", "acc_y", "acc_z"])
    mag = cols(["mag_x", "mag_y", "mag_z"], required=False)
    if mag is not None and not np.all(np.isfinite(mag)):
        mag = None if not np.any(np.isfinite(mag)) else np.nan_to_num(mag)
    q = cols(["q_w", "q_x", "q_y", "q_z"], required=False)
    if q is None:
        q = np.full((len(t), 4), np.nan)
    bias = cols(["true_bias_x", "true_bias_y", "true_bias_z"], required=False)
    approx = False
    if bias is None and path.name in APPROX_BIAS_RADPS:
        bias, approx = np.array(APPROX_BIAS_RADPS[path.name]), True
    if not rate_hz:
        rate_hz = 1.0 / float(np.median(np.diff(t)))
    scored = data[:, col["movement"]] == 1 if "movement" in col else None
    return Recording(name=path.name, path=path, group=group, t_s=t, gyr=gyr, acc=acc, mag=mag,
                     q_true=q, bias_true=bias, bias_approx=approx, rate_hz=float(rate_hz),
                     scenario=scenario, scored=scored)


def manifest_entries(directory: Path):
    """(file, rate_hz, scenario) from a directory's manifest.json, or None without one."""
    m = directory / "manifest.json"
    if not m.exists():
        return None
    doc = json.loads(m.read_text())
    # The list of file entries: the document itself, or its "files" (or first list of objects).
    entries = doc if isinstance(doc, list) else doc.get("files") or next(
        (v for v in doc.values()
         if isinstance(v, list) and v and all(isinstance(e, dict) for e in v)), [])
    out = []
    for e in entries:
        f = e.get("file") or e.get("path") or e.get("csv")
        if f:
            out.append((directory / f, e.get("rate_hz"), str(e.get("scenario", ""))))
    return out


def load_inputs(paths, group):
    recs = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            entries = manifest_entries(p)
            if entries is None:
                entries = [(f, None, "") for f in sorted(p.glob("*.csv"))]
            for f, rate, scen in entries:
                recs.append(read_csv(f, group, rate, scen))
        elif p.is_file():
            recs.append(read_csv(p, group))
        else:
            sys.exit(f"no such input: {p}")
    return recs


# ---------------------------------------------------------------------------------------
# Estimates: ours (through the binary) and the peers (in-process)
# ---------------------------------------------------------------------------------------

@dataclass
class Estimate:
    q: "np.ndarray"                   # body → ENU, (n, 4)
    bias_radps: "np.ndarray | None"   # (n, 3), the bias the filter subtracts
    uses_mag: bool
    seconds: float                    # time of the update over the file
    timing: str                       # what `seconds` covers


@dataclass
class Row:
    """One filter as a table row."""
    name: str
    kind: str        # "ours" or "peer"
    causal: bool
    note: str = ""
    results: dict = field(default_factory=dict)   # recording name → metrics


def binary_filters(binary: Path):
    """The values `attitude fuse --filter` accepts, from its --help."""
    text = subprocess.run([str(binary), "fuse", "--help"], capture_output=True, text=True,
                          check=True).stdout
    values = filter_values_from_help(text)
    if not values:
        raise RuntimeError("cannot find the --filter values in `attitude fuse --help`")
    return values


def filter_values_from_help(text):
    """The possible values of `--filter` in clap's help: the short form `[possible values:
    a, b]` or the long form (a `Possible values:` list of `- name: doc` lines)."""
    m = re.search(r"--filter <[^>]+>(.*?)(?:\n\s*-{1,2}\w|\Z)", text, re.S)
    if not m:
        return []
    block = m.group(1)
    short = re.search(r"\[possible values: ([^\]]+)\]", block)
    if short:
        return [v.strip() for v in short.group(1).split(",")]
    return re.findall(r"^\s+- ([\w-]+)", block, re.M)


def has_subcommand(binary: Path, name: str) -> bool:
    r = subprocess.run([str(binary), name, "--help"], capture_output=True, text=True)
    return r.returncode == 0


def run_ours(binary: Path, rec: Recording, name: str, no_heading, workdir: Path) -> Estimate:
    out = workdir / f"{rec.path.stem}.{name}.csv"
    t0 = time.perf_counter()
    r = subprocess.run([str(binary), "fuse", str(rec.path), "-o", str(out), "--filter", name],
                       capture_output=True, text=True)
    seconds = time.perf_counter() - t0
    if r.returncode != 0:
        raise RuntimeError(f"attitude fuse {rec.name} --filter {name} failed:\n{r.stderr}")
    with open(out) as f:
        header = [h.strip() for h in f.readline().split(",")]
    col = {h: i for i, h in enumerate(header)}
    d = np.atleast_2d(np.genfromtxt(out, delimiter=",", skip_header=1, dtype=float))
    out.unlink()
    q = np.full((rec.n, 4), np.nan)
    bias = np.full((rec.n, 3), np.nan)
    rows = d[:, col["seq"]].astype(np.int64) if "seq" in col else np.arange(len(d))
    ok = (rows >= 0) & (rows < rec.n)
    q[rows[ok]] = d[ok][:, [col[c] for c in ("q_w", "q_x", "q_y", "q_z")]]
    bias_cols = ("bias_x_radps", "bias_y_radps", "bias_z_radps")
    has_bias = all(c in col for c in bias_cols)
    if has_bias:
        bias[rows[ok]] = d[ok][:, [col[c] for c in bias_cols]]
    # The filter's own word, as eval reads it: a heading reference on most estimates.
    observed = ("status" in col and len(d) > 0 and np.mean(
        (d[:, col["status"]].astype(np.int64) & HEADING_OBSERVED) != 0) >= 0.5)
    return Estimate(q=q, bias_radps=bias if has_bias else None,
                    uses_mag=rec.mag is not None and observed and name not in no_heading,
                    seconds=seconds, timing="fuse wall time (process start and CSV I/O included)")


# World-frame rotations that take a peer's world frame to ENU (q_enu = T ⊗ q_peer).
ENU_FROM_NWU = None  # set in init_frames(): +90° about z (north → +y, west → −x)


def init_frames():
    global ENU_FROM_NWU
    ENU_FROM_NWU = quat_about([0, 0, 1], 90.0)


def to_enu(q, world_from="ENU"):
    q = quat_normalize(np.asarray(q, float))
    if world_from == "ENU":
        return q
    if world_from == "NWU":
        return quat_mul(ENU_FROM_NWU, q)
    raise ValueError(world_from)


def timed(fn):
    t0 = time.perf_counter()
    value = fn()
    return value, time.perf_counter() - t0


def mag_reference_up(rec: Recording):
    """The field direction in a z-up world with the field's horizontal part along +x,
    [h, 0, v_up], from the first 0.5 s (as a user would set the local field for ahrs' EKF)."""
    k = max(1, int(0.5 * rec.rate_hz))
    up = rec.acc[:k].mean(0)
    up /= np.linalg.norm(up)
    m = rec.mag[:k].mean(0)
    m /= np.linalg.norm(m)
    v = float(m @ up)
    return np.array([math.sqrt(max(0.0, 1.0 - v * v)), 0.0, v])


def peer_vqf(rec, use_mag):
    import vqf
    f = vqf.VQF(1.0 / rec.rate_hz)
    if use_mag:
        out, s = timed(lambda: f.updateBatch(rec.gyr, rec.acc, rec.mag))
        q = out["quat9D"]
    else:
        out, s = timed(lambda: f.updateBatch(rec.gyr, rec.acc))
        q = out["quat6D"]
    return Estimate(to_enu(q), out["bias"], use_mag, s, "VQF.updateBatch")


def peer_vqf_offline(rec, use_mag):
    import vqf
    out, s = timed(lambda: vqf.offlineVQF(rec.gyr, rec.acc, rec.mag if use_mag else None,
                                          1.0 / rec.rate_hz))
    q = out["quat9D"] if use_mag else out["quat6D"]
    return Estimate(to_enu(q), out["bias"], use_mag, s, "offlineVQF")


def peer_riann(rec, use_mag):
    import riann
    # riann 0.2.0's default model lookup fails; the model ships beside the module.
    model = riann.RIANN(os.path.join(os.path.dirname(riann.__file__), "riann.onnx"))
    q, s = timed(lambda: model.predict(rec.acc, rec.gyr, rec.rate_hz))
    return Estimate(to_enu(q), None, False, s, "RIANN.predict (ONNX, one sequence)")


def fusion_run(rec, use_mag, advanced):
    import imufusion
    ahrs = imufusion.Ahrs()
    s = imufusion.AhrsSettings()
    # The constructor of imufusion 1.3.3 ignores `convention`: set the fields one by one.
    s.sample_rate = rec.rate_hz
    s.convention = imufusion.CONVENTION_NWU
    s.gain = 0.5
    bias = None
    if advanced:  # Fusion's advanced_example: rejection 10°, timeout 5 s, gyro offset module
        s.gyroscope_range = 2000.0
        s.acceleration_rejection = 10.0
        s.magnetic_rejection = 10.0
        s.rejection_timeout = 5.0
        bias = imufusion.Bias()
        bs = imufusion.BiasSettings()
        bs.sample_rate = rec.rate_hz
        bias.set_settings(bs)
    ahrs.set_settings(s)
    gyr_dps = np.degrees(rec.gyr)          # Fusion takes °/s and g
    acc_g = rec.acc / 9.80665
    q = np.empty((rec.n, 4))
    b = np.zeros((rec.n, 3)) if bias else None

    def loop():
        for i in range(rec.n):
            g = gyr_dps[i]
            if bias:
                g = bias.update(g)
                b[i] = bias.get_offset()
            if use_mag:
                ahrs.update(g, acc_g[i], rec.mag[i])
            else:
                ahrs.update_no_magnetometer(g, acc_g[i])
            q[i] = ahrs.get_quaternion()

    _, seconds = timed(loop)
    return Estimate(to_enu(q, "NWU"), np.radians(b) if bias is not None else None, use_mag,
                    seconds, "Ahrs.update per sample (Python loop)")


def peer_fusion(rec, use_mag):
    return fusion_run(rec, use_mag, advanced=False)


def peer_fusion_advanced(rec, use_mag):
    return fusion_run(rec, use_mag, advanced=True)


def peer_ahrs(cls_name, world):
    def run(rec, use_mag):
        import warnings
        import ahrs.filters as af
        cls = getattr(af, cls_name)
        kw = dict(gyr=rec.gyr, acc=rec.acc, frequency=rec.rate_hz)
        if use_mag:
            kw["mag"] = rec.mag
            if cls_name == "EKF":
                kw["magnetic_ref"] = mag_reference_up(rec)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            f, s = timed(lambda: cls(**kw))
        return Estimate(to_enu(f.Q, world(use_mag)), None, use_mag, s,
                        f"ahrs {cls_name} batch (Python loop)")
    return run


@dataclass
class Peer:
    name: str
    fn: object
    causal: bool = True
    mag: bool = True       # has a magnetometer variant
    note: str = ""


# The world frame each ahrs filter ends in, measured (and tested in --self-test): with a
# field, Madgwick and the EKF align x with magnetic north (NWU), Mahony aligns y (ENU);
# without a field the heading is arbitrary and only the vertical counts.
PEERS = [
    Peer("vqf", peer_vqf, note="VQF 2.x, default params (biasClip 2 °/s)"),
    Peer("vqf-offline", peer_vqf_offline, causal=False, note="offlineVQF: uses future samples"),
    Peer("riann", peer_riann, mag=False, note="RIANN 0.2 GRU"),
    Peer("fusion", peer_fusion, note="imufusion, gain 0.5, no rejection"),
    Peer("fusion-advanced", peer_fusion_advanced,
         note="imufusion advanced_example: rejection 10°, timeout 5 s, gyro offset module"),
    Peer("ahrs-mahony", peer_ahrs("Mahony", lambda m: "ENU"), note="ahrs 0.4 defaults"),
    Peer("ahrs-madgwick", peer_ahrs("Madgwick", lambda m: "NWU"), note="ahrs 0.4 defaults"),
    Peer("ahrs-ekf", peer_ahrs("EKF", lambda m: "NWU"),
         note="ahrs 0.4 defaults; with a field, its reference from the first 0.5 s"),
]


# ---------------------------------------------------------------------------------------
# Throughput
# ---------------------------------------------------------------------------------------

def bench_ours(binary: Path, filters):
    """samples/s per filter from `attitude bench --json`, or None if there is no bench."""
    if not has_subcommand(binary, "bench"):
        return None
    cmd = [str(binary), "bench", "--json"] + [a for f in filters for a in ("--filter", f)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        print(f"warning: {' '.join(cmd)} failed:\n{r.stderr}", file=sys.stderr)
        return None
    try:
        doc = json.loads(r.stdout)
    except json.JSONDecodeError:
        print(f"warning: `attitude bench --json` printed no JSON:\n{r.stdout[:500]}",
              file=sys.stderr)
        return None
    return {"command": " ".join(["attitude"] + cmd[1:]), "filters": bench_rates(doc),
            "raw": doc}


def bench_rates(doc):
    """{filter: {samples_per_s, ns_per_step}} from `attitude bench --json`, whatever the
    nesting: every object with a filter name (`filter` or `name`) and a `samples_per_s`."""
    found = {}

    def walk(v):
        if isinstance(v, dict):
            name = v.get("filter") or v.get("name")
            rate = next((v[k] for k in v if re.fullmatch(r"samples_per_s(ec(ond)?)?", k)), None)
            if isinstance(name, str) and isinstance(rate, (int, float)):
                found[name] = {"samples_per_s": float(rate), "ns_per_step": v.get("ns_per_step")}
            for x in v.values():
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)

    walk(doc)
    return found


def bench_vqf_core(samples: int, runs: int, source: Recording, batch: int = 100_000):
    """samples/s of VQF's C++ core through `vqf.VQF.updateBatch` on `samples` samples of a
    recorded motion (the given file repeated), best and median of `runs`, two ways: one call
    over everything, and calls of `batch` samples on one filter. A single call allocates
    ≈ 150 B of outputs per sample, and touching that fresh memory (page faults) costs more
    than the filter on a cold run; in batches the outputs fit in reused memory, which is the
    figure to hold `attitude bench` against."""
    import vqf
    reps = -(-samples // source.n)
    gyr = np.ascontiguousarray(np.tile(source.gyr, (reps, 1))[:samples])
    acc = np.ascontiguousarray(np.tile(source.acc, (reps, 1))[:samples])

    def one_call():
        vqf.VQF(1.0 / source.rate_hz).updateBatch(gyr, acc)

    def batches():
        f = vqf.VQF(1.0 / source.rate_hz)
        for k in range(0, samples, batch):
            f.updateBatch(gyr[k:k + batch], acc[k:k + batch])

    out = {"samples": samples, "runs": runs, "batch": batch, "source": source.name}
    for label, fn in (("one_call", one_call), ("batched", batches)):
        times = sorted(timed(fn)[1] for _ in range(runs))
        out[label] = {"best_samples_per_s": samples / times[0],
                      "median_samples_per_s": samples / times[len(times) // 2]}
    return out


# ---------------------------------------------------------------------------------------
# A stand-in synthetic set: the paper's simulations, recorded and exported
# ---------------------------------------------------------------------------------------

# The paper profiles' gyro bias, body axes, rad/s: π/540 on each of the paper's axes, whose
# z is −body y (synthetic/src/lib.rs, `MotionSpec::paper`).
PAPER_BIAS_RADPS = (math.pi / 540.0, -math.pi / 540.0, math.pi / 540.0)
PAPER_SIMS = [("paper-sim1", 100), ("paper-sim2", 100), ("paper-sim2", 400), ("paper-sim2", 1000)]


def record_run(binary: Path, options, mcap: Path, attempts: int = 3) -> None:
    """`attitude run OPTIONS -o MCAP` as fast as possible, nothing dropped. A run that fails
    is repeated (the samples come from the seed, so a repeat records the same ones): on the
    2-core VMs about one run in four ended with `fuser failed: send on ".../attitude"
    failed: InternalError` (2026-12-15), which is the pipeline's bug, not the data's."""
    for attempt in range(1, attempts + 1):
        prefix = f"cmp{os.getpid()}_{attempt}_{zlib.crc32(mcap.name.encode())}"
        r = subprocess.run([str(binary), "run", *options, "--as-fast-as-possible",
                            "--flow", "as-fast-as-possible", "--prefix", prefix,
                            "-o", str(mcap)], capture_output=True, text=True)
        if r.returncode == 0:
            return
        errors = [l for l in r.stderr.splitlines() + r.stdout.splitlines() if "error" in l]
        print(f"warning: attitude run {' '.join(options)} failed (attempt {attempt}): "
              f"{'; '.join(errors[-2:])}", file=sys.stderr)
    raise RuntimeError(f"attitude run {' '.join(options)} failed {attempts} times")


def make_paper_sims(binary: Path, out_dir: Path, duration_s: float, seed: int) -> None:
    """Records the paper's simulations with `attitude run`, exports them with `attitude
    export`, and writes them as the comparison reads a synthetic set: one CSV per run (the
    estimate columns dropped, the known bias added as true_bias_*) and a manifest.json."""
    import csv
    out_dir.mkdir(parents=True, exist_ok=True)
    manifest = []
    with tempfile.TemporaryDirectory(prefix="paper_sims_") as tmp:
        for profile, rate in PAPER_SIMS:
            stem = f"{profile}_{rate}hz_seed{seed}"
            mcap, exported = Path(tmp) / f"{stem}.mcap", Path(tmp) / f"{stem}.csv"
            record_run(binary, ["--profile", profile, "--rate", str(rate), "--duration",
                                str(duration_s), "--seed", str(seed)], mcap)
            subprocess.run([str(binary), "export", str(mcap), "-o", str(exported)], check=True,
                           stdout=subprocess.DEVNULL)
            with open(exported, newline="") as src, open(out_dir / f"{stem}.csv", "w",
                                                         newline="") as dst:
                reader = csv.reader(src)
                header = next(reader)
                keep = [i for i, h in enumerate(header) if not h.startswith("est_")]
                w = csv.writer(dst)
                w.writerow([header[i] for i in keep] + ["true_bias_x", "true_bias_y",
                                                         "true_bias_z"])
                bias = [repr(b) for b in PAPER_BIAS_RADPS]
                for row in reader:
                    w.writerow([row[i] for i in keep] + bias)
            manifest.append({"file": f"{stem}.csv", "scenario": profile, "rate_hz": rate,
                             "seed": seed, "has_mag": False})
    (out_dir / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    print(f"wrote {len(manifest)} recordings and manifest.json to {out_dir}", file=sys.stderr)


# ---------------------------------------------------------------------------------------
# Tables
# ---------------------------------------------------------------------------------------

def fmt(v, digits=2):
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "–"
    return f"{v:.{digits}f}"


def fmt_rate(v):
    if v is None:
        return "–"
    return f"{v / 1e6:.2f} M" if v >= 1e6 else f"{v / 1e3:.0f} k"


def group_means(rows, recs):
    groups = []
    for r in recs:
        for g in r.groups:
            if g not in groups:
                groups.append(g)
    out = {}
    for g in groups:
        names = [r.name for r in recs if g in r.groups]
        table = []
        for row in rows:
            res = [row.results[n] for n in names if n in row.results]
            if not res:
                continue

            def mean(key):
                vals = [x[key] for x in res if key in x and not math.isnan(x[key])]
                return float(np.mean(vals)) if vals else None

            table.append({"filter": row.name, "kind": row.kind, "causal": row.causal,
                          "files": len(res),
                          "incl_rmse_deg": mean("incl_rmse_deg"),
                          "incl_max_deg": mean("incl_max_deg"),
                          "heading_rmse_deg": mean("heading_rmse_deg"),
                          "bias_err_dps": mean("bias_err_dps"),
                          "bias_approx": any(x.get("bias_approx") for x in res),
                          "nan": int(sum(x["nan"] for x in res)),
                          "samples_per_s": mean("samples_per_s"),
                          "timing": res[0].get("timing", "")})
        out[g] = table
    return out


def markdown(rows, recs, groups, bench, vqf_core, meta):
    L = []
    L.append(f"Inputs: {', '.join(f'`{r.name}`' for r in recs[:6])}"
             + (f" and {len(recs) - 6} more" if len(recs) > 6 else "")
             + f". {meta['date']}, {meta['machine']}.")
    L.append("")
    # Overview: the headline metric, filters × groups.
    names = list(groups)
    L.append("Inclination RMSE, degrees, mean over each group's files:")
    L.append("")
    L.append("| filter | " + " | ".join(names) + " |")
    L.append("|---|" + "---|" * len(names))
    by_name = {}
    for g, table in groups.items():
        for t in table:
            by_name.setdefault(t["filter"], {})[g] = t
    for name, per in by_name.items():
        t0 = next(iter(per.values()))
        label = f"**{name}**" if t0["kind"] == "ours" else name
        label += "" if t0["causal"] else " (non-causal)"
        L.append(f"| {label} | " + " | ".join(
            fmt(per[g]["incl_rmse_deg"]) if g in per else "" for g in names) + " |")
    L.append("")
    for g, table in groups.items():
        L.append(f"**{g}** (mean over files; inclination and heading in degrees, bias error "
                 "in °/s)")
        L.append("")
        L.append("| filter | causal | files | inclination RMSE | inclination max | "
                 "heading RMSE | bias error | NaN | samples/s |")
        L.append("|---|---|---|---|---|---|---|---|---|")
        order = lambda t: (t["kind"] != "ours", not t["causal"], t["incl_rmse_deg"] or 1e9)
        for t in sorted(table, key=order):
            name = f"**{t['filter']}**" if t["kind"] == "ours" else t["filter"]
            bias = fmt(t["bias_err_dps"], 3) + (" ≈" if t["bias_approx"] and
                                                t["bias_err_dps"] is not None else "")
            rate = fmt_rate(t["samples_per_s"]) + ("¹" if t["kind"] == "ours" and
                                                   t["timing"].startswith("fuse") else "")
            L.append(f"| {name} | {'yes' if t['causal'] else '**no**'} | {t['files']} | "
                     f"{fmt(t['incl_rmse_deg'])} | {fmt(t['incl_max_deg'])} | "
                     f"{fmt(t['heading_rmse_deg'])} | {bias} | {t['nan']} | {rate} |")
        L.append("")
    notes = ["Heading: only where the filter uses a magnetometer. Bias error: RMS of "
             "|estimated − true gyro bias| over the last half of each file, for filters that "
             "estimate one."]
    if any(r.bias_approx for r in recs):
        notes.append("≈: against the approximate constant turn-on bias the data README states "
                     "(EuRoC V1_02: (−0.002, 0.020, 0.078) rad/s), not a measured truth.")
    if any(t["kind"] == "ours" and t["timing"].startswith("fuse")
           for table in groups.values() for t in table):
        notes.append("¹ `attitude fuse` wall time on the file (process start and CSV I/O "
                     "included): `attitude bench` is not in this build.")
    notes.append("Peers' samples/s: their update over the whole file, timed in-process "
                 "(VQF and RIANN in C++/ONNX; Fusion and ahrs called from a Python loop).")
    L += [f"- {n}" for n in notes]
    L.append("")
    L.append("Throughput on one core, the same run:")
    L.append("")
    L.append("| what | samples/s |")
    L.append("|---|---|")
    if bench:
        for name, b in bench["filters"].items():
            L.append(f"| `attitude bench`: **{name}** | {fmt_rate(b['samples_per_s'])} |")
    if vqf_core:
        for key, how in (("batched", f"in calls of {vqf_core['batch']:,} samples"),
                         ("one_call", "in one call (fresh output memory)")):
            v = vqf_core[key]
            L.append(f"| VQF C++ core, `vqf.VQF.updateBatch`, {vqf_core['samples']:,} samples "
                     f"{how}, best / median of {vqf_core['runs']} | "
                     f"{fmt_rate(v['best_samples_per_s'])} / "
                     f"{fmt_rate(v['median_samples_per_s'])} |")
    L.append("")
    L.append("Per file:")
    L.append("")
    L.append("| file | filter | inclination RMSE | max | heading RMSE | bias error | NaN | "
             "samples/s |")
    L.append("|---|---|---|---|---|---|---|---|")
    for rec in recs:
        for row in rows:
            x = row.results.get(rec.name)
            if x is None:
                continue
            L.append(f"| {rec.name} | {row.name} | {fmt(x.get('incl_rmse_deg'))} | "
                     f"{fmt(x.get('incl_max_deg'))} | {fmt(x.get('heading_rmse_deg'))} | "
                     f"{fmt(x.get('bias_err_dps'), 3)} | {x['nan']} | "
                     f"{fmt_rate(x.get('samples_per_s'))} |")
    L.append("")
    return "\n".join(L)


# ---------------------------------------------------------------------------------------
# Main
# ---------------------------------------------------------------------------------------

def parse_args(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="See the module docstring (head of the file) for the "
                                        "metrics' definitions.")
    ap.add_argument("inputs", nargs="*", type=Path,
                    help="more CSV files or directories of them (group 'other')")
    ap.add_argument("--shared", type=Path, default=REPO.parent / "shared",
                    help="the project's shared folder; its data/*.csv are inputs "
                         "(default: ../shared beside the checkout)")
    ap.add_argument("--synthetic", type=Path, action="append", default=[],
                    help="a synthetic set: a directory of CSVs (with manifest.json if present)")
    ap.add_argument("--no-shared", action="store_true", help="skip the shared data (the EuRoC flight and the BROAD trials)")
    ap.add_argument("--binary", type=Path, default=target_dir() / "release" / "attitude",
                    help="the attitude binary (default: $CARGO_TARGET_DIR/release/attitude)")
    ap.add_argument("--filters", default="auto",
                    help="our filters, comma-separated; 'auto' asks the binary, 'none' skips")
    ap.add_argument("--no-heading", default=DEFAULT_NO_HEADING,
                    help="our filters whose heading error is not to be reported even when they "
                         "say they observe heading (comma-separated; default none)")
    ap.add_argument("--peers", default="all",
                    help=f"peers, comma-separated, from: {', '.join(p.name for p in PEERS)}; "
                         "'none' skips them")
    ap.add_argument("--vqf-core-samples", type=int, default=2_000_000,
                    help="samples for VQF's C++ core throughput (0 skips; default 2000000)")
    ap.add_argument("--make-paper-sims", type=Path, metavar="DIR",
                    help="first record the paper's simulations (sim 1 at 100 Hz, sim 2 at 100, "
                         "400 and 1000 Hz) into DIR as a synthetic set, and compare on it too")
    ap.add_argument("--sim-duration", type=float, default=60.0,
                    help="seconds per paper simulation (default 60)")
    ap.add_argument("--out", type=Path, help="write the Markdown table here too")
    ap.add_argument("--json", type=Path, help="write every number as JSON here")
    ap.add_argument("--setup", action="store_true",
                    help="create/refresh the venv under the target dir with the pinned peers")
    ap.add_argument("--self-test", action="store_true", help="run the metric tests and exit")
    return ap.parse_args(argv)


def main(argv):
    args = parse_args(argv)
    enter_venv(argv, args.setup)
    init_frames()
    if args.self_test:
        suite = unittest.defaultTestLoader.loadTestsFromTestCase(MetricTests)
        suite.addTests(unittest.defaultTestLoader.loadTestsFromTestCase(PeerFrameTests))
        ok = unittest.TextTestRunner(verbosity=2).run(suite).wasSuccessful()
        return 0 if ok else 1

    if args.make_paper_sims:
        make_paper_sims(args.binary, args.make_paper_sims, args.sim_duration, seed=1)
        args.synthetic.append(args.make_paper_sims)
    recs = []
    if not args.no_shared:
        shared = sorted((args.shared / "data").glob("*.csv"))
        for f in shared:
            recs.append(read_csv(f, "EuRoC" if f.name.lower().startswith("euroc") else "shared"))
        for f in sorted((args.shared / "data" / "broad").glob("*.csv")):
            recs.append(read_csv(f, "BROAD"))
    for d in args.synthetic:
        recs += load_inputs([d], "synthetic")
    recs += load_inputs(args.inputs, "other")
    if not recs:
        sys.exit("no inputs")

    ours = []
    if args.filters != "none":
        if not args.binary.exists():
            sys.exit(f"no binary at {args.binary}: `cargo build --release` (or --binary PATH)")
        ours = binary_filters(args.binary) if args.filters == "auto" else \
            [f.strip() for f in args.filters.split(",") if f.strip()]
    no_heading = {f.strip() for f in args.no_heading.split(",") if f.strip()}
    peers = [] if args.peers == "none" else PEERS if args.peers == "all" else \
        [p for p in PEERS if p.name in {x.strip() for x in args.peers.split(",")}]

    load_at_start = os.getloadavg()[0]
    rows = {}
    with tempfile.TemporaryDirectory(prefix="compare_filters_") as tmp:
        for rec in recs:
            print(f"{rec.name}: {rec.n} samples at {rec.rate_hz:g} Hz"
                  f"{', with a field' if rec.mag is not None else ''}", file=sys.stderr)
            runs = []
            for name in ours:
                runs.append((Row(name, "ours", True),
                             lambda n=name: run_ours(args.binary, rec, n, no_heading, Path(tmp))))
            for p in peers:
                variants = [False] + ([True] if p.mag and rec.mag is not None else [])
                for use_mag in variants:
                    label = p.name + (" 9D" if use_mag else "")
                    runs.append((Row(label, "peer", p.causal, p.note),
                                 lambda p=p, m=use_mag: p.fn(rec, m)))
            for proto, run in runs:
                row = rows.setdefault(proto.name, proto)
                est = run()
                m = score(rec, est)
                m["samples_per_s"] = rec.n / est.seconds if est.seconds > 0 else None
                m["timing"] = est.timing
                row.results[rec.name] = m
                print(f"  {row.name:<20} inclination {fmt(m.get('incl_rmse_deg')):>6} ° RMSE"
                      f"  max {fmt(m.get('incl_max_deg')):>6}"
                      f"  heading {fmt(m.get('heading_rmse_deg')):>6}"
                      f"  bias {fmt(m.get('bias_err_dps'), 3):>6} °/s  NaN {m['nan']}",
                      file=sys.stderr)
    rows = list(rows.values())

    bench = bench_ours(args.binary, ours) if ours else None
    if bench:
        for row in rows:
            b = bench["filters"].get(row.name)
            if row.kind == "ours" and b:
                for m in row.results.values():
                    m["samples_per_s"] = b["samples_per_s"]
                    m["timing"] = "attitude bench (in memory, one thread)"
    vqf_core = None
    if args.vqf_core_samples > 0 and any(p.name == "vqf" for p in peers):
        vqf_core = bench_vqf_core(args.vqf_core_samples, 5, recs[0])

    groups = group_means(rows, recs)
    meta = {"date": time.strftime("%Y-%m-%d"),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, load average "
                       f"{load_at_start:.1f} at the start, Python {platform.python_version()}",
            "command": " ".join(["python3", "scripts/compare_filters.py"] + argv),
            "versions": peer_versions()}
    md = markdown(rows, recs, groups, bench, vqf_core, meta)
    print(md)
    if args.out:
        args.out.write_text(md)
    if args.json:
        args.json.write_text(json.dumps({
            "meta": meta,
            "files": [{"name": r.name, "group": r.group, "rate_hz": r.rate_hz,
                       "scenario": r.scenario, "samples": r.n, "has_mag": r.mag is not None,
                       "bias_truth": None if r.bias_true is None else
                       ("approximate" if r.bias_approx else "column")} for r in recs],
            "filters": [{"name": r.name, "kind": r.kind, "causal": r.causal, "note": r.note,
                         "results": r.results} for r in rows],
            "groups": groups, "bench": bench, "vqf_core": vqf_core}, indent=1))
    return 0


def peer_versions():
    from importlib import metadata
    out = {}
    for p in ("vqf", "riann", "onnxruntime", "imufusion", "AHRS", "numpy"):
        try:
            out[p] = metadata.version(p)
        except metadata.PackageNotFoundError:
            out[p] = None
    return out


# ---------------------------------------------------------------------------------------
# Self-test (`--self-test`)
# ---------------------------------------------------------------------------------------

class MetricTests(unittest.TestCase):
    def setUp(self):
        self.yaw50 = quat_about([0, 0, 1], 50.0)

    def test_identical_attitudes_have_no_error(self):
        q = quat_about([1, 2, 3], 77.0)
        self.assertAlmostEqual(float(inclination_error_deg(q, q)), 0.0, places=5)
        self.assertAlmostEqual(float(heading_error_deg(q, q)), 0.0, places=6)

    def test_a_quaternion_and_its_negative_have_no_error(self):
        q = quat_about([1, -2, 0.5], 140.0)
        self.assertAlmostEqual(float(inclination_error_deg(q, -q)), 0.0, places=5)
        self.assertAlmostEqual(float(heading_error_deg(q, -q)), 0.0, places=6)

    def test_a_tilt_in_the_body_frame_is_an_inclination_error_only(self):
        est = quat_mul(self.yaw50, quat_about([1, 0, 0], 10.0))
        self.assertAlmostEqual(float(inclination_error_deg(self.yaw50, est)), 10.0, places=6)
        self.assertAlmostEqual(float(heading_error_deg(self.yaw50, est)), 0.0, places=6)

    def test_a_tilt_about_a_world_horizontal_axis_is_an_inclination_error_only(self):
        true = quat_mul(self.yaw50, quat_about([0, 1, 0], 30.0))
        est = quat_mul(quat_about([1, 1, 0], 12.0), true)
        self.assertAlmostEqual(float(inclination_error_deg(true, est)), 12.0, places=6)
        self.assertAlmostEqual(float(heading_error_deg(true, est)), 0.0, places=6)

    def test_a_turn_about_the_world_vertical_is_a_heading_error_only(self):
        true = quat_mul(self.yaw50, quat_about([1, 0, 0], 35.0))
        for yaw in (30.0, -30.0, 170.0):
            est = quat_mul(quat_about([0, 0, 1], yaw), true)
            self.assertAlmostEqual(float(inclination_error_deg(true, est)), 0.0, places=5)
            self.assertAlmostEqual(float(heading_error_deg(true, est)), yaw, places=6)

    def test_heading_error_wraps_across_180_degrees(self):
        true = quat_about([0, 0, 1], 179.0)
        est = quat_about([0, 0, 1], -179.0)
        self.assertAlmostEqual(float(heading_error_deg(true, est)), 2.0, places=6)
        self.assertAlmostEqual(float(heading_error_deg(est, true)), -2.0, places=6)
        self.assertEqual(float(wrap_deg(-180.0)), 180.0)
        self.assertEqual(float(wrap_deg(540.0)), 180.0)

    def test_heading_error_is_meaningful_with_the_body_pitched_to_90_degrees(self):
        true = quat_mul(self.yaw50, quat_about([0, 1, 0], 90.0))
        est = quat_mul(quat_about([0, 0, 1], 20.0), true)
        self.assertAlmostEqual(float(heading_error_deg(true, est)), 20.0, places=6)
        self.assertAlmostEqual(float(inclination_error_deg(true, est)), 0.0, places=5)

    def test_an_upside_down_estimate_is_180_degrees_off(self):
        est = quat_about([1, 0, 0], 180.0)
        self.assertAlmostEqual(float(inclination_error_deg(np.array([1.0, 0, 0, 0]), est)),
                               180.0, places=5)

    def test_the_error_functions_work_on_arrays(self):
        true = np.tile(self.yaw50, (3, 1))
        est = np.stack([quat_mul(self.yaw50, quat_about([0, 1, 0], a)) for a in (0, 5, 10)])
        np.testing.assert_allclose(inclination_error_deg(true, est), [0, 5, 10], atol=1e-5)

    def test_bias_error_is_the_rms_norm_over_the_last_half(self):
        est = np.zeros((4, 3))
        est[2:] = [[0.01, 0.0, 0.0], [0.0, 0.0, -0.03]]   # errors in the last half only
        est[:2] = 100.0                                   # first half ignored
        expected = math.degrees(math.sqrt((0.01 ** 2 + 0.03 ** 2) / 2))
        self.assertAlmostEqual(bias_error_dps(est, np.zeros(3)), expected, places=9)

    def test_score_counts_nan_estimates_and_leaves_them_out(self):
        n = 10
        q_true = np.tile([1.0, 0, 0, 0], (n, 1))
        q_true[0] = np.nan                                       # no truth there
        q_est = np.tile(quat_about([1, 0, 0], 3.0), (n, 1))
        q_est[5] = np.nan
        rec = Recording("r", Path("r.csv"), "test", np.arange(n) * 0.01, np.zeros((n, 3)),
                        np.zeros((n, 3)), None, q_true)
        m = score(rec, Estimate(q_est, None, False, 1.0, ""))
        self.assertEqual(m["nan"], 1)
        self.assertEqual(m["truth_samples"], 9)
        self.assertAlmostEqual(m["incl_rmse_deg"], 3.0, places=5)
        self.assertNotIn("heading_rmse_deg", m)


    def test_filter_names_are_read_from_either_form_of_clap_help(self):
        long_form = ("      --filter <FILTER>\n          Filter to run\n\n"
                     "          Possible values:\n          - paper: the paper's filter\n"
                     "          - mekf:  error-state quaternion filter\n\n"
                     "      --acc-noise-var <VAR>\n          Possible values:\n"
                     "          - not-a-filter: x\n")
        short_form = "  --filter <FILTER>  Filter to run [possible values: paper, keel]\n  -h"
        self.assertEqual(filter_values_from_help(long_form), ["paper", "mekf"])
        self.assertEqual(filter_values_from_help(short_form), ["paper", "keel"])
        self.assertEqual(filter_values_from_help("no such option"), [])

    def test_bench_rates_are_found_in_a_list_or_a_nested_object(self):
        flat = [{"filter": "paper", "samples_per_s": 3.5e6, "ns_per_step": 285.0}]
        nested = {"machine": "x", "results": {"filters": [{"name": "keel",
                                                           "samples_per_second": 4e6}]}}
        self.assertEqual(bench_rates(flat)["paper"]["samples_per_s"], 3.5e6)
        self.assertEqual(bench_rates(nested), {"keel": {"samples_per_s": 4e6,
                                                         "ns_per_step": None}})
        self.assertEqual(bench_rates({"samples_per_s": 1.0}), {})


class PeerFrameTests(unittest.TestCase):
    """Each peer's conversion to body → ENU, on a static tilted pose with a known field: the
    9D variants must give the whole attitude, the 6D ones the vertical."""

    @classmethod
    def setUpClass(cls):
        try:
            import vqf, riann, imufusion, ahrs  # noqa: F401
        except ImportError as e:
            raise unittest.SkipTest(f"peers not installed: {e}")
        fs, n = 100.0, 3000
        cls.q_true = quat_mul(quat_about([0, 0, 1], 40.0),
                              quat_mul(quat_about([0, 1, 0], 20.0), quat_about([1, 0, 0], 30.0)))
        up = up_in_body(cls.q_true)
        field_enu = np.array([0.0, 20.0, -40.0])           # north and down, as in Europe
        field_body = quat_mul(quat_mul(quat_conj(cls.q_true), np.r_[0.0, field_enu]),
                              cls.q_true)[1:]
        cls.rec = Recording("static", Path("static.csv"), "test", np.arange(n) / fs,
                            np.zeros((n, 3)), np.tile(9.81 * up, (n, 1)),
                            np.tile(field_body, (n, 1)), np.tile(cls.q_true, (n, 1)),
                            rate_hz=fs)

    def test_every_peer_converges_to_the_true_attitude(self):
        for p in PEERS:
            for use_mag in ([False, True] if p.mag else [False]):
                with self.subTest(peer=p.name, mag=use_mag):
                    q = p.fn(self.rec, use_mag).q[-1]
                    self.assertLess(float(inclination_error_deg(self.q_true, q)), 1.0)
                    if use_mag:
                        self.assertLess(abs(float(heading_error_deg(self.q_true, q))), 1.0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
