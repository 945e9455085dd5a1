//! Preprocessing of images for an embedding model, and top-K retrieval of
//! query descriptors against a gallery matrix.

use skyloc_nn::{Normalisation, Tensor};

use crate::{Error, Result};

/// 8-bit channel maximum: raw bytes are divided by it to get [0, 1].
const U8_MAX: f32 = 255.0;
/// RGB channels.
const RGB: usize = 3;

/// An RGB8 image, row-major, interleaved.
#[derive(Debug, Clone, Copy)]
pub struct RgbImage<'a> {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// `width * height * 3` bytes.
    pub data: &'a [u8],
}

/// Resizes the shorter side of `img` to `size` (bilinear, half-pixel
/// centres), centre-crops `size x size`, scales bytes to [0, 1] and applies
/// `norm` (`x = (v * scale - mean[c]) / std[c]`). Returns `[1, 3, size, size]`.
pub fn preprocess(img: &RgbImage<'_>, size: usize, norm: &Normalisation) -> Result<Tensor> {
    let bad = |reason: String| {
        Err(Error::Param {
            name: "image",
            reason,
        })
    };
    if img.width == 0 || img.height == 0 || size == 0 {
        return bad(format!(
            "{}x{} image to {size}: empty",
            img.width, img.height
        ));
    }
    if img.data.len() != img.width * img.height * RGB {
        return bad(format!(
            "{}x{} RGB image needs {} bytes, got {}",
            img.width,
            img.height,
            img.width * img.height * RGB,
            img.data.len()
        ));
    }
    if norm.mean.len() != RGB || norm.std.len() != RGB || norm.std.contains(&0.0) {
        return Err(Error::Param {
            name: "normalisation",
            reason: format!("need 3 means and 3 non-zero stds, got {norm:?}"),
        });
    }
    let short = img.width.min(img.height) as f64;
    let f = short / size as f64; // source pixels per output pixel
    let x0 = (img.width as f64 - size as f64 * f) / 2.0;
    let y0 = (img.height as f64 - size as f64 * f) / 2.0;
    let px = |x: usize, y: usize, c: usize| f64::from(img.data[(y * img.width + x) * RGB + c]);
    let mut out = vec![0.0f32; RGB * size * size];
    for oy in 0..size {
        let sy = (y0 + (oy as f64 + 0.5) * f - 0.5).clamp(0.0, (img.height - 1) as f64);
        let (ya, wy) = (sy.floor() as usize, sy - sy.floor());
        let yb = (ya + 1).min(img.height - 1);
        for ox in 0..size {
            let sx = (x0 + (ox as f64 + 0.5) * f - 0.5).clamp(0.0, (img.width - 1) as f64);
            let (xa, wx) = (sx.floor() as usize, sx - sx.floor());
            let xb = (xa + 1).min(img.width - 1);
            for c in 0..RGB {
                let v = (px(xa, ya, c) * (1.0 - wx) + px(xb, ya, c) * wx) * (1.0 - wy)
                    + (px(xa, yb, c) * (1.0 - wx) + px(xb, yb, c) * wx) * wy;
                let v = v as f32 / U8_MAX;
                out[(c * size + oy) * size + ox] = (v * norm.scale - norm.mean[c]) / norm.std[c];
            }
        }
    }
    Ok(Tensor::new(vec![1, RGB, size, size], out)?)
}

/// One retrieval hit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Gallery row.
    pub index: usize,
    /// Cosine similarity (dot product of L2-normalised descriptors).
    pub score: f32,
}

