//! Picture composites for reports: grids of thumbnails with coloured
//! frames (a query and its top-K retrieved tiles; night / enhanced / day
//! rows) and map mosaics assembled from tiles. RGB8, deterministic (the
//! resampling filter and the layout are fixed), written as PNG.

use std::path::Path;

use image::imageops::{self, FilterType};
use image::{Rgb, RgbImage};

use crate::{Error, Result};

/// Frame width around each cell, pixels.
pub const FRAME_PX: u32 = 4;
/// Gap between cells and around the grid, pixels.
pub const GAP_PX: u32 = 6;
/// Background of the grid.
const BACKGROUND: Rgb<u8> = Rgb([255, 255, 255]);

/// How a cell is framed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mark {
    /// No frame colour (thin grey).
    Plain,
    /// The query (blue).
    Query,
    /// A positive match (green).
    Positive,
    /// A semi-positive match (orange).
    SemiPositive,
    /// A wrong match (red).
    Wrong,
}

impl Mark {
    /// The frame colour.
    pub fn colour(self) -> Rgb<u8> {
        match self {
            Mark::Plain => Rgb([200, 200, 200]),
            Mark::Query => Rgb([31, 119, 180]),
            Mark::Positive => Rgb([44, 160, 44]),
            Mark::SemiPositive => Rgb([255, 127, 14]),
            Mark::Wrong => Rgb([214, 39, 40]),
        }
    }
}

/// Reads a picture as RGB8 (any format the `image` crate reads here).
pub fn read_rgb(path: &Path) -> Result<RgbImage> {
    image::open(path)
        .map(|i| i.to_rgb8())
        .map_err(|e| Error::Image {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })
}

/// JPEG quality of [`jpeg_data_uri`].
const DATA_URI_JPEG_QUALITY: u8 = 85;

/// `img` as a `data:image/jpeg;base64,...` URI, for the map under an SVG
/// plot: an SVG shown through `<img>` (as the HTML report shows its
/// figures) loads no external file, so a picture it refers to by path is
/// drawn as nothing.
pub fn jpeg_data_uri(img: &RgbImage) -> Result<String> {
    let mut bytes = Vec::new();
    let enc = image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, DATA_URI_JPEG_QUALITY);
    img.write_with_encoder(enc).map_err(|e| Error::Image {
        path: "data URI".into(),
        reason: e.to_string(),
    })?;
    Ok(format!("data:image/jpeg;base64,{}", base64(&bytes)))
}

