//! An SVG plot of trajectories over a map picture: equal axis scales,
//! y pointing down (the dataset "loc" frame), a scale bar, a legend, and
//! optional error segments joining two tracks point by point (estimate to
//! ground truth). Deterministic, self-contained SVG 1.1 except the
//! background picture, which is referenced by relative path.

use std::fmt::Write as _;

use crate::doc::escape_html as escape;
use crate::{Error, Result};

/// Width of the plotting area, SVG units.
const PLOT_WIDTH: f64 = 640.0;
/// Largest height of the plotting area, SVG units.
const MAX_PLOT_HEIGHT: f64 = 900.0;
/// Margin around the plotting area.
const MARGIN: f64 = 16.0;
/// Room for the title.
const TITLE_HEIGHT: f64 = 28.0;
/// Room for the legend, right of the plot.
const LEGEND_WIDTH: f64 = 170.0;
/// Track colours, cycled.
const COLOURS: [&str; 6] = [
    "#ffffff", "#d62728", "#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd",
];
/// Scale-bar lengths tried, frame units (metres).
const SCALE_STEPS: [f64; 9] = [1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0];

/// The map picture under the tracks.
#[derive(Debug, Clone, PartialEq)]
pub struct Background {
    /// Path of the picture relative to the SVG file, or a `data:` URI
    /// ([`crate::figures::jpeg_data_uri`]): an SVG shown through `<img>`
    /// loads no external file, so a report's plots embed their map.
    pub href: String,
    /// The rectangle it covers, `[x0, y0, x1, y1]`.
    pub bounds: [f64; 4],
}

/// One trajectory.
#[derive(Debug, Clone, PartialEq)]
pub struct Track {
    /// Legend label.
    pub name: String,
    /// Points in frame order; non-finite points (missing estimates) are
    /// gaps.
    pub points: Vec<[f64; 2]>,
    /// Join consecutive points with a line (else dots only).
    pub line: bool,
}

/// A trajectory plot.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct TrackPlot {
    /// Title.
    pub title: String,
    /// Map picture, if any.
    pub background: Option<Background>,
    /// Tracks, drawn in order (the first in white, for ground truth over a
    /// map).
    pub tracks: Vec<Track>,
    /// Draw a segment from `tracks[a][i]` to `tracks[b][i]` for every `i`.
    pub error_segments: Option<(usize, usize)>,
    /// The rectangle shown; default: the background's, else the tracks'.
    pub extent: Option<[f64; 4]>,
}

impl TrackPlot {
    fn extent_or_default(&self) -> Result<[f64; 4]> {
        let ext = match (&self.extent, &self.background) {
            (Some(e), _) => *e,
            (None, Some(b)) => b.bounds,
            (None, None) => {
                let e = crate::figures::union_extent(
                    self.tracks
                        .iter()
                        .flat_map(|t| &t.points)
                        .filter(|p| p[0].is_finite() && p[1].is_finite())
                        .map(|p| [p[0], p[1], p[0], p[1]]),
                )
                .unwrap_or([f64::NAN; 4]);
                // A margin of 5 % (at least one unit) around the points.
                let pad = (0.05 * (e[2] - e[0]).max(e[3] - e[1])).max(1.0);
                [e[0] - pad, e[1] - pad, e[2] + pad, e[3] + pad]
            }
        };
        if !(ext.iter().all(|v| v.is_finite()) && ext[0] < ext[2] && ext[1] < ext[3]) {
            return Err(Error::invalid(
                "track plot",
                format!("degenerate extent {ext:?}"),
            ));
        }
        Ok(ext)
    }

