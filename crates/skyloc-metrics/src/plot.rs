//! Line plots for evaluation reports (recall@K, accuracy vs distance,
//! error CDFs), as a self-contained SVG 1.1 document ([`LinePlot::to_svg`])
//! or an RGB raster in the same layout ([`LinePlot::to_rgb`], for PNG files:
//! anti-aliased lines, text in the public-domain 8x8 bitmap font of the
//! `font8x8` crate, so no system font is needed). Both are deterministic.

use std::fmt::Write as _;

/// Plot width in SVG user units.
const WIDTH: f64 = 640.0;
/// Plot height in SVG user units.
const HEIGHT: f64 = 420.0;
/// Left margin (room for y tick labels).
const MARGIN_LEFT: f64 = 64.0;
/// Right margin (room for the legend).
const MARGIN_RIGHT: f64 = 150.0;
/// Top margin (room for the title).
const MARGIN_TOP: f64 = 36.0;
/// Bottom margin (room for x tick labels and label).
const MARGIN_BOTTOM: f64 = 52.0;
/// Radius of a lone point of a series (between two non-finite points),
/// SVG units: the stroke width's disc.
const LONE_POINT_RADIUS: f64 = 1.0;
/// Number of tick intervals per axis.
const TICKS: usize = 5;
/// Series colours, cycled.
const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// One named series of (x, y) points, drawn as a polyline in x order given;
/// a non-finite point breaks the line (a lone point between breaks is a dot).
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points; non-finite points are not drawn and break the line.
    pub points: Vec<[f64; 2]>,
}

/// A line plot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinePlot {
    /// Title.
    pub title: String,
    /// X axis label.
    pub x_label: String,
    /// Y axis label.
    pub y_label: String,
    /// Fixed y range (else from the data).
    pub y_range: Option<[f64; 2]>,
    /// Draw a step function (for CDFs) instead of straight segments.
    pub steps: bool,
    /// The series.
    pub series: Vec<Series>,
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn tick_label(v: f64) -> String {
    if v == 0.0 || (v.abs() >= 0.01 && v.abs() < 1e5) {
        let s = format!("{v:.2}");
        let s = s.trim_end_matches('0').trim_end_matches('.');
        if s == "-0" { "0".into() } else { s.to_string() }
    } else {
        format!("{v:.1e}")
    }
}

fn range(vals: impl Iterator<Item = f64>) -> [f64; 2] {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for v in vals.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if !lo.is_finite() {
        return [0.0, 1.0];
    }
    if hi - lo <= f64::EPSILON * hi.abs().max(1.0) {
        return [lo - 0.5, hi + 0.5];
    }
    [lo, hi]
}

/// Data ranges and plot-area size shared by the SVG and raster outputs.
struct Frame {
    xs: [f64; 2],
    ys: [f64; 2],
    pw: f64,
    ph: f64,
}

impl Frame {
    fn sx(&self, x: f64) -> f64 {
        MARGIN_LEFT + (x - self.xs[0]) / (self.xs[1] - self.xs[0]) * self.pw
    }

    fn sy(&self, y: f64) -> f64 {
        MARGIN_TOP + self.ph - (y - self.ys[0]) / (self.ys[1] - self.ys[0]) * self.ph
    }
}

fn finite_point(p: &&[f64; 2]) -> bool {
    p[0].is_finite() && p[1].is_finite()
}

