#!/usr/bin/env python3
"""Python reference of the GTA-UAV pairing (spec-dataset.md section 4).

Reproduces the reference scripts' candidate window and IoU: for each zoom,
the tile under the camera by `int(p + L - 1) // L - 1`, the +-radius window
`range(max(0, t - r), min(t + r, 2**z) + 1)`, shapely polygon IoU of the
footprint (ordered with a convex hull, as `order_points`) against each
candidate tile square, positives `iou > 0.39`, pos+semipos `iou > 0.14`.

Reads a JSON job from argv[1]:
  {"map_px": 24576, "zooms": [4,5,6,7], "radius": 6,
   "positive": 0.39, "semi": 0.14, "drop_last": false,
   "frames": [{"corners": [[x, y] x4], "camera": [x, y]}, ...]}
(satellite pixels) and writes to argv[2]:
  {"seconds": total pairing time, "frame_seconds": [per frame],
   "frames": [{"pos": [[z, x, y, iou], ...], "semipos": [...]}, ...]}

`drop_last` skips tiles with x or y == 2**z - 1 (they are not written by
the reference's tiler); tiles at index 2**z (outside the mosaic, which the
reference's window includes) are skipped too, since no such file exists.
Needs shapely (and scipy for the hull, as the reference; falls back to
shapely's hull without it).
"""
import json
import sys
import time

from shapely.geometry import Polygon

try:
    from scipy.spatial import ConvexHull

    def order_points(points):
        hull = ConvexHull(points)
        return [points[i] for i in hull.vertices]
except ImportError:  # pragma: no cover
    from shapely.geometry import MultiPoint

    def order_points(points):
        return list(MultiPoint(points).convex_hull.exterior.coords)[:-1]


def tile_under(p, tile_length):
    return int(p + tile_length - 1) // tile_length - 1


def pair(job, frame):
    map_px = job["map_px"]
    r = job["radius"]
    pos, semi = [], []
    poly_p = Polygon(order_points([tuple(c) for c in frame["corners"]]))
    poly_p_area = poly_p.area
    cx, cy = frame["camera"]
    for z in job["zooms"]:
        tile_length = map_px // (2 ** z)
        n = 2 ** z
        tx, ty = tile_under(cx, tile_length), tile_under(cy, tile_length)
        last = n - 1 if job.get("drop_last") else n
        for xi in range(max(0, tx - r), min(tx + r, n) + 1):
            for yi in range(max(0, ty - r), min(ty + r, n) + 1):
                if xi >= last or yi >= last:
                    continue
                tile = [
                    (xi * tile_length, yi * tile_length),
                    ((xi + 1) * tile_length, yi * tile_length),
                    (xi * tile_length, (yi + 1) * tile_length),
                    ((xi + 1) * tile_length, (yi + 1) * tile_length),
                ]
                poly_t = Polygon(order_points(tile))
                inter = poly_p.intersection(poly_t).area
                iou = inter / (poly_p_area + poly_t.area - inter)
                if iou > job["positive"]:
                    pos.append([z, xi, yi, iou])
                if iou > job["semi"]:
                    semi.append([z, xi, yi, iou])
    return {"pos": pos, "semipos": semi}


def main():
    with open(sys.argv[1]) as f:
        job = json.load(f)
    out, times = [], []
    t0 = time.perf_counter()
    for fr in job["frames"]:
        t = time.perf_counter()
        out.append(pair(job, fr))
        times.append(time.perf_counter() - t)
    dt = time.perf_counter() - t0
    with open(sys.argv[2], "w") as f:
        json.dump({"seconds": dt, "frame_seconds": times, "frames": out}, f)


if __name__ == "__main__":
    main()