/// Standard base64 (RFC 4648, with padding).
fn base64(bytes: &[u8]) -> String {
    const ALPHABET: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for chunk in bytes.chunks(3) {
        let b = [
            chunk[0],
            chunk.get(1).copied().unwrap_or(0),
            chunk.get(2).copied().unwrap_or(0),
        ];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for k in 0..4 {
            if k <= chunk.len() {
                out.push(char::from(ALPHABET[((n >> (18 - 6 * k)) & 63) as usize]));
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Writes `img` as PNG via a temporary file in the same folder and a
/// rename, so a reader never sees half a picture.
pub fn write_png(img: &RgbImage, path: &Path) -> Result<()> {
    let err = |reason: String| Error::Image {
        path: path.to_path_buf(),
        reason,
    };
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| err(e.to_string()))?;
    if let Some(dir) = path.parent().filter(|p| !p.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|e| err(e.to_string()))?;
    }
    skyloc_core::fsutil::write_bytes_atomic(path, &bytes)?;
    Ok(())
}

/// `img` scaled to fit a `w` x `h` box (aspect kept), centred on the
/// background colour.
pub fn fit(img: &RgbImage, w: u32, h: u32) -> RgbImage {
    let mut out = RgbImage::from_pixel(w, h, BACKGROUND);
    let (iw, ih) = img.dimensions();
    if iw == 0 || ih == 0 || w == 0 || h == 0 {
        return out;
    }
    let s = (f64::from(w) / f64::from(iw)).min(f64::from(h) / f64::from(ih));
    let nw = ((f64::from(iw) * s).round() as u32).clamp(1, w);
    let nh = ((f64::from(ih) * s).round() as u32).clamp(1, h);
    let small = imageops::resize(img, nw, nh, FilterType::Triangle);
    imageops::replace(
        &mut out,
        &small,
        i64::from((w - nw) / 2),
        i64::from((h - nh) / 2),
    );
    out
}

/// A grid: one row per entry, each cell a picture fitted into a
/// `cell = [w, h]` box inside a [`FRAME_PX`] frame of its mark's colour.
/// Rows may differ in length (the grid is as wide as the longest).
pub fn grid(rows: &[Vec<(RgbImage, Mark)>], cell: [u32; 2]) -> Result<RgbImage> {
    let cols = rows.iter().map(Vec::len).max().unwrap_or(0) as u32;
    let [cw, ch] = cell;
    if rows.is_empty() || cols == 0 || cw == 0 || ch == 0 {
        return Err(Error::invalid("grid", "no pictures, or a zero cell size"));
    }
    let (pitch_x, pitch_y) = (cw + 2 * FRAME_PX + GAP_PX, ch + 2 * FRAME_PX + GAP_PX);
    let width = GAP_PX + cols * pitch_x;
    let height = GAP_PX + rows.len() as u32 * pitch_y;
    let mut out = RgbImage::from_pixel(width, height, BACKGROUND);
    for (r, row) in rows.iter().enumerate() {
        for (c, (img, mark)) in row.iter().enumerate() {
            let x0 = GAP_PX + c as u32 * pitch_x;
            let y0 = GAP_PX + r as u32 * pitch_y;
            let framed = RgbImage::from_pixel(cw + 2 * FRAME_PX, ch + 2 * FRAME_PX, mark.colour());
            imageops::replace(&mut out, &framed, i64::from(x0), i64::from(y0));
            imageops::replace(
                &mut out,
                &fit(img, cw, ch),
                i64::from(x0 + FRAME_PX),
                i64::from(y0 + FRAME_PX),
            );
        }
    }
    Ok(out)
}

/// One tile of a [`mosaic`]: a picture and the rectangle it covers,
/// `[x0, y0, x1, y1]` in the caller's planar frame (y down).
#[derive(Debug, Clone)]
pub struct PlacedTile {
    /// The picture.
    pub image: RgbImage,
    /// Covered rectangle, `x0 < x1`, `y0 < y1`.
    pub bounds: [f64; 4],
}

/// The union of rectangles `[x0, y0, x1, y1]` (a point `p` is the
/// rectangle `[p0, p1, p0, p1]`); `None` when there are none.
pub fn union_extent(rects: impl IntoIterator<Item = [f64; 4]>) -> Option<[f64; 4]> {
    rects.into_iter().fold(None, |acc, r| {
        Some(match acc {
            None => r,
            Some(e) => [
                e[0].min(r[0]),
                e[1].min(r[1]),
                e[2].max(r[2]),
                e[3].max(r[3]),
            ],
        })
    })
}

/// Pastes tiles into one picture covering their union, `px_per_unit`
/// pixels per frame unit (later tiles over earlier ones). Returns the
/// picture and the rectangle it covers.
pub fn mosaic(tiles: &[PlacedTile], px_per_unit: f64) -> Result<(RgbImage, [f64; 4])> {
    if tiles.is_empty() || !(px_per_unit.is_finite() && px_per_unit > 0.0) {
        return Err(Error::invalid(
            "mosaic",
            "no tiles, or a non-positive scale",
        ));
    }
    if let Some(t) = tiles
        .iter()
        .find(|t| !(t.bounds[0] < t.bounds[2] && t.bounds[1] < t.bounds[3]))
    {
        return Err(Error::invalid(
            "mosaic",
            format!("empty tile bounds {:?}", t.bounds),
        ));
    }
    let ext = union_extent(tiles.iter().map(|t| t.bounds))
        .ok_or_else(|| Error::invalid("mosaic", "no tiles"))?;
    let w = ((ext[2] - ext[0]) * px_per_unit).round().max(1.0) as u32;
    let h = ((ext[3] - ext[1]) * px_per_unit).round().max(1.0) as u32;
    const MAX_SIDE: u32 = 8192;
    if w > MAX_SIDE || h > MAX_SIDE {
        return Err(Error::invalid(
            "mosaic",
            format!("{w} x {h} pixels is too large"),
        ));
    }
    let mut out = RgbImage::from_pixel(w, h, BACKGROUND);
    for t in tiles {
        let [x0, y0, x1, y1] = t.bounds;
        let px0 = ((x0 - ext[0]) * px_per_unit).round() as i64;
        let py0 = ((y0 - ext[1]) * px_per_unit).round() as i64;
        let px1 = ((x1 - ext[0]) * px_per_unit).round() as i64;
        let py1 = ((y1 - ext[1]) * px_per_unit).round() as i64;
        let (tw, th) = ((px1 - px0).max(1) as u32, (py1 - py0).max(1) as u32);
        let small = imageops::resize(&t.image, tw, th, FilterType::Triangle);
        imageops::replace(&mut out, &small, px0, py0);
    }
    Ok((out, ext))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn union_extent_covers_every_rectangle() {
        assert_eq!(union_extent([]), None);
        assert_eq!(
            union_extent([
                [0.0, 1.0, 2.0, 3.0],
                [-1.0, 2.0, 1.0, 5.0],
                [4.0, 4.0, 4.0, 4.0]
            ]),
            Some([-1.0, 1.0, 4.0, 5.0])
        );
    }

    fn solid(w: u32, h: u32, c: [u8; 3]) -> RgbImage {
        RgbImage::from_pixel(w, h, Rgb(c))
    }

    #[test]
    fn grid_frames_cells_in_their_colours() {
        let rows = vec![
            vec![
                (solid(40, 20, [0, 0, 0]), Mark::Query),
                (solid(10, 10, [9, 9, 9]), Mark::Positive),
            ],
            vec![(solid(10, 10, [9, 9, 9]), Mark::Wrong)],
        ];
        let g = grid(&rows, [20, 20]).unwrap();
        let pitch = 20 + 2 * FRAME_PX + GAP_PX;
        assert_eq!(g.dimensions(), (GAP_PX + 2 * pitch, GAP_PX + 2 * pitch));
        // Frame pixels.
        assert_eq!(*g.get_pixel(GAP_PX, GAP_PX), Mark::Query.colour());
        assert_eq!(
            *g.get_pixel(GAP_PX + pitch, GAP_PX),
            Mark::Positive.colour()
        );
        assert_eq!(*g.get_pixel(GAP_PX, GAP_PX + pitch), Mark::Wrong.colour());
        // The wide query is letterboxed: its centre is black, its top band
        // background.
        let c = GAP_PX + FRAME_PX;
        assert_eq!(*g.get_pixel(c + 10, c + 10), Rgb([0, 0, 0]));
        assert_eq!(*g.get_pixel(c + 10, c + 1), BACKGROUND);
        // The missing cell of row 2 stays background.
        assert_eq!(
            *g.get_pixel(GAP_PX + pitch + 5, GAP_PX + pitch + 5),
            BACKGROUND
        );
        assert!(grid(&[], [20, 20]).is_err());
        assert_eq!(
            grid(&rows, [30, 20]).unwrap().width(),
            GAP_PX + 2 * (30 + 2 * FRAME_PX + GAP_PX)
        );
    }

    #[test]
    fn mosaic_places_tiles_by_bounds() {
        let tiles = vec![
            PlacedTile {
                image: solid(8, 8, [255, 0, 0]),
                bounds: [0.0, 0.0, 10.0, 10.0],
            },
            PlacedTile {
                image: solid(8, 8, [0, 0, 255]),
                bounds: [10.0, 10.0, 20.0, 20.0],
            },
        ];
        let (m, ext) = mosaic(&tiles, 2.0).unwrap();
        assert_eq!(ext, [0.0, 0.0, 20.0, 20.0]);
        assert_eq!(m.dimensions(), (40, 40));
        assert_eq!(*m.get_pixel(5, 5), Rgb([255, 0, 0]));
        assert_eq!(*m.get_pixel(35, 35), Rgb([0, 0, 255]));
        assert_eq!(*m.get_pixel(35, 5), BACKGROUND);
        assert!(mosaic(&tiles, 0.0).is_err());
    }

    #[test]
    fn png_round_trips_atomically() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("sub").join("a.png");
        let img = solid(3, 2, [1, 2, 3]);
        write_png(&img, &p).unwrap();
        assert_eq!(read_rgb(&p).unwrap(), img);
        let e = read_rgb(&dir.path().join("missing.png"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing.png"), "{e}");
    }
}

/// Colour of a verified (inlier) match line.
const INLIER_COLOUR: Rgb<u8> = Rgb([44, 160, 44]);
/// Colour of a rejected (outlier) match line.
const OUTLIER_COLOUR: Rgb<u8> = Rgb([214, 39, 40]);

/// Half the size of the cross that marks a rejected match, pixels.
const CROSS_HALF_PX: f32 = 2.0;

/// One match to draw: a point in the left picture, one in the right, and
/// whether it was verified.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchLine {
    /// Pixel in the left picture (pixel-centre convention).
    pub left: [f32; 2],
    /// Pixel in the right picture.
    pub right: [f32; 2],
    /// Verified by the pose (drawn green, on top) or rejected (red).
    pub inlier: bool,
}

/// The two pictures side by side, both scaled to `height` pixels, with a
/// green line for each verified match and a red cross at both ends of each
/// rejected one, so a reader sees at a glance why a frame did or did not
/// localise. Deterministic.
pub fn matches_picture(
    left: &RgbImage,
    right: &RgbImage,
    lines: &[MatchLine],
    height: u32,
) -> Result<RgbImage> {
    if left.width() == 0
        || left.height() == 0
        || right.width() == 0
        || right.height() == 0
        || height == 0
    {
        return Err(Error::invalid(
            "matches picture",
            "an empty picture or height",
        ));
    }
    let scale_l = height as f32 / left.height() as f32;
    let scale_r = height as f32 / right.height() as f32;
    let wl = ((left.width() as f32 * scale_l).round() as u32).max(1);
    let wr = ((right.width() as f32 * scale_r).round() as u32).max(1);
    let l = imageops::resize(left, wl, height, FilterType::Triangle);
    let r = imageops::resize(right, wr, height, FilterType::Triangle);
    let mut out = RgbImage::from_pixel(wl + GAP_PX + wr, height, BACKGROUND);
    imageops::replace(&mut out, &l, 0, 0);
    imageops::replace(&mut out, &r, i64::from(wl + GAP_PX), 0);
    let offset = (wl + GAP_PX) as f32;
    // Rejected matches as small red crosses at both ends (lines would bury
    // the verified ones), verified ones as green lines on top.
    for pass_inliers in [false, true] {
        for m in lines.iter().filter(|m| m.inlier == pass_inliers) {
            let a = [(m.left[0] + 0.5) * scale_l, (m.left[1] + 0.5) * scale_l];
            let b = [
                (m.right[0] + 0.5) * scale_r + offset,
                (m.right[1] + 0.5) * scale_r,
            ];
            if m.inlier {
                draw_segment(&mut out, a, b, INLIER_COLOUR);
            } else {
                for p in [a, b] {
                    let r = CROSS_HALF_PX;
                    draw_segment(
                        &mut out,
                        [p[0] - r, p[1] - r],
                        [p[0] + r, p[1] + r],
                        OUTLIER_COLOUR,
                    );
                    draw_segment(
                        &mut out,
                        [p[0] - r, p[1] + r],
                        [p[0] + r, p[1] - r],
                        OUTLIER_COLOUR,
                    );
                }
            }
        }
    }
    Ok(out)
}

/// A one-pixel segment from `a` to `b` (clipped to the picture).
fn draw_segment(img: &mut RgbImage, a: [f32; 2], b: [f32; 2], colour: Rgb<u8>) {
    let steps = (b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil().max(1.0) as u32;
    for i in 0..=steps {
        let t = i as f32 / steps as f32;
        let x = a[0] + (b[0] - a[0]) * t;
        let y = a[1] + (b[1] - a[1]) * t;
        if x >= 0.0 && y >= 0.0 && (x as u32) < img.width() && (y as u32) < img.height() {
            img.put_pixel(x as u32, y as u32, colour);
        }
    }
}

#[cfg(test)]
mod match_picture_tests {
    use super::*;

    #[test]
    fn matches_picture_draws_lines_between_the_halves() {
        let left = RgbImage::from_pixel(20, 10, Rgb([0, 0, 0]));
        let right = RgbImage::from_pixel(10, 5, Rgb([0, 0, 0]));
        let lines = [
            MatchLine {
                left: [0.0, 4.5],
                right: [9.0, 2.0],
                inlier: true,
            },
            MatchLine {
                left: [19.0, 0.0],
                right: [0.0, 4.0],
                inlier: false,
            },
        ];
        let img = matches_picture(&left, &right, &lines, 10).unwrap();
        assert_eq!((img.width(), img.height()), (20 + GAP_PX + 20, 10));
        // The gap is crossed by the green line only; the rejected match is
        // a red cross at its ends.
        let gap_x = 20 + GAP_PX / 2;
        assert!((0..10).any(|y| *img.get_pixel(gap_x, y) == INLIER_COLOUR));
        assert!(!(0..10).any(|y| *img.get_pixel(gap_x, y) == OUTLIER_COLOUR));
        assert_eq!(*img.get_pixel(19, 0), OUTLIER_COLOUR);
        assert!(matches_picture(&left, &right, &lines, 0).is_err());
    }

    #[test]
    fn base64_matches_rfc_4648_vectors() {
        for (plain, coded) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(plain.as_bytes()), coded);
        }
        let img = RgbImage::from_pixel(8, 8, image::Rgb([10, 200, 30]));
        let uri = jpeg_data_uri(&img).unwrap();
        assert!(
            uri.starts_with("data:image/jpeg;base64,/9j/"),
            "{}",
            &uri[..40]
        );
    }
}