impl LinePlot {
    fn frame(&self) -> Frame {
        let xs = range(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().filter(finite_point).map(|p| p[0])),
        );
        let ys = self.y_range.unwrap_or_else(|| {
            range(
                self.series
                    .iter()
                    .flat_map(|s| s.points.iter().filter(finite_point).map(|p| p[1])),
            )
        });
        Frame {
            xs,
            ys,
            pw: WIDTH - MARGIN_LEFT - MARGIN_RIGHT,
            ph: HEIGHT - MARGIN_TOP - MARGIN_BOTTOM,
        }
    }

    /// A series' vertices in plot units (steps expanded, y clamped), as
    /// runs of consecutive finite points: a non-finite point (e.g. a frame
    /// without an estimate) breaks the line instead of being bridged.
    fn runs(&self, f: &Frame, series: &Series) -> Vec<Vec<[f64; 2]>> {
        let mut runs = Vec::new();
        let mut pts: Vec<[f64; 2]> = Vec::new();
        let mut prev_y: Option<f64> = None;
        for p in &series.points {
            if !finite_point(&p) {
                if !pts.is_empty() {
                    runs.push(std::mem::take(&mut pts));
                }
                prev_y = None;
                continue;
            }
            let (x, y) = (f.sx(p[0]), f.sy(p[1].clamp(f.ys[0], f.ys[1])));
            if self.steps
                && let Some(py) = prev_y
            {
                pts.push([x, py]);
            }
            pts.push([x, y]);
            prev_y = Some(y);
        }
        if !pts.is_empty() {
            runs.push(pts);
        }
        runs
    }

    /// The plot as an RGB raster of `(640 x 420) * scale` pixels (the SVG
    /// layout; `scale` 2 gives 1280 x 840 with 16-pixel text). `scale` 0 is
    /// taken as 1.
    pub fn to_rgb(&self, scale: u32) -> RgbRaster {
        let k = f64::from(scale.max(1));
        let (w, h) = ((WIDTH * k) as usize, (HEIGHT * k) as usize);
        let mut c = Canvas::new(w, h, k);
        let f = self.frame();
        let text = 12.0;
        c.text(
            &self.title,
            MARGIN_LEFT + f.pw / 2.0,
            22.0,
            14.0,
            Anchor::Middle,
            false,
        );
        for i in 0..=TICKS {
            let t = i as f64 / TICKS as f64;
            let xv = f.xs[0] + t * (f.xs[1] - f.xs[0]);
            let yv = f.ys[0] + t * (f.ys[1] - f.ys[0]);
            let (x, y) = (f.sx(xv), f.sy(yv));
            c.vline(x, MARGIN_TOP, MARGIN_TOP + f.ph, GRID_RGB);
            c.hline(MARGIN_LEFT, MARGIN_LEFT + f.pw, y, GRID_RGB);
            c.text(
                &tick_label(xv),
                x,
                MARGIN_TOP + f.ph + 18.0,
                text,
                Anchor::Middle,
                false,
            );
            c.text(
                &tick_label(yv),
                MARGIN_LEFT - 6.0,
                y + 4.0,
                text,
                Anchor::End,
                false,
            );
        }
        let (l, t, r, b) = (
            MARGIN_LEFT,
            MARGIN_TOP,
            MARGIN_LEFT + f.pw,
            MARGIN_TOP + f.ph,
        );
        c.hline(l, r, t, INK_RGB);
        c.hline(l, r, b, INK_RGB);
        c.vline(l, t, b, INK_RGB);
        c.vline(r, t, b, INK_RGB);
        c.text(
            &self.x_label,
            MARGIN_LEFT + f.pw / 2.0,
            HEIGHT - 12.0,
            text,
            Anchor::Middle,
            false,
        );
        c.text(
            &self.y_label,
            RASTER_Y_LABEL_X,
            MARGIN_TOP + f.ph / 2.0,
            text,
            Anchor::Middle,
            true,
        );
        for (k, series) in self.series.iter().enumerate() {
            let colour = hex_rgb(COLOURS[k % COLOURS.len()]);
            for run in self.runs(&f, series) {
                // A lone point is a dot (the raster draws a 1-point run so).
                c.polyline(&run, SERIES_WIDTH, colour);
            }
            let ly = MARGIN_TOP + 14.0 + 18.0 * k as f64;
            let lx = MARGIN_LEFT + f.pw + 12.0;
            c.polyline(&[[lx, ly], [lx + 20.0, ly]], SERIES_WIDTH, colour);
            c.text(
                &series.name,
                lx + 26.0,
                ly + 4.0,
                text,
                Anchor::Start,
                false,
            );
        }
        RgbRaster {
            width: w as u32,
            height: h as u32,
            pixels: c.px,
        }
    }

    /// The SVG document.
    pub fn to_svg(&self) -> String {
        let fr = self.frame();
        let (xs, ys, pw, ph) = (fr.xs, fr.ys, fr.pw, fr.ph);
        let sx = |x: f64| fr.sx(x);
        let sy = |y: f64| fr.sy(y);
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" width="{WIDTH}" height="{HEIGHT}" viewBox="0 0 {WIDTH} {HEIGHT}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(
            s,
            r#"<rect x="0" y="0" width="{WIDTH}" height="{HEIGHT}" fill="white"/>"#
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="22" text-anchor="middle" font-size="14">{}</text>"#,
            MARGIN_LEFT + pw / 2.0,
            escape(&self.title)
        );
        // grid and ticks
        for i in 0..=TICKS {
            let f = i as f64 / TICKS as f64;
            let xv = xs[0] + f * (xs[1] - xs[0]);
            let yv = ys[0] + f * (ys[1] - ys[0]);
            let (x, y) = (sx(xv), sy(yv));
            let _ = writeln!(
                s,
                r##"<line x1="{x:.1}" y1="{:.1}" x2="{x:.1}" y2="{:.1}" stroke="#ddd"/>"##,
                MARGIN_TOP,
                MARGIN_TOP + ph
            );
            let _ = writeln!(
                s,
                r##"<line x1="{:.1}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#ddd"/>"##,
                MARGIN_LEFT,
                MARGIN_LEFT + pw
            );
            let _ = writeln!(
                s,
                r#"<text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
                MARGIN_TOP + ph + 16.0,
                tick_label(xv)
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"#,
                MARGIN_LEFT - 6.0,
                y + 4.0,
                tick_label(yv)
            );
        }
        let _ = writeln!(
            s,
            r#"<rect x="{MARGIN_LEFT}" y="{MARGIN_TOP}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="black"/>"#
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            MARGIN_LEFT + pw / 2.0,
            HEIGHT - 12.0,
            escape(&self.x_label)
        );
        let _ = writeln!(
            s,
            r#"<text x="16" y="{:.1}" text-anchor="middle" transform="rotate(-90 16 {:.1})">{}</text>"#,
            MARGIN_TOP + ph / 2.0,
            MARGIN_TOP + ph / 2.0,
            escape(&self.y_label)
        );
        for (k, series) in self.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            for run in self.runs(&fr, series) {
                if let [p] = run.as_slice() {
                    let _ = writeln!(
                        s,
                        r#"<circle cx="{:.2}" cy="{:.2}" r="{LONE_POINT_RADIUS}" fill="{colour}"/>"#,
                        p[0], p[1]
                    );
                    continue;
                }
                let pts: Vec<String> = run
                    .iter()
                    .map(|p| format!("{:.2},{:.2}", p[0], p[1]))
                    .collect();
                let _ = writeln!(
                    s,
                    r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/>"#,
                    pts.join(" ")
                );
            }
            let ly = MARGIN_TOP + 14.0 + 18.0 * k as f64;
            let lx = MARGIN_LEFT + pw + 12.0;
            let _ = writeln!(
                s,
                r#"<line x1="{lx:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{colour}" stroke-width="2"/>"#,
                lx + 20.0
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
                lx + 26.0,
                ly + 4.0,
                escape(&series.name)
            );
        }
        s.push_str("</svg>\n");
        s
    }
}

