"""Write a synthetic high-speed clip as .npz with three lines of numpy.

A vertical sinusoidal grating I = 0.5 + 0.4 sin(2 pi (x - v t) / lam)
moving at v px/s, captured at FPS frames/s with exposure EXP seconds; each
frame is the exact time average of I over its exposure window (closed form),
quantised to 16 bits. Usage: python examples/make_grating.py OUT.npz
"""

import sys

import numpy as np

W, H, N, FPS, EXP, LAM, V = 256, 64, 100, 500.0, 1.9e-3, 16.0, 100.0
t0 = np.arange(N) / FPS
x = np.arange(W) + 0.5
k = 2 * np.pi / LAM
# mean of sin(k(x - v t)) over [t0, t0 + EXP] = (cos(k(x - v t1)) - cos(k(x - v t0))) / (k v EXP)
avg = (np.cos(k * (x[None] - V * (t0[:, None] + EXP))) - np.cos(k * (x[None] - V * t0[:, None]))) / (k * V * EXP)
frames = np.repeat((0.5 + 0.4 * avg)[:, None, :], H, axis=1)
np.savez(sys.argv[1], frames=np.rint(frames * 65535).astype(np.uint16), t_start=t0, t_end=t0 + EXP)
