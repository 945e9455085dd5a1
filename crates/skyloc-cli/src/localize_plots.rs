//! `skyloc localize --plots DIR`: pictures of one localisation run.
//!
//! - `trajectory.svg` over `map.png` (the map dataset's coarsest tiles):
//!   the estimated camera centres, and with ground truth (a flight folder)
//!   the true centres joined to their estimates by error segments. The
//!   plot is in the dataset's loc frame (metres from the map's top-left
//!   corner, y south), as the tiles are; for a plain tile list without a
//!   tile index, metres east and south of the tiles' north-west corner.
//! - `confidence.svg` / `.png`: the per-frame confidence of the localised
//!   frames, by frame index.
//! - With ground truth, `errors.svg` / `.png` (position error per frame,
//!   metres) and `error_cdf.svg` / `.png` (cumulative share of all frames
//!   by position error, log10 metres; frames not localised never count).
//!
//! Positions are camera centres in the map's world frame (metres).

use std::path::Path;

use anyhow::Context as _;
use skyloc_core::fsutil::write_bytes_atomic;
use skyloc_core::pose::Pose;
use skyloc_dataset::tiles::TileIndex;
use skyloc_metrics::plot::{LinePlot, Series, cdf_points};
use skyloc_metrics::pose::pose_errors_indexed;
use skyloc_report::figures::{self, PlacedTile};
use skyloc_report::track::Background;

/// One run's results, aligned by frame.
pub(crate) struct RunPlots<'a> {
    /// Legend / title label of the run (its method).
    pub label: &'a str,
    /// The estimates, `None` where a frame was not localised.
    pub estimates: &'a [Option<Pose>],
    /// Per-frame confidence in `[0, 1]`.
    pub confidence: &'a [f64],
    /// Ground-truth poses, when the input was a flight folder.
    pub gt: Option<&'a [Pose]>,
}

/// Where the trajectory plot puts a map-frame point.
enum PlotFrame {
    /// A full tile index (`skyloc dataset build`): its loc frame.
    Index(Box<TileIndex>),
    /// A plain list of tiles (`name`, `bounds`): metres east of and south of
    /// the tiles' north-west corner `(x0, y1)`.
    Plain([f64; 2]),
}

impl PlotFrame {
    fn loc(&self, p: [f64; 2]) -> [f64; 2] {
        match self {
            Self::Index(t) => t.loc_from_map(p),
            Self::Plain([x0, y1]) => [p[0] - x0, y1 - p[1]],
        }
    }
}

/// The map picture (written as `dir/map.png`) and the plot frame. A full
/// tile index shows its coarsest zoom; a plain tile list (as `skyloc
/// localize` also reads) shows all its tiles, largest first so finer ones
/// lie on top.
fn map_background(map: &Path, dir: &Path) -> anyhow::Result<(Option<Background>, PlotFrame)> {
    let bad = |e: String| anyhow::Error::from(crate::BadInput(e));
    let tiles_path = map.join(skyloc_features::data::TILES_JSON);
    if let Ok(index) = TileIndex::read_json(&tiles_path) {
        let bg = crate::report::map_picture(map, &index, dir)?;
        return Ok((bg, PlotFrame::Index(Box::new(index))));
    }
    let tiles = skyloc_pose::localize::read_tiles(map).map_err(|e| bad(e.to_string()))?;
    let x0 = tiles.iter().map(|t| t.min[0]).fold(f64::INFINITY, f64::min);
    let y1 = tiles
        .iter()
        .map(|t| t.max[1])
        .fold(f64::NEG_INFINITY, f64::max);
    let frame = PlotFrame::Plain([x0, y1]);
    let mut sorted: Vec<&skyloc_pose::localize::Tile> = tiles.iter().collect();
    let area = |t: &skyloc_pose::localize::Tile| (t.max[0] - t.min[0]) * (t.max[1] - t.min[1]);
    sorted.sort_by(|a, b| {
        area(b)
            .total_cmp(&area(a))
            .then_with(|| a.name.cmp(&b.name))
    });
    let sat = map.join(skyloc_features::data::SATELLITE_DIR);
    let mut placed = Vec::with_capacity(sorted.len());
    for t in sorted {
        placed.push(PlacedTile {
            image: figures::read_rgb(&sat.join(&t.name))?,
            bounds: [t.min[0] - x0, y1 - t.max[1], t.max[0] - x0, y1 - t.min[1]],
        });
    }
    let Some(span) = figures::union_extent(placed.iter().map(|p| p.bounds)) else {
        return Ok((None, frame));
    };
    let longest = (span[2] - span[0]).max(span[3] - span[1]);
    let (img, bounds) = figures::mosaic(&placed, crate::report::MAP_PX / longest)?;
    figures::write_png(&img, &dir.join("map.png"))?;
    Ok((
        Some(Background {
            href: figures::jpeg_data_uri(&img)?,
            bounds,
        }),
        frame,
    ))
}

