//! Criterion benchmarks of the point-cloud parsers on in-memory buffers
//! (no disk I/O): binary and ASCII PLY, binary PCD, XYZ text.
//! `cargo xtask bench io` compares whole-file reads with Open3D and laspy.
#![allow(clippy::unwrap_used, clippy::expect_used)] // benchmark code

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use skyloc_core::pointcloud::PointCloud;
use skyloc_io::pointcloud::{PcdEncoding, PlyEncoding, Precision, pcd, ply, xyz};
use std::hint::black_box;

/// Points in the benchmark cloud.
const POINTS: usize = 1_000_000;

fn cloud(n: usize) -> PointCloud {
    // A deterministic low-discrepancy pattern (no RNG dependency).
    let golden = 0.618_033_988_749_895_f64;
    let positions = (0..n)
        .map(|i| {
            let f = i as f64;
            [
                (f * golden).fract() * 1000.0,
                (f * golden * golden).fract() * 1000.0,
                (f * 0.001).sin() * 10.0,
            ]
        })
        .collect();
    let colors = (0..n)
        .map(|i| [(i % 256) as u16 * 257, 128 * 257, 64 * 257])
        .collect();
    PointCloud {
        positions,
        colors: Some(colors),
        ..PointCloud::default()
    }
}

fn bench_parsers(c: &mut Criterion) {
    let cloud = cloud(POINTS);
    let mut group = c.benchmark_group("parse");
    group.throughput(Throughput::Elements(POINTS as u64));
    group.sample_size(10);

    let mut buf = Vec::new();
    ply::write(
        &mut buf,
        &cloud,
        PlyEncoding::BinaryLittleEndian,
        Precision::F32,
    )
    .unwrap();
    group.bench_function("ply_binary_le_f32_rgb", |b| {
        b.iter(|| ply::read_bytes(black_box(&buf)).unwrap())
    });

    let mut buf = Vec::new();
    ply::write(&mut buf, &cloud, PlyEncoding::Ascii, Precision::F32).unwrap();
    group.bench_function("ply_ascii_f32_rgb", |b| {
        b.iter(|| ply::read_bytes(black_box(&buf)).unwrap())
    });

    let mut buf = Vec::new();
    pcd::write(&mut buf, &cloud, PcdEncoding::Binary, Precision::F32).unwrap();
    group.bench_function("pcd_binary_f32_rgb", |b| {
        b.iter(|| pcd::read_bytes(black_box(&buf)).unwrap())
    });

    let mut buf = Vec::new();
    xyz::write(&mut buf, &cloud, Precision::F64, ' ').unwrap();
    group.bench_function("xyz_text_f64_rgb", |b| {
        b.iter(|| xyz::read_bytes(black_box(&buf)).unwrap())
    });
    group.finish();
}

criterion_group!(benches, bench_parsers);
criterion_main!(benches);
