#!/usr/bin/env python3
"""A multirotor flight with linear rotor drag, as a CSV `attitude fuse` and `eval` read.

    python3 scripts/drag_flight.py OUT.csv [RATE_HZ=200] [MU_PER_S=0.35]

The dynamics alone make it: a world velocity that starts from a hover and turns and dashes at up
to 10 m/s (two minutes); the body z axis along a − g + μ·v, which makes the specific force exactly
f_b = (−μ·v_bx, −μ·v_by, T); the attitude from that axis and a slowly swinging yaw; the gyro from
the attitude's derivative. White noise (gyro 0.003 rad/s, accelerometer 0.05 m/s² per sample) and
a constant gyro bias. The same model as `services/fuser/tests/multirotor_drag_model.rs`, written
apart from the filter (numpy).
"""
import numpy as np, sys
rate = float(sys.argv[2]) if len(sys.argv) > 2 else 200.0
mu = float(sys.argv[3]) if len(sys.argv) > 3 else 0.35
dur = 120.0; G = 9.80665; g = np.array([0, 0, -G])
rng = np.random.default_rng(1)
def vel(t):
    return np.array([8*np.sin(2*np.pi*t/20), 6*np.sin(2*np.pi*t/13+1), 0.5*np.sin(2*np.pi*t/7)]) * (lambda s: s*s*s*(10-15*s+6*s*s))(min(1, max(0, (t-2)/5)))
def R_of(t, h=1e-4):
    a = (vel(t+h) - vel(t-h)) / (2*h)
    u = a - g + mu*vel(t)
    z = u/np.linalg.norm(u)
    psi = 0.8*np.sin(2*np.pi*t/17)
    xc = np.array([np.cos(psi), np.sin(psi), 0])
    y = np.cross(z, xc); y /= np.linalg.norm(y)
    x = np.cross(y, z)
    return np.column_stack([x, y, z]), a
def quat(R):
    w = np.sqrt(max(0, 1 + R[0,0] + R[1,1] + R[2,2]))/2
    return np.array([w, (R[2,1]-R[1,2])/(4*w), (R[0,2]-R[2,0])/(4*w), (R[1,0]-R[0,1])/(4*w)])
n = int(dur*rate); bias = np.array([0.01, -0.008, 0.005])
with open(sys.argv[1], "w") as f:
    f.write("seq,t_ns,t_s,gyr_x,gyr_y,gyr_z,acc_x,acc_y,acc_z,q_w,q_x,q_y,q_z\n")
    for k in range(n):
        t = k/rate; h = 1e-4
        R, a = R_of(t); R1, _ = R_of(t+h); R0, _ = R_of(t-h)
        W = R.T @ (R1 - R0)/(2*h); w = np.array([W[2,1], W[0,2], W[1,0]])
        fb = R.T @ (a - g)
        gy = w + bias + rng.normal(0, 0.003, 3)
        ac = fb + rng.normal(0, 0.05, 3)
        q = quat(R)
        f.write(f"{k},{int(round(t*1e9))},{t},{gy[0]},{gy[1]},{gy[2]},{ac[0]},{ac[1]},{ac[2]},{q[0]},{q[1]},{q[2]},{q[3]}\n")