/// Writes the plots of `run` into `dir` (created), with the map dataset
/// `map` (tiles.json, satellite/) under the trajectory; returns the files
/// written, in order.
pub(crate) fn write(dir: &Path, map: &Path, run: &RunPlots<'_>) -> anyhow::Result<Vec<String>> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut files = Vec::new();
    let (background, frame) = map_background(map, dir)?;
    if background.is_some() {
        files.push("map.png".to_owned());
    }
    let centre = |p: &Pose| {
        let c = p.camera_center();
        frame.loc([c[0], c[1]])
    };
    let est: Vec<[f64; 2]> = run
        .estimates
        .iter()
        .map(|p| p.as_ref().map_or([f64::NAN; 2], centre))
        .collect();
    let truth = run.gt.map(|gt| gt.iter().map(centre).collect());
    let track = crate::report::estimate_track_plot(run.label, background, truth, est);
    write_bytes_atomic(&dir.join("trajectory.svg"), track.to_svg()?.as_bytes())?;
    files.push("trajectory.svg".to_owned());
    // Confidence by frame.
    let confidence = LinePlot {
        title: "Confidence per frame".into(),
        x_label: "frame".into(),
        y_label: "confidence".into(),
        y_range: Some([0.0, 1.0]),
        steps: false,
        series: vec![Series {
            name: "localised".into(),
            points: run
                .estimates
                .iter()
                .zip(run.confidence)
                .enumerate()
                .filter(|(_, (e, _))| e.is_some())
                .map(|(i, (_, &c))| [i as f64, c])
                .collect(),
        }],
    };
    crate::eval::write_line_plot(dir, "confidence", &confidence)?;
    files.extend(["confidence.svg", "confidence.png"].map(String::from));
    // Errors against the ground truth.
    if let Some(gt) = run.gt {
        let errors: Vec<f64> = pose_errors_indexed(gt, run.estimates)
            .iter()
            .map(|e| e.position_m)
            .collect();
        let per_frame = LinePlot {
            title: "Position error per frame".into(),
            x_label: "frame".into(),
            y_label: "position error (m)".into(),
            y_range: None,
            steps: false,
            series: vec![Series {
                name: "localised".into(),
                points: errors
                    .iter()
                    .enumerate()
                    .map(|(i, &e)| [i as f64, e])
                    .collect(),
            }],
        };
        crate::eval::write_line_plot(dir, "errors", &per_frame)?;
        let log: Vec<f64> = errors
            .iter()
            .map(|v| v.max(crate::report::ERROR_FLOOR_M).log10())
            .collect();
        let cdf = LinePlot {
            title: "Position error CDF".into(),
            x_label: "log10 position error (0 = 1 m, 1 = 10 m, 2 = 100 m)".into(),
            y_label: "frames (%)".into(),
            y_range: Some([0.0, 100.0]),
            steps: true,
            series: vec![Series {
                name: "all frames".into(),
                points: cdf_points(&log, gt.len()),
            }],
        };
        crate::eval::write_line_plot(dir, "error_cdf", &cdf)?;
        files.extend(
            ["errors.svg", "errors.png", "error_cdf.svg", "error_cdf.png"].map(String::from),
        );
    }
    Ok(files)
}
