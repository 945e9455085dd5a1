//! `skyloc report --rerun out.rrd`: the flight in the Rerun viewer.
//!
//! Static: the map cloud (strided to at most [`MAX_CLOUD_POINTS`]), the
//! ground-truth path and one path per localisation run. On the `frame`
//! timeline: the true camera with its picture (downscaled to at most
//! [`PICTURE_PX`] wide), each run's estimated camera, and each run's
//! position error as a scalar (`errors/<run>`).

use std::path::{Path, PathBuf};

use skyloc_core::pose::Pose;
use skyloc_io::flight::Flight;
use skyloc_pose::data::PoseSample;
use skyloc_report::rerun::{CameraView, Recording};

/// Largest map cloud logged (points; a stride keeps every k-th).
pub const MAX_CLOUD_POINTS: usize = 500_000;
/// Largest picture width logged, pixels.
pub const PICTURE_PX: u32 = 320;
/// Radius of the map points, metres.
const POINT_RADIUS_M: f32 = 0.3;
/// Radius of the DSM points, metres.
const DSM_POINT_RADIUS_M: f32 = 1.5;
/// Colour of DSM cells outside every ortho raster.
const NO_ORTHO: [u8; 3] = [128, 128, 128];
/// Colour of the ground truth.
const TRUTH: [u8; 3] = [40, 160, 40];
/// Colours of the runs, in order (repeated).
const RUN_COLOURS: [[u8; 3]; 5] = [
    [220, 50, 50],
    [50, 90, 220],
    [230, 150, 20],
    [150, 60, 190],
    [20, 170, 190],
];
/// Largest 16-bit channel value (LAS / PLY colours) over the 8-bit one.
const C16_PER_C8: u16 = 257;

/// Points with optional per-point colours.
type ColouredPoints = (Vec<[f64; 3]>, Option<Vec<[u8; 3]>>);

/// The flight's DSM as points (the stride keeps at most
/// [`MAX_CLOUD_POINTS`] cells), coloured by the ortho where it covers them.
fn dsm_points(flight_dir: &Path, flight: &Flight) -> anyhow::Result<ColouredPoints> {
    let files: Vec<PathBuf> = flight
        .map
        .dsm
        .iter()
        .map(|d| Flight::resolve(flight_dir, d))
        .collect();
    let mut cells = 0usize;
    for f in &files {
        let info = skyloc_io::raster::read_info(f)
            .map_err(|e| crate::BadInput(format!("{}: {e}", f.display())))?;
        cells += info.width * info.height;
    }
    // A stride in each direction: cells / stride^2 <= MAX_CLOUD_POINTS.
    let stride = ((cells as f64 / MAX_CLOUD_POINTS as f64).sqrt().ceil() as usize).max(1);
    let pos = skyloc_pose::localize::dsm_cloud(&files, stride)?;
    let orthos = flight
        .map
        .ortho
        .iter()
        .map(|o| {
            let f = Flight::resolve(flight_dir, o);
            skyloc_io::raster::read_u8(&f)
                .map_err(|e| crate::BadInput(format!("{}: {e}", f.display())))
        })
        .collect::<Result<Vec<_>, _>>()?;
    if orthos.is_empty() {
        return Ok((pos, None));
    }
    let colours = pos
        .iter()
        .map(|p| {
            orthos
                .iter()
                .find_map(|o| {
                    let [c, r] = o.map_to_pixel(p[0], p[1])?;
                    if c < 0.0 || r < 0.0 || o.bands < 3 {
                        return None;
                    }
                    let px = |b| o.get(c.floor() as usize, r.floor() as usize, b);
                    Some([px(0)?, px(1)?, px(2)?])
                })
                .unwrap_or(NO_ORTHO)
        })
        .collect();
    Ok((pos, Some(colours)))
}

fn entity(label: &str) -> String {
    label
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '-' })
        .collect::<String>()
        .split('-')
        .filter(|s| !s.is_empty())
        .collect::<Vec<_>>()
        .join("-")
}

