//! Seeded synthetic scenes for tests and benchmarks: a room (floor and
//! four walls, 10 m x 8 m x 3 m) with boxes and a cylinder, sampled
//! uniformly by area, with Gaussian noise.
//!
//! Two calls with different seeds give *independent samplings of the same
//! surfaces*, the realistic case for registration (no exact point
//! correspondences).

use crate::rng::SplitMix64;
use skyloc_core::pose::Sim3;

/// A planar rectangle `o + a u + b v`, `a, b` in `[0, 1]`.
#[derive(Debug, Clone, Copy)]
struct Rect {
    o: [f64; 3],
    u: [f64; 3],
    v: [f64; 3],
}

impl Rect {
    fn area(&self) -> f64 {
        let c = [
            self.u[1] * self.v[2] - self.u[2] * self.v[1],
            self.u[2] * self.v[0] - self.u[0] * self.v[2],
            self.u[0] * self.v[1] - self.u[1] * self.v[0],
        ];
        (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt()
    }
}

/// Room edge lengths (x, y, z).
const ROOM: [f64; 3] = [10.0, 8.0, 3.0];

/// Boxes: (min corner, size).
const BOXES: [([f64; 3], [f64; 3]); 3] = [
    ([1.5, 1.0, 0.0], [1.2, 0.8, 1.0]),
    ([6.0, 2.0, 0.0], [0.6, 1.6, 1.6]),
    ([3.0, 5.5, 0.0], [2.0, 1.0, 0.5]),
];

/// Cylinder: centre (x, y), radius, height.
const CYLINDER: ([f64; 2], f64, f64) = ([7.5, 5.5], 0.4, 2.2);

fn surfaces() -> Vec<Rect> {
    let [lx, ly, lz] = ROOM;
    let mut s = vec![
        Rect {
            o: [0.0, 0.0, 0.0],
            u: [lx, 0.0, 0.0],
            v: [0.0, ly, 0.0],
        },
        Rect {
            o: [0.0, 0.0, 0.0],
            u: [lx, 0.0, 0.0],
            v: [0.0, 0.0, lz],
        },
        Rect {
            o: [0.0, ly, 0.0],
            u: [lx, 0.0, 0.0],
            v: [0.0, 0.0, lz],
        },
        Rect {
            o: [0.0, 0.0, 0.0],
            u: [0.0, ly, 0.0],
            v: [0.0, 0.0, lz],
        },
        Rect {
            o: [lx, 0.0, 0.0],
            u: [0.0, ly, 0.0],
            v: [0.0, 0.0, lz],
        },
    ];
    for (m, d) in BOXES {
        let [x, y, z] = m;
        let [a, b, c] = d;
        s.push(Rect {
            o: [x, y, z + c],
            u: [a, 0.0, 0.0],
            v: [0.0, b, 0.0],
        });
        s.push(Rect {
            o: [x, y, z],
            u: [a, 0.0, 0.0],
            v: [0.0, 0.0, c],
        });
        s.push(Rect {
            o: [x, y + b, z],
            u: [a, 0.0, 0.0],
            v: [0.0, 0.0, c],
        });
        s.push(Rect {
            o: [x, y, z],
            u: [0.0, b, 0.0],
            v: [0.0, 0.0, c],
        });
        s.push(Rect {
            o: [x + a, y, z],
            u: [0.0, b, 0.0],
            v: [0.0, 0.0, c],
        });
    }
    s
}

/// `n` points of the scene with isotropic Gaussian noise of standard
/// deviation `noise` (metres), from generator seed `seed`.
pub fn scene(n: usize, noise: f64, seed: u64) -> Vec<[f64; 3]> {
    let rects = surfaces();
    let (cxy, cr, ch) = CYLINDER;
    let cyl_area = std::f64::consts::TAU * cr * ch;
    let mut cum = Vec::with_capacity(rects.len() + 1);
    let mut total = 0.0;
    for r in &rects {
        total += r.area();
        cum.push(total);
    }
    total += cyl_area;
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|_| {
            let pick = rng.uniform() * total;
            let (a, b) = (rng.uniform(), rng.uniform());
            let p = match cum
                .iter()
                .position(|&c| pick < c)
                .and_then(|i| rects.get(i))
            {
                Some(r) => [
                    r.o[0] + a * r.u[0] + b * r.v[0],
                    r.o[1] + a * r.u[1] + b * r.v[1],
                    r.o[2] + a * r.u[2] + b * r.v[2],
                ],
                None => {
                    let th = a * std::f64::consts::TAU;
                    [cxy[0] + cr * th.cos(), cxy[1] + cr * th.sin(), b * ch]
                }
            };
            [
                p[0] + noise * rng.normal(),
                p[1] + noise * rng.normal(),
                p[2] + noise * rng.normal(),
            ]
        })
        .collect()
}

/// `points` mapped by `t`.
pub fn transform_points(points: &[[f64; 3]], t: &Sim3) -> Vec<[f64; 3]> {
    points.iter().map(|p| t.transform_point(*p)).collect()
}

/// Rotation error (degrees) and translation error between two transforms,
/// measured as `a⁻¹ b` (translation in `a`'s target units), and relative
/// scale error `|s_b / s_a - 1|`.
pub fn transform_error(a: &Sim3, b: &Sim3) -> (f64, f64, f64) {
    let d = a.inverse().compose(b);
    let t = d.translation();
    (
        d.rotation().angle().to_degrees(),
        (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt() * a.scale(),
        (b.scale() / a.scale() - 1.0).abs(),
    )
}
