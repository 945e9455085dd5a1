"""Peers on the clouds written by `examples/bench_icp.rs`: small_gicp and
Open3D with the same parameters (max correspondence 2 m, k = 20, identity
start, rotation/translation tolerances as given), 1 and 2 threads.

Usage: python benches/peers.py DIR SIZES ROT_EPS_RAD TRANS_EPS
(e.g. `target/icp-bench 10000,100000 1e-5 1e-5`). Set VOXEL=0.1 to voxel-downsample both clouds inside "prepare". Set NO_O3D=1 to skip Open3D (skipped above 2e4 points unless O3D_BIG=1). Open3D
runs its own OpenMP threads (all cores) whatever the row says; its "1" rows
compare with the other libraries' 2-thread rows. "peak MiB over input" is the
growth of VmHWM (reset through /proc/self/clear_refs) over the RSS before the
case: memory the allocator already holds is reused and not counted, so only
each size's first (1-thread) rows are meaningful.
"""
import os
import sys
import time

import numpy as np
import small_gicp

try:
    import open3d as o3d
except Exception as e:  # noqa: BLE001 - open3d is optional
    print(f"open3d is not importable ({e}): no Open3D rows", file=sys.stderr)
    o3d = None

REPS = 5
K = 20
MAX_CORR = 2.0
MAX_IT = 100


def status_kib(field):
    """A /proc/self/status field in KiB (Linux; 0 elsewhere)."""
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith(field):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def reset_peak_rss():
    """Resets VmHWM to the current RSS (Linux >= 4.0)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
    except OSError:
        pass


def errors(T, truth):
    d = np.linalg.inv(truth) @ T
    c = np.clip((np.trace(d[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return np.degrees(np.arccos(c)), np.linalg.norm(d[:3, 3]) * 1e3


def main():
    out_dir, sizes = sys.argv[1], [int(s) for s in sys.argv[2].split(",")]
    rot_eps, trans_eps = float(sys.argv[3]), float(sys.argv[4])
    truth = np.load(f"{out_dir}/truth.npy")
    voxel = float(os.environ["VOXEL"]) if os.environ.get("VOXEL") else None
    print("| points | threads | library method | prepare target ms | prepare source ms | register ms | iterations | rot err deg | trans err mm | peak MiB over input |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for n in sizes:
        tgt = np.load(f"{out_dir}/target_{n}.npy")[:, :3].copy()
        src = np.load(f"{out_dir}/source_{n}.npy")[:, :3].copy()
        for threads in (1, 2):
            for reg in ("ICP", "PLANE_ICP", "GICP"):
                tp, sp, rt = [], [], []
                reset_peak_rss()
                rss0 = status_kib("VmRSS:")
                for _ in range(REPS):
                    t0 = time.perf_counter()
                    t = small_gicp.PointCloud(tgt)
                    if voxel:
                        t = small_gicp.voxelgrid_sampling(t, voxel, num_threads=threads)
                    tree = small_gicp.KdTree(t, num_threads=threads)
                    if reg == "PLANE_ICP":
                        small_gicp.estimate_normals(t, tree, num_neighbors=K, num_threads=threads)
                    elif reg == "GICP":
                        small_gicp.estimate_covariances(t, tree, num_neighbors=K, num_threads=threads)
                    t1 = time.perf_counter()
                    s = small_gicp.PointCloud(src)
                    if voxel:
                        s = small_gicp.voxelgrid_sampling(s, voxel, num_threads=threads)
                    if reg == "GICP":
                        stree = small_gicp.KdTree(s, num_threads=threads)
                        small_gicp.estimate_covariances(s, stree, num_neighbors=K, num_threads=threads)
                    t2 = time.perf_counter()
                    r = small_gicp.align(t, s, tree, np.eye(4), registration_type=reg,
                                         max_correspondence_distance=MAX_CORR, num_threads=threads,
                                         max_iterations=MAX_IT, rotation_epsilon=rot_eps,
                                         translation_epsilon=trans_eps)
                    t3 = time.perf_counter()
                    tp.append((t1 - t0) * 1e3)
                    sp.append((t2 - t1) * 1e3)
                    rt.append((t3 - t2) * 1e3)
                peak = (status_kib("VmHWM:") - rss0) / 1024.0
                dr, dt = errors(r.T_target_source, truth)
                print(f"| {n} | {threads} | small_gicp {reg} | {np.median(tp):.1f} | {np.median(sp):.1f} | "
                      f"{np.median(rt):.1f} | {r.iterations} | {dr:.4f} | {dt:.2f} | {peak:.1f} |", flush=True)
        if o3d is None or os.environ.get("NO_O3D") or (n > 20000 and not os.environ.get("O3D_BIG")):
            continue
        for name in ("point", "plane", "gicp"):
            tp, rt = [], []
            reps = 1 if n > 20000 else 3
            reset_peak_rss()
            rss0 = status_kib("VmRSS:")
            for _ in range(reps):
                t0 = time.perf_counter()
                t = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(tgt))
                s = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
                if voxel:
                    t = t.voxel_down_sample(voxel)
                    s = s.voxel_down_sample(voxel)
                if name != "point":
                    t.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(K))
                if name == "gicp":
                    s.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(K))
                t1 = time.perf_counter()
                est = {
                    "point": o3d.pipelines.registration.TransformationEstimationPointToPoint(),
                    "plane": o3d.pipelines.registration.TransformationEstimationPointToPlane(),
                    "gicp": o3d.pipelines.registration.TransformationEstimationForGeneralizedICP(),
                }[name]
                crit = o3d.pipelines.registration.ICPConvergenceCriteria(1e-6, 1e-6, MAX_IT)
                fn = (o3d.pipelines.registration.registration_generalized_icp if name == "gicp"
                      else o3d.pipelines.registration.registration_icp)
                r = fn(s, t, MAX_CORR, np.eye(4), est, crit)
                t2 = time.perf_counter()
                tp.append((t1 - t0) * 1e3)
                rt.append((t2 - t1) * 1e3)
            peak = (status_kib("VmHWM:") - rss0) / 1024.0
            dr, dt = errors(np.asarray(r.transformation), truth)
            print(f"| {n} | 1 | open3d {name} | {np.median(tp):.1f} (both) | - | {np.median(rt):.1f} | - | "
                  f"{dr:.4f} | {dt:.2f} | {peak:.1f} |", flush=True)


if __name__ == "__main__":
    main()