/// Writes the recording of `samples` (and `runs`) to `path`.
pub fn write(
    path: &Path,
    flight_dir: &Path,
    flight: &Flight,
    samples: &[PoseSample],
    runs: &[(String, Vec<Option<Pose>>)],
) -> anyhow::Result<PathBuf> {
    let origin = samples
        .first()
        .map(|s| {
            let c = s.pose.camera_center();
            [c[0].round(), c[1].round(), 0.0]
        })
        .unwrap_or([0.0; 3]);
    let rec = Recording::create(path, "skyloc", origin)?;
    if let Some(cloud) = &flight.map.cloud {
        let file = Flight::resolve(flight_dir, cloud);
        let pc = skyloc_io::pointcloud::read(&file)
            .map_err(|e| crate::BadInput(format!("{}: {e}", file.display())))?;
        let stride = pc.positions.len().div_ceil(MAX_CLOUD_POINTS).max(1);
        let pos: Vec<[f64; 3]> = pc.positions.iter().step_by(stride).copied().collect();
        let colours: Option<Vec<[u8; 3]>> = pc.colors.as_ref().map(|c| {
            c.iter()
                .step_by(stride)
                .map(|v| v.map(|x| (x / C16_PER_C8) as u8))
                .collect()
        });
        eprintln!(
            "rerun: map cloud, {} of {} points",
            pos.len(),
            pc.positions.len()
        );
        rec.points("map/cloud", &pos, colours.as_deref(), POINT_RADIUS_M)?;
    } else if !flight.map.dsm.is_empty() {
        let (pos, colours) = dsm_points(flight_dir, flight)?;
        eprintln!("rerun: map surface, {} DSM cells", pos.len());
        rec.points("map/dsm", &pos, colours.as_deref(), DSM_POINT_RADIUS_M)?;
    }
    let centres = |poses: &mut dyn Iterator<Item = Option<Pose>>| -> Vec<Option<[f64; 3]>> {
        poses.map(|p| p.map(|p| p.camera_center())).collect()
    };
    rec.path(
        "truth/path",
        &centres(&mut samples.iter().map(|s| Some(s.pose))),
        TRUTH,
    )?;
    let names: Vec<String> = runs.iter().map(|(l, _)| entity(l)).collect();
    for (k, ((_, poses), name)) in runs.iter().zip(&names).enumerate() {
        rec.path(
            &format!("{name}/path"),
            &centres(&mut poses.iter().copied()),
            RUN_COLOURS[k % RUN_COLOURS.len()],
        )?;
    }
    for (i, s) in samples.iter().enumerate() {
        rec.set_frame(i as i64);
        let frame = flight.frames.iter().find(|f| f.name == s.name);
        let intr = match frame {
            Some(f) => Some(flight.intrinsics(f)?),
            None => None,
        };
        let Some(intr) = intr else { continue };
        let picture = image::open(&s.image)
            .map_err(|e| crate::BadInput(format!("{}: {e}", s.image.display())))?
            .to_rgb8();
        let scale = (f64::from(PICTURE_PX) / f64::from(picture.width())).min(1.0);
        let (w, h) = (
            ((f64::from(picture.width()) * scale).round() as u32).max(1),
            ((f64::from(picture.height()) * scale).round() as u32).max(1),
        );
        let small = image::imageops::resize(&picture, w, h, image::imageops::FilterType::Triangle);
        let sx = f64::from(w) / f64::from(intr.width);
        let sy = f64::from(h) / f64::from(intr.height);
        let view = |img| CameraView {
            width: w,
            height: h,
            focal: [intr.fx * sx, intr.fy * sy],
            principal: [intr.cx * sx, intr.cy * sy],
            image: img,
        };
        rec.camera("truth/camera", &s.pose, &view(Some(&small)))?;
        for ((_, poses), name) in runs.iter().zip(&names) {
            match poses.get(i).copied().flatten() {
                Some(p) => {
                    rec.camera(&format!("{name}/camera"), &p, &view(None))?;
                    let (a, b) = (p.camera_center(), s.pose.camera_center());
                    let err =
                        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2))
                            .sqrt();
                    rec.scalar(&format!("errors/{name}"), err)?;
                }
                None => continue,
            }
        }
    }
    Ok(rec.finish()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entity_names_are_path_safe() {
        assert_eq!(entity("full pipeline (night)"), "full-pipeline-night");
        assert_eq!(entity("a/b"), "a-b");
    }
}
