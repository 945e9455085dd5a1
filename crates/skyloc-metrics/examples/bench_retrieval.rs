//! Times the streaming retrieval evaluation and the GEMM peak.
//!
//! `cargo run --release -p skyloc-metrics --example bench_retrieval -- [Q G D] [--write-npy DIR]
//! [--threads 1,2] [--query-block N] [--gallery-block N]`
//!
//! Synthetic problem (deterministic): unit gallery descriptors; each query
//! is a noisy copy of one gallery item; positives = that item plus two
//! random items (which rank mid-list, the pessimistic case for the
//! positive-rank band; `--extra-positives N` changes the two).
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Instant;

use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use skyloc_metrics::retrieval::{
    Descriptors, EngineOptions, RetrievalConfig, evaluate, io::write_npy_f32, rank_descriptors,
};

struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 11
    }
    fn uniform(&mut self) -> f32 {
        (self.next() as f64 / (1u64 << 53) as f64) as f32 - 0.5
    }
}

/// Side of the square GEMM used as the peak reference.
const SQUARE: usize = 4096;

fn gemm_gflops(m: usize, n: usize, k: usize, par: Par, reps: usize) -> f64 {
    let a = Mat::<f32>::from_fn(m, k, |i, j| ((i * 7 + j * 3) % 13) as f32 * 0.01);
    let b = Mat::<f32>::from_fn(k, n, |i, j| ((i * 5 + j * 11) % 17) as f32 * 0.01);
    let mut c = Mat::<f32>::zeros(m, n);
    matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, par);
    let t = Instant::now();
    for _ in 0..reps {
        matmul(c.as_mut(), Accum::Replace, a.as_ref(), b.as_ref(), 1.0, par);
    }
    2.0 * (m * n * k * reps) as f64 / t.elapsed().as_secs_f64() / 1e9
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let nums: Vec<usize> = args
        .iter()
        .take_while(|a| !a.starts_with("--"))
        .map(|a| a.parse().unwrap())
        .collect();
    let (nq, ng, dim) = match nums.as_slice() {
        [q, g, d] => (*q, *g, *d),
        _ => (10_000, 100_000, 512),
    };
    let write_dir = args
        .iter()
        .position(|a| a == "--write-npy")
        .and_then(|i| args.get(i + 1))
        .cloned();
    let threads: Vec<usize> = args
        .iter()
        .position(|a| a == "--threads")
        .and_then(|i| args.get(i + 1))
        .map(|s| s.split(',').map(|t| t.parse().unwrap()).collect())
        .unwrap_or_else(|| vec![1, 2]);

    let t = Instant::now();
    let mut r = Lcg(42);
    let mut g = Descriptors::new((0..ng * dim).map(|_| r.uniform()).collect(), ng, dim).unwrap();
    g.l2_normalize();
    let mut src = Vec::with_capacity(nq);
    let mut qd = Vec::with_capacity(nq * dim);
    for _ in 0..nq {
        let s = (r.next() % ng as u64) as usize;
        src.push(s);
        for v in g.row(s).unwrap() {
            qd.push(v + 0.08 * r.uniform());
        }
    }
    let mut q = Descriptors::new(qd, nq, dim).unwrap();
    q.l2_normalize();
    let extra: usize = args
        .iter()
        .position(|a| a == "--extra-positives")
        .and_then(|i| args.get(i + 1))
        .map_or(2, |s| s.parse().unwrap());
    let positives: Vec<Vec<usize>> = src
        .iter()
        .map(|&s| {
            let mut p = vec![s];
            p.extend((0..extra).map(|_| (r.next() % ng as u64) as usize));
            p
        })
        .collect();
    println!(
        "data: {nq} queries x {ng} gallery x {dim}-D generated in {:.2} s",
        t.elapsed().as_secs_f64()
    );
    if let Some(dir) = write_dir {
        let dir = std::path::Path::new(&dir);
        write_npy_f32(&dir.join("q.npy"), nq, dim, q.as_slice()).unwrap();
        write_npy_f32(&dir.join("g.npy"), ng, dim, g.as_slice()).unwrap();
        let pos: String = positives
            .iter()
            .map(|p| {
                p.iter()
                    .map(|v| v.to_string())
                    .collect::<Vec<_>>()
                    .join(" ")
                    + "\n"
            })
            .collect();
        std::fs::write(dir.join("positives.txt"), pos).unwrap();
        println!("wrote q.npy, g.npy, positives.txt to {}", dir.display());
    }

    let flag = |name: &str| {
        args.iter()
            .position(|a| a == name)
            .and_then(|i| args.get(i + 1))
            .map(|v| v.parse::<usize>().unwrap())
    };
    let mut opts = EngineOptions::default();
    if let Some(b) = flag("--query-block") {
        opts.query_block = b;
    }
    if let Some(b) = flag("--gallery-block") {
        opts.gallery_block = b;
    }
    // The machine's best f32 GEMM per thread count: the larger of a big
    // square product and the engine's block shape (1 thread), and the big
    // product on 2 threads.
    let block = gemm_gflops(opts.gallery_block, opts.query_block, dim, Par::Seq, 20);
    let square1 = gemm_gflops(SQUARE, SQUARE, dim, Par::Seq, 3);
    let square2 = gemm_gflops(SQUARE, SQUARE, dim, Par::rayon(2), 5);
    println!(
        "GEMM block {} x {} x {dim} (gallery x query), 1 thread: {block:.1} GFLOP/s",
        opts.gallery_block, opts.query_block,
    );
    println!(
        "GEMM {SQUARE} x {SQUARE} x {dim}: 1 thread {square1:.1}, 2 threads {square2:.1} GFLOP/s"
    );
    let peak = |threads: usize| {
        if threads <= 1 {
            block.max(square1)
        } else {
            square2.max(block.max(square1))
        }
    };
    let flop = 2.0 * (nq * ng * dim) as f64;
    let mut first = None;
    for th in threads {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(th)
            .build()
            .unwrap();
        let t = Instant::now();
        let out = pool
            .install(|| rank_descriptors(&q, &g, &positives, &opts))
            .unwrap();
        let rank_s = t.elapsed().as_secs_f64();
        let t = Instant::now();
        let m = evaluate(&out, None, ng, None, &RetrievalConfig::default()).unwrap();
        let eval_s = t.elapsed().as_secs_f64();
        let eff = flop / rank_s / 1e9;
        println!(
            "threads {th}: streaming rank {rank_s:.2} s ({eff:.1} GFLOP/s effective, {:.0} % of the {th}-thread GEMM peak {:.1}), metrics {eval_s:.3} s; R@1 {:.2} R@10 {:.2} AP {:.2}",
            100.0 * eff / peak(th),
            peak(th),
            m.recall[0].value,
            m.recall[2].value,
            m.ap_sklearn
        );
        match &first {
            None => first = Some(out),
            Some(f) => assert_eq!(f, &out, "thread count changed the result"),
        }
    }
}