/// An 8-bit RGB raster, row-major, 3 bytes per pixel.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbRaster {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width * height * 3` bytes.
    pub pixels: Vec<u8>,
}

/// Glyph cell of the bitmap font, pixels at scale 1.
const GLYPH_PX: f64 = 8.0;
/// Size of a raster character (the square 8x8 glyph, so its advance too)
/// as a share of the font size, before rounding to a whole multiple of the
/// glyph's pixels: the SVG's sans-serif averages about 0.6 em per
/// character, so raster text takes about the room the SVG layout leaves it
/// (a full em per character overran the tick margin and the legend).
const GLYPH_SIZE_EM: f64 = 0.6;
/// Where the raster's vertical y label sits, SVG units from the left: clear
/// of tick labels of up to 6 characters at scale 2 (a 7-character label,
/// e.g. `-1234.5`, touches it).
const RASTER_Y_LABEL_X: f64 = 10.0;
/// Grid colour.
const GRID_RGB: [u8; 3] = [0xdd, 0xdd, 0xdd];
/// Text and frame colour.
const INK_RGB: [u8; 3] = [0, 0, 0];
/// Series line width in plot units.
const SERIES_WIDTH: f64 = 2.0;

fn hex_rgb(c: &str) -> [u8; 3] {
    let v = u32::from_str_radix(c.trim_start_matches('#'), 16).unwrap_or(0);
    [(v >> 16) as u8, (v >> 8) as u8, v as u8]
}

