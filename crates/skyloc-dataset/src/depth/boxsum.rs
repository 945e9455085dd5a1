//! Window sums over row-major `width x height` grids with zero borders.
//!
//! - [`box_sum2_streamed`]: the `(2h+1)^2` box sum of two channels in
//!   `O(W*H)` whatever `h`, by separable prefix sums (rows, then columns)
//!   in `f64`, streamed row by row through a ring of `2h + 2` column-prefix
//!   rows (what `splat` uses); `box_sum2` (tests only) is the same
//!   arithmetic over whole-grid buffers, and the tests check the two agree
//!   bit for bit.
//! - [`box_sum_ordered`]: the same sum by explicit shifted additions, in
//!   the order of the numpy reference (`dx` ascending along rows, then `dy`
//!   ascending along columns), bit-identical to it; `O(W*H*h)`.
//! - [`correlate_ordered`]: a general `(2h+1)^2` weighted window sum in the
//!   reference order (`dy` outer, `dx` inner, ascending), bit-identical to
//!   the numpy reference's shifted multiply-adds.

use rayon::prelude::*;

/// Rows per parallel task (fixed, so results never depend on threads).
#[cfg(test)]
const ROWS_PER_TASK: usize = 16;

/// Box sums of half-width `h` (window `(2h+1) x (2h+1)`, zero outside) of
/// two interleaved channels at once; `data.len()` must be `width * height`.
///
/// One serial pass builds, row by row, the row prefix sums `P` and from
/// them the column prefix sums `C` of the horizontal window sums
/// (`C[r+1] = C[r] + P[c+h+1] - P[c-h]`, vectorised over columns); a
/// parallel pass takes `C[r+h+1] - C[r-h]`. Cost `O(W*H)` for every `h`.
/// A window holding only zeros gives exactly 0 (prefix differences over a
/// run of zeros cancel exactly), so "sum > 0" is an exact support test for
/// non-negative data.
#[cfg(test)]
pub(crate) fn box_sum2(data: &[[f64; 2]], width: usize, height: usize, h: usize) -> Vec<[f64; 2]> {
    debug_assert_eq!(data.len(), width * height);
    if width == 0 || height == 0 || data.len() != width * height {
        return Vec::new();
    }
    let mut col = vec![[0.0f64; 2]; (height + 1) * width];
    let mut prefix = vec![[0.0f64; 2]; width + 1];
    for (r, row) in data.chunks_exact(width).enumerate() {
        let mut acc = [0.0f64; 2];
        for (p, v) in prefix[1..].iter_mut().zip(row) {
            acc = [acc[0] + v[0], acc[1] + v[1]];
            *p = acc;
        }
        let (done, rest) = col.split_at_mut((r + 1) * width);
        let prev = &done[r * width..];
        let cur = &mut rest[..width];
        for (c, (o, p)) in cur.iter_mut().zip(prev).enumerate() {
            let hi = prefix[(c + h + 1).min(width)];
            let lo = prefix[c.saturating_sub(h)];
            *o = [p[0] + (hi[0] - lo[0]), p[1] + (hi[1] - lo[1])];
        }
    }
    let mut out = vec![[0.0f64; 2]; data.len()];
    out.par_chunks_mut(width * ROWS_PER_TASK)
        .enumerate()
        .for_each(|(task, block)| {
            for (j, row) in block.chunks_mut(width).enumerate() {
                let r = task * ROWS_PER_TASK + j;
                let hi = (r + h + 1).min(height);
                let lo = r.saturating_sub(h);
                let top = &col[lo * width..(lo + 1) * width];
                let bottom = &col[hi * width..(hi + 1) * width];
                for ((o, b), t) in row.iter_mut().zip(bottom).zip(top) {
                    *o = [b[0] - t[0], b[1] - t[1]];
                }
            }
        });
    out
}

