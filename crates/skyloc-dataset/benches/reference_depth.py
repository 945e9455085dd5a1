#!/usr/bin/env python3
"""numpy reference of the two top-down depth splats of spec-dataset section 8.

Written from the spec (GTA-UAV-MM and UAV-VisLoc-MM scripts), with the same
binning expression, epsilons, last-write-wins and quantisation as
skyloc_dataset::depth::{gta_splat, visloc_splat}.

  --impl numpy  shifted sums in the Rust compatibility modes' order
                (bit-identical outputs)
  --impl scipy  scipy.signal.convolve2d (what a script would call;
                the default when scipy is installed)

Usage:
  reference_depth.py --points pts.f64 --variant gta|visloc [--half H]
      [--width W --height H] [--yaw DEG] [--repeat R] [--out result.raw]
      [--impl numpy|scipy]

pts.f64: raw little-endian float64, N x 3 row-major.
Prints one JSON line {"variant", "impl", "ms_per_frame", "n_points", ...};
--out writes the output image as raw little-endian uint16 (gta) or uint8
(visloc), row-major.
"""
import argparse
import json
import math
import sys
import time

import numpy as np

try:
    import scipy.signal as _signal
except ImportError:  # pragma: no cover
    _signal = None

EPS = 1e-6


def unit(v):
    lo, hi = v.min(), v.max()
    if hi > lo:
        return (v - lo) / (hi - lo)
    return np.zeros_like(v)


def bin_axis(u, n):
    xn = u * n
    f = np.floor(xn)
    idx = np.clip(f, 0, n - 1).astype(np.int64)
    return idx, xn - f


def box_sum_numpy(a, h):
    """Shifted additions: dx ascending along rows, then dy ascending."""
    H, W = a.shape
    ap = np.pad(a, ((0, 0), (h, h)))
    tmp = np.zeros_like(a)
    for j in range(2 * h + 1):
        tmp += ap[:, j:j + W]
    tp = np.pad(tmp, ((h, h), (0, 0)))
    out = np.zeros_like(a)
    for i in range(2 * h + 1):
        out += tp[i:i + H, :]
    return out


def correlate_numpy(a, k):
    """Weighted shifted sums: dy outer, dx inner, ascending."""
    H, W = a.shape
    h = k.shape[0] // 2
    ap = np.pad(a, h)
    out = np.zeros_like(a)
    for i in range(2 * h + 1):
        for j in range(2 * h + 1):
            out += ap[i:i + H, j:j + W] * k[i, j]
    return out


def box(a, h, impl):
    if impl == "scipy":
        return _signal.convolve2d(a, np.ones((2 * h + 1, 2 * h + 1)), mode="same",
                                  boundary="fill", fillvalue=0.0)
    return box_sum_numpy(a, h)


def conv(a, k, impl):
    if impl == "scipy":
        return _signal.convolve2d(a, k, mode="same", boundary="fill", fillvalue=0.0)
    return correlate_numpy(a, k)


def gta_splat(pts, width=960, height=540, half=5, impl="numpy", box_mean=False):
    pts = pts[np.isfinite(pts).all(axis=1)]
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    col, dx = bin_axis(unit(x), width)
    row, dy = bin_axis(unit(y), height)
    d = unit(z)
    s = 1.0 / (dx * dx + dy * dy + EPS)
    S = np.zeros((height, width))
    D = np.zeros((height, width))
    S[row, col] = s  # repeated indices: last write wins
    D[row, col] = d
    num = box(S * D, half, impl)
    den = box(S, half, impl)
    if box_mean:
        area = float((2 * half + 1) ** 2)
        num = num / area
        den = den / area
    depth = num / (den + EPS)
    lo, hi = depth.min(), depth.max()
    if hi > lo:
        return ((depth - lo) / (hi - lo) * 65535.0).astype(np.uint16)
    return np.zeros(depth.shape, np.uint16)


def visloc_kernel(h):
    k = 2 * h + 1
    dy, dx = np.meshgrid(np.arange(k) - h, np.arange(k) - h, indexing="ij")
    dy = dy.astype(np.float64)
    dx = dx.astype(np.float64)
    w = 1.0 / (dx * dx + dy * dy + EPS)
    w[h, h] = 1e6
    return w


def visloc_splat(pts, yaw_deg, width=384, height=384, half=6, impl="numpy"):
    pts = pts[np.isfinite(pts).all(axis=1)]
    t = math.radians(-yaw_deg)
    c, s = math.cos(t), math.sin(t)
    x = c * pts[:, 0] - s * pts[:, 1]
    y = s * pts[:, 0] + c * pts[:, 1]
    col, _ = bin_axis(unit(x), width)
    rb, _ = bin_axis(unit(y), height)
    row = height - 1 - rb  # north-up
    d = unit(pts[:, 2])
    valid = np.zeros((height, width))
    D = np.zeros((height, width))
    valid[row, col] = 1.0
    D[row, col] = d
    k = visloc_kernel(half)
    num = conv(valid * D, k, impl)
    den = conv(valid, k, impl)
    depth = num / (den + EPS)
    return (np.clip(depth, 0.0, 1.0) * 255.0).astype(np.uint8)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--points", required=True)
    ap.add_argument("--variant", choices=["gta", "visloc"], default="gta")
    ap.add_argument("--half", type=int, default=None)
    ap.add_argument("--width", type=int, default=None)
    ap.add_argument("--height", type=int, default=None)
    ap.add_argument("--yaw", type=float, default=0.0)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=None)
    ap.add_argument("--impl", choices=["numpy", "scipy"],
                    default="scipy" if _signal is not None else "numpy")
    a = ap.parse_args()
    if a.impl == "scipy" and _signal is None:
        sys.exit("scipy is not installed; use --impl numpy")
    pts = np.fromfile(a.points, dtype="<f8").reshape(-1, 3)
    if a.variant == "gta":
        w, h, half = a.width or 960, a.height or 540, 5 if a.half is None else a.half
        run = lambda: gta_splat(pts, w, h, half, a.impl)
    else:
        w, h, half = a.width or 384, a.height or 384, 6 if a.half is None else a.half
        run = lambda: visloc_splat(pts, a.yaw, w, h, half, a.impl)
    if a.repeat > 1:
        run()  # warm-up
    t0 = time.perf_counter()
    c0 = time.process_time()
    for _ in range(a.repeat):
        out = run()
    ms = (time.perf_counter() - t0) * 1e3 / a.repeat
    cpu_ms = (time.process_time() - c0) * 1e3 / a.repeat
    if a.out:
        out.astype("<u2" if out.dtype == np.uint16 else "u1").tofile(a.out)
    print(json.dumps({"variant": a.variant, "impl": a.impl, "ms_per_frame": ms, "cpu_ms_per_frame": cpu_ms,
                      "n_points": int(pts.shape[0]), "width": w, "height": h,
                      "half": half, "numpy": np.__version__}))


if __name__ == "__main__":
    main()
