//! Hand-written SVG line plots for evaluation reports (recall@K,
//! accuracy vs distance, error CDFs). No dependency; the output is a
//! deterministic, self-contained SVG 1.1 document.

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
/// Number of tick intervals per axis.
const TICKS: usize = 5;
/// Series colours, cycled.
const COLOURS: [&str; 6] = [
    "#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
];

/// One named series of (x, y) points, drawn as a polyline in x order given.
#[derive(Debug, Clone, PartialEq)]
pub struct Series {
    /// Legend label.
    pub name: String,
    /// Points; non-finite points are skipped.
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

impl LinePlot {
    /// The SVG document.
    pub fn to_svg(&self) -> String {
        let finite = |p: &&[f64; 2]| p[0].is_finite() && p[1].is_finite();
        let xs = range(
            self.series
                .iter()
                .flat_map(|s| s.points.iter().filter(finite).map(|p| p[0])),
        );
        let ys = self.y_range.unwrap_or_else(|| {
            range(
                self.series
                    .iter()
                    .flat_map(|s| s.points.iter().filter(finite).map(|p| p[1])),
            )
        });
        let pw = WIDTH - MARGIN_LEFT - MARGIN_RIGHT;
        let ph = HEIGHT - MARGIN_TOP - MARGIN_BOTTOM;
        let sx = |x: f64| MARGIN_LEFT + (x - xs[0]) / (xs[1] - xs[0]) * pw;
        let sy = |y: f64| MARGIN_TOP + ph - (y - ys[0]) / (ys[1] - ys[0]) * ph;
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
            let mut pts = Vec::new();
            let mut prev_y: Option<f64> = None;
            for p in series.points.iter().filter(finite) {
                let (x, y) = (sx(p[0]), sy(p[1].clamp(ys[0], ys[1])));
                if self.steps
                    && let Some(py) = prev_y
                {
                    pts.push(format!("{x:.2},{py:.2}"));
                }
                pts.push(format!("{x:.2},{y:.2}"));
                prev_y = Some(y);
            }
            let _ = writeln!(
                s,
                r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/>"#,
                pts.join(" ")
            );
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
}