/// [`box_sum2`] streamed row by row, with the same arithmetic (so the same
/// bits) but without any `W x H` buffer: `fill_row(r, row)` supplies input
/// row `r`, and `emit_row(r, sums)` receives output row `r`, in order. Only
/// the `2h + 2` column-prefix rows a window spans are kept (a ring), so the
/// memory is `O(W * h)` and the pass stays in cache. Serial.
pub(crate) fn box_sum2_streamed(
    width: usize,
    height: usize,
    h: usize,
    mut fill_row: impl FnMut(usize, &mut [[f64; 2]]),
    mut emit_row: impl FnMut(usize, &[[f64; 2]]),
) {
    if width == 0 || height == 0 {
        return;
    }
    let ring = 2 * h + 2;
    // col[(i % ring) * width + c] = C[i][c], C[0] = 0.
    let mut col = vec![[0.0f64; 2]; ring * width];
    // The row prefix sums P padded on both sides: ext[j] = P[clamp(j - h,
    // 0, W)], so that the horizontal window sum of column c is
    // ext[c + 2h + 1] - ext[c] = P[min(c + h + 1, W)] - P[max(c - h, 0)]
    // (the same two numbers as an index clamp per column, but as two
    // shifted slices, which vectorise).
    let mut ext = vec![[0.0f64; 2]; width + 2 * h + 1];
    let mut row = vec![[0.0f64; 2]; width];
    let mut out = vec![[0.0f64; 2]; width];
    let mut next_out = 0;
    for r in 0..height {
        fill_row(r, &mut row);
        let mut acc = [0.0f64; 2];
        for (p, v) in ext[h + 1..=h + width].iter_mut().zip(&row) {
            acc = [acc[0] + v[0], acc[1] + v[1]];
            *p = acc;
        }
        ext[h + width + 1..].fill(acc);
        let (prev, cur) = ((r % ring) * width, ((r + 1) % ring) * width);
        // prev and cur are distinct rows of the ring (ring >= 2).
        let (a, b) = col.split_at_mut(prev.max(cur));
        let (prev_row, cur_row) = if prev < cur {
            (&a[prev..prev + width], &mut b[..width])
        } else {
            let (lo, hi) = (&mut a[cur..cur + width], &b[..width]);
            (hi, lo)
        };
        for (((o, p), hi), lo) in cur_row
            .iter_mut()
            .zip(prev_row)
            .zip(&ext[2 * h + 1..])
            .zip(&ext[..width])
        {
            *o = [p[0] + (hi[0] - lo[0]), p[1] + (hi[1] - lo[1])];
        }
        // Output row o needs C[min(o + h + 1, H)] (now available) and
        // C[o - h] (still in the ring).
        let i = r + 1;
        let last = if i == height {
            height
        } else {
            i.saturating_sub(h)
        };
        while next_out < last {
            let o = next_out;
            let top = ((o + h + 1).min(height) % ring) * width;
            let bot = (o.saturating_sub(h) % ring) * width;
            for ((v, b), t) in out
                .iter_mut()
                .zip(&col[top..top + width])
                .zip(&col[bot..bot + width])
            {
                *v = [b[0] - t[0], b[1] - t[1]];
            }
            emit_row(o, &out);
            next_out += 1;
        }
    }
}

/// Box sum by shifted additions in the numpy reference's order.
pub(crate) fn box_sum_ordered(data: &[f64], width: usize, height: usize, h: usize) -> Vec<f64> {
    if width == 0 || height == 0 {
        return Vec::new();
    }
    let mut tmp = vec![0.0; data.len()];
    tmp.par_chunks_mut(width)
        .zip(data.par_chunks(width))
        .for_each(|(out, row)| {
            for (c, o) in out.iter_mut().enumerate() {
                let window = &row[c.saturating_sub(h)..(c + h + 1).min(width)];
                *o = window.iter().fold(0.0, |acc, &v| acc + v);
            }
        });
    let mut out = vec![0.0; data.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(r, row)| {
        let lo = r.saturating_sub(h);
        let hi = (r + h + 1).min(height);
        for (c, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for rr in lo..hi {
                acc += tmp[rr * width + c];
            }
            *o = acc;
        }
    });
    out
}