/// Horizontal text anchor.
#[derive(Clone, Copy)]
enum Anchor {
    Start,
    Middle,
    End,
}

struct Canvas {
    w: usize,
    h: usize,
    scale: f64,
    px: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize, scale: f64) -> Self {
        Self {
            w,
            h,
            scale,
            px: vec![u8::MAX; w * h * 3],
        }
    }

    fn blend(&mut self, x: usize, y: usize, rgb: [u8; 3], alpha: f64) {
        if x >= self.w || y >= self.h || alpha <= 0.0 {
            return;
        }
        let a = alpha.min(1.0);
        let i = (y * self.w + x) * 3;
        for (c, v) in rgb.iter().enumerate() {
            let old = f64::from(self.px[i + c]);
            self.px[i + c] = (old + (f64::from(*v) - old) * a).round() as u8;
        }
    }

    /// A polyline of `width` plot units in `rgb`, anti-aliased: each pixel
    /// takes the largest coverage over the segments (no double blending at
    /// the joints). Points in plot units.
    fn polyline(&mut self, pts: &[[f64; 2]], width: f64, rgb: [u8; 3]) {
        let r = 0.5 * width * self.scale;
        let mut cover: std::collections::BTreeMap<(usize, usize), f64> = Default::default();
        let pix: Vec<[f64; 2]> = pts
            .iter()
            .map(|p| [p[0] * self.scale, p[1] * self.scale])
            .collect();
        let segs: Vec<([f64; 2], [f64; 2])> = match pix.as_slice() {
            [] => Vec::new(),
            [p] => vec![(*p, *p)],
            _ => pix.windows(2).map(|w| (w[0], w[1])).collect(),
        };
        for (a, b) in segs {
            let x0 = (a[0].min(b[0]) - r - 1.0).floor().max(0.0) as usize;
            let x1 = ((a[0].max(b[0]) + r + 1.0).ceil().max(0.0) as usize).min(self.w);
            let y0 = (a[1].min(b[1]) - r - 1.0).floor().max(0.0) as usize;
            let y1 = ((a[1].max(b[1]) + r + 1.0).ceil().max(0.0) as usize).min(self.h);
            let d = [b[0] - a[0], b[1] - a[1]];
            let len2 = d[0] * d[0] + d[1] * d[1];
            for y in y0..y1 {
                for x in x0..x1 {
                    let c = [x as f64 + 0.5, y as f64 + 0.5];
                    let t = if len2 > 0.0 {
                        (((c[0] - a[0]) * d[0] + (c[1] - a[1]) * d[1]) / len2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    let q = [a[0] + t * d[0] - c[0], a[1] + t * d[1] - c[1]];
                    let dist = (q[0] * q[0] + q[1] * q[1]).sqrt();
                    let cov = (r + 0.5 - dist).clamp(0.0, 1.0);
                    if cov > 0.0 {
                        let e = cover.entry((y, x)).or_insert(0.0);
                        *e = e.max(cov);
                    }
                }
            }
        }
        for ((y, x), cov) in cover {
            self.blend(x, y, rgb, cov);
        }
    }

    /// A 1-pixel axis-parallel line (grid, frame), crisp.
    fn hline(&mut self, x0: f64, x1: f64, y: f64, rgb: [u8; 3]) {
        let yy = (y * self.scale).floor() as usize;
        let (a, b) = (
            (x0 * self.scale) as usize,
            (x1 * self.scale).ceil() as usize,
        );
        for x in a..=b.min(self.w.saturating_sub(1)) {
            self.blend(x, yy, rgb, 1.0);
        }
    }

    fn vline(&mut self, x: f64, y0: f64, y1: f64, rgb: [u8; 3]) {
        let xx = (x * self.scale).floor() as usize;
        let (a, b) = (
            (y0 * self.scale) as usize,
            (y1 * self.scale).ceil() as usize,
        );
        for y in a..=b.min(self.h.saturating_sub(1)) {
            self.blend(xx, y, rgb, 1.0);
        }
    }

    /// Text with its baseline at `y` (plot units), glyphs `size` plot units
    /// tall; `vertical` turns it 90 degrees counter-clockwise about (x, y).
    fn text(&mut self, s: &str, x: f64, y: f64, size: f64, anchor: Anchor, vertical: bool) {
        let k = (GLYPH_SIZE_EM * size * self.scale / GLYPH_PX)
            .round()
            .max(1.0) as usize;
        let adv = GLYPH_PX as usize * k;
        let n = s.chars().count();
        let width = (n * adv) as f64;
        let start = match anchor {
            Anchor::Start => 0.0,
            Anchor::Middle => -0.5 * width,
            Anchor::End => -width,
        };
        let (ox, oy) = (x * self.scale, y * self.scale);
        for (i, ch) in s.chars().enumerate() {
            let glyph = glyph(ch);
            for (row, bits) in glyph.iter().enumerate() {
                for col in 0..8 {
                    if bits >> col & 1 == 0 {
                        continue;
                    }
                    for dy in 0..k {
                        for dx in 0..k {
                            // along the text (u) and down from its top (v)
                            let u = start + (i * adv + col * k + dx) as f64;
                            let v = (row * k + dy) as f64 - (adv as f64 * 0.8);
                            let (px, py) = if vertical {
                                (ox + v, oy - u)
                            } else {
                                (ox + u, oy + v)
                            };
                            if px >= 0.0 && py >= 0.0 {
                                self.blend(px as usize, py as usize, INK_RGB, 1.0);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// The 8x8 glyph of a character (rows top to bottom, bit 0 leftmost);
/// characters outside ASCII and Latin-1 print as `?`.
fn glyph(c: char) -> [u8; 8] {
    use font8x8::legacy::{BASIC_LEGACY, LATIN_LEGACY};
    let u = c as usize;
    let fallback = BASIC_LEGACY[usize::from(b'?')];
    match u {
        0..=0x7f => BASIC_LEGACY[u],
        0xa0..=0xff => LATIN_LEGACY[u - 0xa0],
        _ => fallback,
    }
}

/// Empirical CDF points `(sorted value, percent of total <= value)` of the
/// finite values; `total` is the denominator (e.g. all queries, so missing
/// ones keep the curve below 100 %).
pub fn cdf_points(values: &[f64], total: usize) -> Vec<[f64; 2]> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    let n = total.max(1) as f64;
    let mut out = Vec::with_capacity(v.len() + 1);
    if let Some(&first) = v.first() {
        out.push([first, 0.0]);
    }
    for (i, x) in v.iter().enumerate() {
        out.push([*x, 100.0 * (i + 1) as f64 / n]);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_counts_missing_in_denominator() {
        let c = cdf_points(&[3.0, 1.0, f64::INFINITY, 2.0], 4);
        assert_eq!(c, vec![[1.0, 0.0], [1.0, 25.0], [2.0, 50.0], [3.0, 75.0]]);
    }

    #[test]
    fn svg_is_well_formed_and_places_points() {
        let p = LinePlot {
            title: "R@K <test>".into(),
            x_label: "K".into(),
            y_label: "recall (%)".into(),
            y_range: Some([0.0, 100.0]),
            steps: false,
            series: vec![Series {
                name: "all".into(),
                points: vec![[1.0, 0.0], [10.0, 100.0], [f64::NAN, 3.0]],
            }],
        };
        let s = p.to_svg();
        assert!(s.starts_with("<svg") && s.ends_with("</svg>\n"));
        assert!(s.contains("R@K &lt;test&gt;"));
        // (1, 0) -> bottom-left corner of the plot area; (10, 100) -> top-right.
        let x1 = MARGIN_LEFT;
        let y1 = HEIGHT - MARGIN_BOTTOM;
        let x2 = WIDTH - MARGIN_RIGHT;
        let want = format!("points=\"{x1:.2},{y1:.2} {x2:.2},{MARGIN_TOP:.2}\"");
        assert!(s.contains(&want), "{s}");
        assert_eq!(s.matches("<polyline").count(), 1);
    }

    #[test]
    fn a_non_finite_point_breaks_the_line() {
        let p = LinePlot {
            title: "errors".into(),
            x_label: "frame".into(),
            y_label: "m".into(),
            y_range: None,
            steps: false,
            series: vec![Series {
                name: "localised".into(),
                points: vec![
                    [0.0, 1.0],
                    [1.0, 2.0],
                    [2.0, f64::INFINITY],
                    [3.0, 3.0],
                    [4.0, f64::NAN],
                    [5.0, 1.0],
                    [6.0, 2.0],
                ],
            }],
        };
        let s = p.to_svg();
        // Frames 0-1 and 5-6 are lines; frame 3 alone is a dot.
        assert_eq!(s.matches("<polyline").count(), 2, "{s}");
        assert_eq!(s.matches("<circle").count(), 1, "{s}");
        // The raster draws the dot too: a pixel of the series colour at
        // frame 3's position.
        let r = p.to_rgb(2);
        let f = p.frame();
        let (x, y) = (f.sx(3.0) * 2.0, f.sy(3.0) * 2.0);
        let i = (y as usize * r.width as usize + x as usize) * 3;
        assert_eq!(r.pixels[i..i + 3], hex_rgb(COLOURS[0]));
    }

    #[test]
    fn raster_draws_the_svg_layout() {
        let p = LinePlot {
            title: "R@K".into(),
            x_label: "K".into(),
            y_label: "recall (%)".into(),
            y_range: Some([0.0, 100.0]),
            steps: false,
            series: vec![Series {
                name: "all".into(),
                points: vec![[1.0, 0.0], [10.0, 100.0]],
            }],
        };
        let r = p.to_rgb(2);
        assert_eq!((r.width, r.height), (1280, 840));
        assert_eq!(r.pixels.len(), 1280 * 840 * 3);
        let at = |x: f64, y: f64| {
            let i = ((2.0 * y) as usize * 1280 + (2.0 * x) as usize) * 3;
            [r.pixels[i], r.pixels[i + 1], r.pixels[i + 2]]
        };
        let blue = hex_rgb(COLOURS[0]);
        // The diagonal's midpoint is the series colour; off the line, white.
        let (x0, y0) = (MARGIN_LEFT, HEIGHT - MARGIN_BOTTOM);
        let (x1, y1) = (WIDTH - MARGIN_RIGHT, MARGIN_TOP);
        assert_eq!(at((x0 + x1) / 2.0, (y0 + y1) / 2.0), blue);
        assert_eq!(at((x0 + x1) / 2.0 + 40.0, (y0 + y1) / 2.0 + 40.0), [255; 3]);
        // The frame's corner is ink, the title row has ink, the margin none.
        assert_eq!(at(MARGIN_LEFT, MARGIN_TOP), INK_RGB);
        let row = |y: usize| (0..1280).any(|x| r.pixels[(y * 1280 + x) * 3] < 128);
        assert!((30..46).any(row), "title drawn");
        assert!(!(0..10).any(row), "top margin blank");
        // Deterministic.
        assert_eq!(p.to_rgb(2), r);
    }

    #[test]
    fn glyphs_cover_ascii_and_latin1() {
        assert_eq!(glyph('?'), glyph('\u{2264}'));
        assert_ne!(glyph('A'), glyph('B'));
        assert_ne!(glyph('\u{b0}'), [0; 8], "degree sign");
        assert_eq!(hex_rgb("#1f77b4"), [0x1f, 0x77, 0xb4]);
    }
}
