"""OpenCV on the inputs `bench_match` wrote: SIFT + BFMatcher (ratio 0.8)
+ solvePnPRansac (SQPnP), map keypoints lifted through the same
georeference and elevation. Prints one JSON object per case and thread
count, in the same fields as the skyloc rows.

usage: python opencv_peer.py OUT_DIR [REPEAT]
"""
import json
import math
import sys
import time

import cv2
import numpy as np

RATIO = 0.8
THRESHOLD_PX = 4.0
ITERATIONS = 10000
CONFIDENCE = 0.9999
MIN_INLIERS = 12


def lift(case, pts):
    """Map pixels (pixel centres) -> 3D through the geotransform and the
    DSM (bilinear, NaN = no data) or the constant ground height."""
    x0, a, b, y0, c, d = case["geo"]
    col, row = pts[:, 0] + 0.5, pts[:, 1] + 0.5
    X = x0 + a * col + b * row
    Y = y0 + c * col + d * row
    if "dsm" in case:
        w, h = case["dsm_size"]
        z = np.fromfile(case["dsm"], dtype="<f4").reshape(h, w)
        gx0, ga, gb, gy0, gc, gd = case["dsm_geo"]
        det = ga * gd - gb * gc
        dc = (gd * (X - gx0) - gb * (Y - gy0)) / det - 0.5
        dr = (ga * (Y - gy0) - gc * (X - gx0)) / det - 0.5
        c0 = np.clip(np.floor(dc).astype(int), 0, w - 2)
        r0 = np.clip(np.floor(dr).astype(int), 0, h - 2)
        fc, fr = np.clip(dc - c0, 0, 1), np.clip(dr - r0, 0, 1)
        Z = ((1 - fr) * ((1 - fc) * z[r0, c0] + fc * z[r0, c0 + 1])
             + fr * ((1 - fc) * z[r0 + 1, c0] + fc * z[r0 + 1, c0 + 1]))
    else:
        Z = np.full_like(X, case["ground_z"])
    return np.stack([X, Y, Z], axis=1)


def rot_err_deg(ra, rb):
    tr = np.trace(ra.T @ rb)
    return math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1) / 2))))


def run(case, threads, repeat):
    cv2.setNumThreads(threads)
    sift = cv2.SIFT_create()
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    mimg = cv2.imread(str(case["map"]), cv2.IMREAD_GRAYSCALE)
    t_map, t_frame, errs, rots, ok = [], [], [], [], 0
    for rep in range(repeat):
        t = time.perf_counter()
        mk, md = sift.detectAndCompute(mimg, None)
        mpts = np.array([k.pt for k in mk], dtype=np.float64)
        mxyz = lift(case, mpts)
        t_map.append((time.perf_counter() - t) * 1e3)
        for fr in case["frames"]:
            img = cv2.imread(str(fr["image"]), cv2.IMREAD_GRAYSCALE)
            cam = fr["camera"]
            K = np.array([[cam["fx"], 0, cam["cx"] - 0.5], [0, cam["fy"], cam["cy"] - 0.5], [0, 0, 1]])
            dist = np.array([cam["k1"], cam["k2"], 0, 0], dtype=np.float64)
            t = time.perf_counter()
            fk, fd = sift.detectAndCompute(img, None)
            pose = None
            if fd is not None and len(fk) >= 2:
                good = [m for m, n in (p for p in matcher.knnMatch(fd, md, k=2) if len(p) == 2)
                        if m.distance < RATIO * n.distance]
                good = [m for m in good if np.isfinite(mxyz[m.trainIdx]).all()]
                if len(good) >= 6:
                    obj = np.array([mxyz[m.trainIdx] for m in good])
                    origin = obj.mean(axis=0)
                    imgp = np.array([fk[m.queryIdx].pt for m in good])
                    okp, rvec, tvec, inl = cv2.solvePnPRansac(
                        obj - origin, imgp, K, dist, iterationsCount=ITERATIONS,
                        reprojectionError=THRESHOLD_PX, confidence=CONFIDENCE, flags=cv2.SOLVEPNP_SQPNP)
                    if okp and inl is not None and len(inl) >= MIN_INLIERS:
                        R, _ = cv2.Rodrigues(rvec)
                        pose = (R, (-R.T @ tvec).ravel() + origin)
            t_frame.append((time.perf_counter() - t) * 1e3)
            if rep == 0 and pose is not None:
                ok += 1
                gt_c = np.array(fr["truth"]["centre"])
                errs.append(float(np.linalg.norm(pose[1] - gt_c)))
                rots.append(rot_err_deg(pose[0], np.array(fr["truth"]["r"])))
    med = lambda v: float(np.median(v)) if v else float("nan")
    print(json.dumps({"impl": "opencv " + cv2.__version__, "case": case["name"], "threads": threads,
                      "map_ms": med(t_map), "frame_ms": med(t_frame), "total_ms": med(t_map) + med(t_frame),
                      "localised": f"{ok}/{len(case['frames'])}", "median_error": med(errs),
                      "median_deg": med(rots), "units": case["units"]}))


def main():
    out = sys.argv[1]
    repeat = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    with open(f"{out}/cases.json") as f:
        cases = json.load(f)["cases"]
    for case in cases:
        for threads in (1, 2):
            run(case, threads, repeat)


if __name__ == "__main__":
    main()