/// Weighted window sum `out[r][c] = sum_{dy,dx} data[r+dy][c+dx] *
/// kernel[dy+h][dx+h]` (zero outside), `dy` outer and `dx` inner, both
/// ascending, one accumulator: the numpy reference's order. Zero samples
/// are skipped (adding `0 * w` does not change the sum).
pub(crate) fn correlate_ordered(
    data: &[f64],
    width: usize,
    height: usize,
    kernel: &[f64],
    h: usize,
) -> Vec<f64> {
    let k = 2 * h + 1;
    debug_assert_eq!(kernel.len(), k * k);
    if width == 0 || height == 0 {
        return Vec::new();
    }
    let mut out = vec![0.0; data.len()];
    out.par_chunks_mut(width).enumerate().for_each(|(r, row)| {
        for (c, o) in row.iter_mut().enumerate() {
            let mut acc = 0.0;
            for ky in 0..k {
                let rr = (r + ky) as isize - h as isize;
                if rr < 0 || rr >= height as isize {
                    continue;
                }
                let src = &data[rr as usize * width..(rr as usize + 1) * width];
                let krow = &kernel[ky * k..(ky + 1) * k];
                for (kx, &w) in krow.iter().enumerate() {
                    let cc = (c + kx) as isize - h as isize;
                    if cc < 0 || cc >= width as isize {
                        continue;
                    }
                    let v = src[cc as usize];
                    if v != 0.0 {
                        acc += v * w;
                    }
                }
            }
            *o = acc;
        }
    });
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn naive(data: &[f64], w: usize, hgt: usize, h: usize) -> Vec<f64> {
        let h = h as isize;
        let mut out = vec![0.0; data.len()];
        for r in 0..hgt as isize {
            for c in 0..w as isize {
                let mut s = 0.0;
                for dy in -h..=h {
                    for dx in -h..=h {
                        let (rr, cc) = (r + dy, c + dx);
                        if rr >= 0 && rr < hgt as isize && cc >= 0 && cc < w as isize {
                            s += data[(rr * w as isize + cc) as usize];
                        }
                    }
                }
                out[(r * w as isize + c) as usize] = s;
            }
        }
        out
    }

    fn sparse(w: usize, h: usize) -> Vec<f64> {
        let mut state = 12345u64;
        (0..w * h)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                if u < 0.3 { u * 1.0e6 + 1234.5 } else { 0.0 }
            })
            .collect()
    }

    #[test]
    fn streamed_box_equals_box_sum2_bit_for_bit() {
        for (w, hgt) in [(37, 23), (5, 40), (1, 1), (64, 3), (3, 64)] {
            let d = sparse(w, hgt);
            let pairs: Vec<[f64; 2]> = d
                .iter()
                .map(|&v| [v * 1.7, f64::from(u8::from(v != 0.0))])
                .collect();
            for h in [0, 1, 2, 5, 20, 50] {
                let a = box_sum2(&pairs, w, hgt, h);
                let mut b = Vec::new();
                let mut rows = Vec::new();
                box_sum2_streamed(
                    w,
                    hgt,
                    h,
                    |r, row| row.copy_from_slice(&pairs[r * w..(r + 1) * w]),
                    |r, out| {
                        rows.push(r);
                        b.extend_from_slice(out);
                    },
                );
                assert_eq!(rows, (0..hgt).collect::<Vec<_>>(), "{w}x{hgt} h={h}");
                assert_eq!(a, b, "{w}x{hgt} h={h}");
            }
        }
    }

    #[test]
    fn prefix_box_equals_naive_box() {
        for (w, hgt) in [(37, 23), (5, 40), (1, 1), (64, 3)] {
            let d = sparse(w, hgt);
            for h in [0, 1, 2, 5, 20, 50] {
                let pairs: Vec<[f64; 2]> = d
                    .iter()
                    .map(|&v| [v, f64::from(u8::from(v != 0.0))])
                    .collect();
                let a = box_sum2(&pairs, w, hgt, h);
                let b = naive(&d, w, hgt, h);
                let ones: Vec<f64> = pairs.iter().map(|p| p[1]).collect();
                let cn = naive(&ones, w, hgt, h);
                let o = box_sum_ordered(&d, w, hgt, h);
                for (((x, y), z), c) in a.iter().zip(&b).zip(&o).zip(&cn) {
                    let tol = 1e-9 * y.abs().max(1.0);
                    assert!((x[0] - y).abs() <= tol, "{w}x{hgt} h={h}: {x:?} vs {y}");
                    assert!((z - y).abs() <= tol);
                    // Exact zero where the window is empty.
                    assert_eq!(x[1] == 0.0, *c == 0.0);
                    assert_eq!(x[0] == 0.0, *y == 0.0);
                }
            }
        }
    }

    #[test]
    fn ordered_correlation_matches_naive() {
        let (w, hgt, h) = (19, 11, 2);
        let d = sparse(w, hgt);
        let k: Vec<f64> = (0..25).map(|i| f64::from(i) + 0.5).collect();
        let out = correlate_ordered(&d, w, hgt, &k, h);
        for r in 0..hgt as isize {
            for c in 0..w as isize {
                let mut s = 0.0;
                for dy in -2..=2isize {
                    for dx in -2..=2isize {
                        let (rr, cc) = (r + dy, c + dx);
                        if rr >= 0 && rr < hgt as isize && cc >= 0 && cc < w as isize {
                            s += d[(rr * w as isize + cc) as usize]
                                * k[((dy + 2) * 5 + dx + 2) as usize];
                        }
                    }
                }
                let o = out[(r * w as isize + c) as usize];
                assert!((o - s).abs() <= 1e-9 * s.abs().max(1.0));
            }
        }
    }
}