/// For every query row of `queries` `[Q, D]`, the `k` gallery rows of
/// `gallery` `[G, D]` with the highest dot product, best first (ties: lower
/// index first). Errors on an empty gallery, a dimension mismatch or `k = 0`.
pub fn top_k(queries: &Tensor, gallery: &Tensor, k: usize) -> Result<Vec<Vec<Hit>>> {
    let (q, d) = match queries.shape.as_slice() {
        &[q, d] => (q, d),
        s => {
            return Err(Error::Param {
                name: "queries",
                reason: format!("expected [Q, D] descriptors, got shape {s:?}"),
            });
        }
    };
    let (g, dg) = match gallery.shape.as_slice() {
        &[g, dg] => (g, dg),
        s => {
            return Err(Error::Param {
                name: "gallery",
                reason: format!("expected [G, D] descriptors, got shape {s:?}"),
            });
        }
    };
    if g == 0 {
        return Err(Error::Param {
            name: "gallery",
            reason: "the gallery has no tiles".into(),
        });
    }
    if d != dg {
        return Err(Error::Param {
            name: "gallery",
            reason: format!(
                "descriptor dimension {dg}, the queries have {d} (descriptors of another model?)"
            ),
        });
    }
    if k == 0 {
        return Err(Error::Param {
            name: "k",
            reason: "must be at least 1".into(),
        });
    }
    let k = k.min(g);
    let mut all = Vec::with_capacity(q);
    for qi in 0..q {
        let qr = &queries.data[qi * d..(qi + 1) * d];
        let mut hits: Vec<Hit> = (0..g)
            .map(|gi| {
                let gr = &gallery.data[gi * d..(gi + 1) * d];
                let s: f64 = qr
                    .iter()
                    .zip(gr)
                    .map(|(a, b)| f64::from(*a) * f64::from(*b))
                    .sum();
                Hit {
                    index: gi,
                    score: s as f32,
                }
            })
            .collect();
        hits.sort_by(|a, b| b.score.total_cmp(&a.score).then(a.index.cmp(&b.index)));
        hits.truncate(k);
        all.push(hits);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn top_k_orders_and_checks_inputs() {
        let g = Tensor::new(vec![3, 2], vec![1.0, 0.0, 0.0, 1.0, 0.6, 0.8]).unwrap();
        let q = Tensor::new(vec![1, 2], vec![0.0, 1.0]).unwrap();
        let r = top_k(&q, &g, 2).unwrap();
        assert_eq!(r[0][0].index, 1);
        assert_eq!(r[0][1].index, 2);
        assert!((r[0][1].score - 0.8).abs() < 1e-6);
        assert_eq!(top_k(&q, &g, 10).unwrap()[0].len(), 3);
        let empty = Tensor::new(vec![0, 2], vec![]).unwrap();
        assert!(
            top_k(&q, &empty, 1)
                .unwrap_err()
                .to_string()
                .contains("no tiles")
        );
        let g3 = Tensor::new(vec![1, 3], vec![1.0; 3]).unwrap();
        assert!(
            top_k(&q, &g3, 1)
                .unwrap_err()
                .to_string()
                .contains("dimension")
        );
        assert!(top_k(&q, &g, 0).is_err());
    }

    #[test]
    fn preprocess_crops_the_centre_and_normalises() {
        // 4x2 image: left half black, centre columns 1..3 white, right black.
        let (w, h) = (4, 2);
        let mut data = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 1..3 {
                for c in 0..3 {
                    data[(y * w + x) * 3 + c] = 255;
                }
            }
        }
        let img = RgbImage {
            width: w,
            height: h,
            data: &data,
        };
        let norm = Normalisation {
            scale: 1.0,
            mean: vec![0.5; 3],
            std: vec![0.5; 3],
        };
        let t = preprocess(&img, 2, &norm).unwrap();
        assert_eq!(t.shape, vec![1, 3, 2, 2]);
        assert!(
            t.data.iter().all(|v| (v - 1.0).abs() < 1e-6),
            "{:?}",
            t.data
        );
        let bad = RgbImage {
            width: 3,
            height: 3,
            data: &data,
        };
        assert!(
            preprocess(&bad, 2, &norm)
                .unwrap_err()
                .to_string()
                .contains("bytes")
        );
    }
}