    /// The SVG document.
    pub fn to_svg(&self) -> Result<String> {
        let ext = self.extent_or_default()?;
        let scale = PLOT_WIDTH / (ext[2] - ext[0]);
        let ph = ((ext[3] - ext[1]) * scale).min(MAX_PLOT_HEIGHT);
        // Keep equal scales when the height is capped.
        let scale = scale.min(ph / (ext[3] - ext[1]));
        let pw = (ext[2] - ext[0]) * scale;
        let (ox, oy) = (MARGIN, MARGIN + TITLE_HEIGHT);
        let width = ox + pw + MARGIN + LEGEND_WIDTH;
        let height = (oy + ph + MARGIN).max(oy + 20.0 * self.tracks.len() as f64 + MARGIN);
        let sx = |x: f64| ox + (x - ext[0]) * scale;
        let sy = |y: f64| oy + (y - ext[1]) * scale;
        let mut s = String::new();
        let _ = writeln!(
            s,
            r#"<svg xmlns="http://www.w3.org/2000/svg" xmlns:xlink="http://www.w3.org/1999/xlink" width="{width:.0}" height="{height:.0}" viewBox="0 0 {width:.1} {height:.1}" font-family="sans-serif" font-size="12">"#
        );
        let _ = writeln!(s, r#"<rect width="100%" height="100%" fill="white"/>"#);
        let _ = writeln!(
            s,
            r#"<text x="{ox:.1}" y="{:.1}" font-size="14">{}</text>"#,
            MARGIN + 14.0,
            escape(&self.title)
        );
        let _ = writeln!(
            s,
            r#"<defs><clipPath id="plot"><rect x="{ox:.1}" y="{oy:.1}" width="{pw:.1}" height="{ph:.1}"/></clipPath></defs>"#
        );
        let _ = writeln!(s, r#"<g clip-path="url(#plot)">"#);
        let _ = writeln!(
            s,
            r##"<rect x="{ox:.1}" y="{oy:.1}" width="{pw:.1}" height="{ph:.1}" fill="#777"/>"##
        );
        if let Some(b) = &self.background {
            let [x0, y0, x1, y1] = b.bounds;
            let _ = writeln!(
                s,
                r#"<image x="{:.2}" y="{:.2}" width="{:.2}" height="{:.2}" preserveAspectRatio="none" href="{}" xlink:href="{}"/>"#,
                sx(x0),
                sy(y0),
                (x1 - x0) * scale,
                (y1 - y0) * scale,
                escape(&b.href),
                escape(&b.href)
            );
        }
        if let Some((a, b)) = self.error_segments
            && let (Some(ta), Some(tb)) = (self.tracks.get(a), self.tracks.get(b))
        {
            for (p, q) in ta.points.iter().zip(&tb.points) {
                if p.iter().chain(q).all(|v| v.is_finite()) {
                    let _ = writeln!(
                        s,
                        r##"<line x1="{:.2}" y1="{:.2}" x2="{:.2}" y2="{:.2}" stroke="#ffff00" stroke-width="1" stroke-opacity="0.8"/>"##,
                        sx(p[0]),
                        sy(p[1]),
                        sx(q[0]),
                        sy(q[1])
                    );
                }
            }
        }
        for (k, t) in self.tracks.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            if t.line {
                // One polyline per run of finite points.
                let mut run: Vec<String> = Vec::new();
                let flush = |run: &mut Vec<String>, s: &mut String| {
                    if run.len() > 1 {
                        let _ = writeln!(
                            s,
                            r#"<polyline fill="none" stroke="{colour}" stroke-width="2" points="{}"/>"#,
                            run.join(" ")
                        );
                    }
                    run.clear();
                };
                for p in &t.points {
                    if p[0].is_finite() && p[1].is_finite() {
                        run.push(format!("{:.2},{:.2}", sx(p[0]), sy(p[1])));
                    } else {
                        flush(&mut run, &mut s);
                    }
                }
                flush(&mut run, &mut s);
            }
            for p in t
                .points
                .iter()
                .filter(|p| p[0].is_finite() && p[1].is_finite())
            {
                let _ = writeln!(
                    s,
                    r##"<circle cx="{:.2}" cy="{:.2}" r="3" fill="{colour}" stroke="#000" stroke-width="0.5"/>"##,
                    sx(p[0]),
                    sy(p[1])
                );
            }
        }
        // Scale bar: the largest step no longer than a quarter of the width.
        let bar = SCALE_STEPS
            .iter()
            .copied()
            .rfind(|&m| m * scale <= pw / 4.0)
            .unwrap_or(SCALE_STEPS[0]);
        let (bx, by) = (ox + 10.0, oy + ph - 12.0);
        let _ = writeln!(
            s,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="20" fill="#fff" fill-opacity="0.8"/>"##,
            bx - 4.0,
            by - 14.0,
            bar * scale + 60.0
        );
        let _ = writeln!(
            s,
            r##"<line x1="{bx:.1}" y1="{by:.1}" x2="{:.1}" y2="{by:.1}" stroke="#000" stroke-width="3"/>"##,
            bx + bar * scale
        );
        let _ = writeln!(
            s,
            r#"<text x="{:.1}" y="{:.1}">{bar} m</text>"#,
            bx + bar * scale + 6.0,
            by + 4.0
        );
        s.push_str("</g>\n");
        let _ = writeln!(
            s,
            r#"<rect x="{ox:.1}" y="{oy:.1}" width="{pw:.1}" height="{ph:.1}" fill="none" stroke="black"/>"#
        );
        for (k, t) in self.tracks.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let lx = ox + pw + MARGIN;
            let ly = oy + 10.0 + 20.0 * k as f64;
            let _ = writeln!(
                s,
                r##"<circle cx="{:.1}" cy="{ly:.1}" r="5" fill="{colour}" stroke="#000"/>"##,
                lx + 6.0
            );
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{:.1}">{}</text>"#,
                lx + 18.0,
                ly + 4.0,
                escape(&t.name)
            );
        }
        s.push_str("</svg>\n");
        Ok(s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn points_map_with_equal_scales_and_gaps() {
        let p = TrackPlot {
            title: "over <map>".into(),
            background: Some(Background {
                href: "map.png".into(),
                bounds: [0.0, 0.0, 320.0, 160.0],
            }),
            tracks: vec![
                Track {
                    name: "truth".into(),
                    points: vec![[0.0, 0.0], [160.0, 80.0], [f64::NAN, 0.0], [320.0, 160.0]],
                    line: true,
                },
                Track {
                    name: "estimate".into(),
                    points: vec![[10.0, 0.0], [f64::NAN, 1.0], [0.0, 0.0], [320.0, 150.0]],
                    line: false,
                },
            ],
            error_segments: Some((0, 1)),
            extent: None,
        };
        let s = p.to_svg().unwrap();
        assert!(s.starts_with("<svg") && s.ends_with("</svg>\n"));
        assert!(s.contains("over &lt;map&gt;"));
        // 320 units over 640 px: 2 px per unit in both axes.
        let (ox, oy) = (MARGIN, MARGIN + TITLE_HEIGHT);
        assert!(s.contains(r##"width="640.0" height="320.0" fill="#777""##));
        assert!(s.contains(&format!(r#"cx="{:.2}" cy="{:.2}""#, ox + 320.0, oy + 160.0)));
        // The NaN splits the truth line: one polyline of two points (the
        // third run has one point only).
        assert_eq!(s.matches("<polyline").count(), 1);
        // Error segments only where both points are finite: indices 0 and 3
        // (index 2 has a NaN truth, index 1 a NaN estimate).
        assert_eq!(s.matches(r##"stroke="#ffff00""##).count(), 2);
        assert_eq!(s.matches("<circle").count(), 3 + 3 + 2);
        // Scale bar: 50 m = 100 px <= 640 / 4, 100 m = 200 px is not.
        assert!(s.contains(">50 m</text>"));
    }

    #[test]
    fn degenerate_extents_are_errors() {
        let p = TrackPlot {
            extent: Some([0.0, 0.0, 0.0, 1.0]),
            ..TrackPlot::default()
        };
        assert!(p.to_svg().is_err());
        assert!(TrackPlot::default().to_svg().is_err());
    }
}
