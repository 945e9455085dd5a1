//! Procedural landscapes: a seeded, deterministic map of terrain, roads,
//! buildings, trees and forest, fields, grass, bare soil, paved areas and
//! water, generated on demand for any window.
//!
//! Every pixel is a pure function of `(seed, x, y)` (and, for the colour of
//! sub-pixel details such as lane markings and field stripes, of the
//! sampling GSD, which band-limits them), plus a few small global
//! structures computed once in [`ProceduralScene::new`]: the main-road
//! polylines with their cell index, and the thresholds that turn noise
//! fields into the requested class fractions. Buildings are generated per
//! lot from a hash of `(seed, lot)` when a window touches them. So windows
//! can be generated independently (tiles), two overlapping windows at the
//! same GSD agree bit for bit, and the memory used does not grow with the
//! map size beyond the road index.
//!
//! ## Layout
//!
//! * Terrain: fBm value noise (wavelength [`ProceduralParams::relief_wavelength_m`],
//!   amplitude [`ProceduralParams::relief_m`]), hill-shaded in the colour.
//! * Water: where the terrain is below a level chosen so that about
//!   [`ProceduralParams::water_fraction`] of the map is under it (lakes in
//!   the basins), with a flat surface at that level.
//! * Main roads: meandering polylines about every
//!   [`ProceduralParams::main_road_spacing_m`] in both directions, with lane
//!   markings; bridges over water.
//! * Urban districts (where an urban noise field is high, about
//!   [`ProceduralParams::urban_fraction`] of the map): 640 m districts, each
//!   with its own street-grid orientation and spacing; blocks split into lots
//!   with buildings (rectangles and L shapes aligned to the streets, flat or
//!   gable roofs, 4-40 m, with cast shadows), lawns, paved lots, parks and
//!   plazas.
//! * Rural land: irregular (Voronoi) parcels of forest (a noise field, about
//!   [`ProceduralParams::forest_fraction`] of the rural parcels), fields
//!   (striped, of varied orientation, period and colour), meadows and bare
//!   soil, separated by hedgerows.
//! * Trees: individual crowns (5-25 m, ellipsoidal caps in the DSM), dense
//!   in forest, scattered on grass, lawns and hedgerows; labelled `Forest`.
//!
//! The elevation is the surface (DSM): terrain plus buildings and trees.
//! The sun is fixed (azimuth [`SUN_AZIMUTH_DEG`], elevation
//! [`SUN_ELEVATION_DEG`]).

mod noise;
mod roads;

use crate::scene::{LandCover, MAX_WINDOW_PIXELS, Scene, SceneInfo, SceneWindow};
use crate::{Error, Result};
use noise::{fbm, fbm_d, hash3, mix, texture, unit};
use rayon::prelude::*;
use roads::RoadNet;
use serde::{Deserialize, Serialize};

/// Sun azimuth, degrees clockwise from north (south-east).
pub const SUN_AZIMUTH_DEG: f64 = 135.0;
/// Sun elevation above the horizon, degrees.
pub const SUN_ELEVATION_DEG: f64 = 50.0;

/// The valid native GSD range, metres per pixel.
const GSD_RANGE: (f64, f64) = (0.2, 1.0);
/// Largest map side, metres (bounds the road index).
const MAX_SIDE_M: f64 = 20_000.0;
/// Largest relief amplitude, metres.
const MAX_RELIEF_M: f64 = 500.0;
/// Highest object above the terrain (buildings, trees), metres.
const MAX_OBJECT_M: f64 = 40.0;
/// Octaves of the terrain noise.
const TERRAIN_OCTAVES: u32 = 6;
/// Samples per side of the grid used to calibrate the class thresholds.
const CALIBRATION_N: usize = 96;
/// Height of a bridge deck above the water, metres.
const BRIDGE_CLEARANCE_M: f64 = 3.0;
/// Wavelength and octaves of the urban-area noise.
const URBAN_WAVELENGTH_M: f64 = 700.0;
const URBAN_OCTAVES: u32 = 3;
/// Wavelength and octaves of the forest noise (sampled at parcel sites).
const FOREST_WAVELENGTH_M: f64 = 450.0;
const FOREST_OCTAVES: u32 = 3;
/// Side of an urban district (one street-grid orientation), metres.
const DISTRICT_M: f64 = 640.0;
/// Largest street-grid rotation, radians.
const MAX_DISTRICT_ANGLE: f64 = 0.7;
/// Half the width of a street, metres.
const STREET_HALF_M: f64 = 4.0;
/// Width of the sidewalks along streets, metres.
const SIDEWALK_M: f64 = 2.0;
/// Lot width range, metres.
const LOT_WIDTH_M: (f64, f64) = (14.0, 28.0);
/// Blocks deeper than twice this have two rows of lots.
const ROW_MIN_M: f64 = 24.0;
/// Building height range, metres.
const BUILDING_HEIGHT_M: (f64, f64) = (4.0, 40.0);
/// Buildings lower than this may have a gable roof.
const GABLE_MAX_HEIGHT_M: f64 = 14.0;
/// Free space between a building and a main road, metres.
const BUILDING_ROAD_CLEARANCE_M: f64 = 3.0;
/// Side of the rural parcel grid (Voronoi sites), metres.
const PARCEL_M: f64 = 150.0;
/// Half the width of hedgerows between rural parcels, metres.
const HEDGE_HALF_M: f64 = 1.5;
/// Side of the tree grid (one candidate crown per cell), metres.
const TREE_CELL_M: f64 = 7.0;
/// Crown radius range, metres.
const CROWN_RADIUS_M: (f64, f64) = (2.0, 4.5);
/// Tree height range, metres.
const TREE_HEIGHT_M: (f64, f64) = (5.0, 25.0);
/// Light from the sky when the sun does not reach (fraction).
const AMBIENT: f64 = 0.45;
/// Colour factor in cast shadows.
const SHADOW_FACTOR: f64 = 0.55;
/// Dash pattern of the centre line: dash length and period, metres.
const DASH_M: (f64, f64) = (3.0, 9.0);
/// Half width of lane markings, metres.
const MARKING_HALF_M: f64 = 0.1;
/// Lots cached per row of a window.
const LOT_CACHE: usize = 64;

/// Parameters of a procedural landscape. Fractions are approximate shares
/// (the noise thresholds are calibrated on a coarse grid of the extent).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ProceduralParams {
    /// Seed of everything.
    pub seed: u64,
    /// South-west corner of the map, metres.
    pub origin: [f64; 2],
    /// Map size (east, north), metres; each side at most 20 km.
    pub size_m: [f64; 2],
    /// Native ground sample distance, metres per pixel (0.2-1).
    pub gsd: f64,
    /// Terrain amplitude: the terrain lies within `±relief_m`, metres.
    pub relief_m: f64,
    /// Wavelength of the largest terrain undulations, metres.
    pub relief_wavelength_m: f64,
    /// Mean spacing of the main roads in each direction, metres (infinite:
    /// no main roads).
    pub main_road_spacing_m: f64,
    /// Mean street spacing (block size) in urban districts, metres.
    pub street_spacing_m: f64,
    /// Share of the map in urban districts.
    pub urban_fraction: f64,
    /// Share of urban lots with a building.
    pub building_density: f64,
    /// Share of the map under water.
    pub water_fraction: f64,
    /// Share of the rural parcels that are forest.
    pub forest_fraction: f64,
    /// Share of the open (non-forest) rural parcels that are fields.
    pub field_fraction: f64,
    /// Share of the open rural parcels that are bare soil (the rest is
    /// meadow).
    pub bare_fraction: f64,
}

impl Default for ProceduralParams {
    fn default() -> Self {
        Self {
            seed: 0,
            origin: [0.0, 0.0],
            size_m: [2000.0, 2000.0],
            gsd: 0.5,
            relief_m: 25.0,
            relief_wavelength_m: 900.0,
            main_road_spacing_m: 700.0,
            street_spacing_m: 110.0,
            urban_fraction: 0.25,
            building_density: 0.75,
            water_fraction: 0.07,
            forest_fraction: 0.3,
            field_fraction: 0.6,
            bare_fraction: 0.1,
        }
    }
}

impl ProceduralParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> Result<()> {
        let p = self;
        if !p.origin.iter().all(|v| v.is_finite()) {
            return Err(Error::params(format!(
                "origin {:?} must be finite",
                p.origin
            )));
        }
        if !p
            .size_m
            .iter()
            .all(|&v| v.is_finite() && v > 0.0 && v <= MAX_SIDE_M)
        {
            return Err(Error::params(format!(
                "size_m {:?} must be positive and at most {MAX_SIDE_M} m per side",
                p.size_m
            )));
        }
        if !(p.gsd >= GSD_RANGE.0 && p.gsd <= GSD_RANGE.1) {
            return Err(Error::params(format!(
                "gsd {} must be within {}..{} m/px",
                p.gsd, GSD_RANGE.0, GSD_RANGE.1
            )));
        }
        if !(p.relief_m >= 0.0 && p.relief_m <= MAX_RELIEF_M) {
            return Err(Error::params(format!(
                "relief_m {} must be within 0..{MAX_RELIEF_M}",
                p.relief_m
            )));
        }
        if !(p.relief_wavelength_m.is_finite() && p.relief_wavelength_m >= 10.0) {
            return Err(Error::params(format!(
                "relief_wavelength_m {} must be at least 10 m",
                p.relief_wavelength_m
            )));
        }
        if p.main_road_spacing_m.is_nan() || p.main_road_spacing_m < 100.0 {
            return Err(Error::params(format!(
                "main_road_spacing_m {} must be at least 100 m (infinite for none)",
                p.main_road_spacing_m
            )));
        }
        if !(p.street_spacing_m >= 40.0 && p.street_spacing_m <= 400.0) {
            return Err(Error::params(format!(
                "street_spacing_m {} must be within 40..400 m",
                p.street_spacing_m
            )));
        }
        for (name, v) in [
            ("urban_fraction", p.urban_fraction),
            ("building_density", p.building_density),
            ("water_fraction", p.water_fraction),
            ("forest_fraction", p.forest_fraction),
            ("field_fraction", p.field_fraction),
            ("bare_fraction", p.bare_fraction),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(Error::params(format!("{name} {v} must be within 0..1")));
            }
        }
        if p.field_fraction + p.bare_fraction > 1.0 {
            return Err(Error::params(format!(
                "field_fraction {} + bare_fraction {} exceed 1",
                p.field_fraction, p.bare_fraction
            )));
        }
        Ok(())
    }
}

/// Sub-seeds of the independent fields.
#[derive(Debug, Clone, Copy)]
struct Seeds {
    terrain: u64,
    urban: u64,
    forest: u64,
    district: u64,
    lot: u64,
    parcel: u64,
    tree: u64,
    tex: u64,
}

impl Seeds {
    fn new(seed: u64) -> Self {
        let s = |k: u64| mix(seed ^ mix(k));
        Self {
            terrain: s(1),
            urban: s(2),
            forest: s(3),
            district: s(4),
            lot: s(5),
            parcel: s(6),
            tree: s(7),
            tex: s(8),
        }
    }
}

/// A procedural landscape (see the module documentation).
#[derive(Debug, Clone)]
pub struct ProceduralScene {
    params: ProceduralParams,
    info: SceneInfo,
    seeds: Seeds,
    /// Water surface level, metres (`-inf`: no water).
    water_level: f64,
    urban_thr: f64,
    forest_thr: f64,
    roads: RoadNet,
    sun: [f64; 3],
    /// Horizontal shadow length per metre of height.
    shadow_per_m: f64,
}

/// One sampled point.
#[derive(Debug, Clone, Copy)]
struct Px {
    rgb: [f64; 3],
    z: f64,
    label: LandCover,
}

/// A building in block-local coordinates `(a, b)`.
#[derive(Debug, Clone, Copy)]
struct Building {
    /// Up to two rectangles `[a0, b0, a1, b1]`.
    rects: [[f64; 4]; 2],
    n_rects: usize,
    /// Base (max terrain under the footprint) and eave height.
    base: f64,
    height: f64,
    /// Gable rise (0: flat roof) and ridge direction.
    rise: f64,
    ridge_along_a: bool,
    roof: [f64; 3],
}

impl Building {
    fn contains(&self, a: f64, b: f64) -> Option<usize> {
        self.rects
            .iter()
            .take(self.n_rects)
            .position(|r| a >= r[0] && a < r[2] && b >= r[1] && b < r[3])
    }

    /// Roof elevation and local gradient at `(a, b)` inside rectangle `i`.
    fn roof_at(&self, i: usize, a: f64, b: f64) -> (f64, f64, f64) {
        let top = self.base + self.height;
        if i != 0 || self.rise <= 0.0 {
            return (top, 0.0, 0.0);
        }
        let r = self.rects[0];
        let (lo, hi, p) = if self.ridge_along_a {
            (r[1], r[3], b)
        } else {
            (r[0], r[2], a)
        };
        let (mid, half) = (0.5 * (lo + hi), 0.5 * (hi - lo));
        let off = (p - mid) / half;
        let z = top + self.rise * (1.0 - off.abs());
        let g = -self.rise / half * off.signum();
        if self.ridge_along_a {
            (z, 0.0, g)
        } else {
            (z, g, 0.0)
        }
    }
}

/// The street frame of the district holding a point.
#[derive(Debug, Clone, Copy)]
struct District {
    di: i64,
    dj: i64,
    cos: f64,
    sin: f64,
    centre: [f64; 2],
    pitch: [f64; 2],
    offset: [f64; 2],
}

impl District {
    fn world(&self, u: f64, v: f64) -> [f64; 2] {
        [
            self.centre[0] + u * self.cos - v * self.sin,
            self.centre[1] + u * self.sin + v * self.cos,
        ]
    }
}

/// Identity of a lot and its block frame.
#[derive(Debug, Clone, Copy)]
struct LotKey {
    block: [i64; 2],
    row: usize,
    k: usize,
}

/// A small direct-mapped cache of lot buildings (pure function memo).
struct LotCache {
    slots: Vec<Option<(u64, Option<Building>)>>,
}

impl LotCache {
    fn new() -> Self {
        Self {
            slots: vec![None; LOT_CACHE],
        }
    }
}

/// Box-filter coverage of a pixel of size `gsd` centred at signed
/// distance `d` from a line of half width `half`.
fn coverage(d: f64, half: f64, gsd: f64) -> f64 {
    let lo = (d - 0.5 * gsd).max(-half);
    let hi = (d + 0.5 * gsd).min(half);
    ((hi - lo) / gsd).clamp(0.0, 1.0)
}

fn lerp3(a: [f64; 3], b: [f64; 3], t: f64) -> [f64; 3] {
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale3(a: [f64; 3], s: f64) -> [f64; 3] {
    [a[0] * s, a[1] * s, a[2] * s]
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() || q <= 0.0 {
        return f64::NEG_INFINITY;
    }
    if q >= 1.0 {
        return f64::INFINITY;
    }
    v.sort_by(f64::total_cmp);
    let i = ((v.len() as f64 * q) as usize).min(v.len() - 1);
    v[i]
}

const ROOF_COLOURS: [[f64; 3]; 8] = [
    [168.0, 82.0, 62.0],
    [82.0, 82.0, 88.0],
    [172.0, 170.0, 164.0],
    [122.0, 92.0, 72.0],
    [212.0, 208.0, 200.0],
    [112.0, 124.0, 110.0],
    [92.0, 102.0, 118.0],
    [124.0, 52.0, 46.0],
];
const FIELD_COLOURS: [[f64; 3]; 7] = [
    [198.0, 178.0, 110.0],
    [108.0, 140.0, 62.0],
    [150.0, 168.0, 88.0],
    [132.0, 102.0, 72.0],
    [100.0, 80.0, 60.0],
    [208.0, 198.0, 72.0],
    [170.0, 150.0, 96.0],
];
const GRASS: [f64; 3] = [92.0, 128.0, 58.0];
const BARE: [f64; 3] = [168.0, 142.0, 110.0];
const FOREST_FLOOR: [f64; 3] = [46.0, 60.0, 33.0];
const CROWN: [f64; 3] = [50.0, 92.0, 42.0];
const WATER: [f64; 3] = [38.0, 62.0, 72.0];
const ASPHALT: [f64; 3] = [82.0, 82.0, 86.0];
const STREET: [f64; 3] = [98.0, 98.0, 102.0];
const PAVED: [f64; 3] = [150.0, 147.0, 140.0];
const MARKING: [f64; 3] = [228.0, 228.0, 222.0];

impl ProceduralScene {
    /// Builds the global structures (road network, class thresholds) of a
    /// landscape.
    pub fn new(params: ProceduralParams) -> Result<Self> {
        params.validate()?;
        let seeds = Seeds::new(params.seed);
        let min = params.origin;
        let max = [min[0] + params.size_m[0], min[1] + params.size_m[1]];
        let n = CALIBRATION_N;
        let mut terrain = Vec::with_capacity(n * n);
        let mut urban = Vec::with_capacity(n * n);
        let mut forest = Vec::with_capacity(n * n);
        for j in 0..n {
            for i in 0..n {
                let x = min[0] + (i as f64 + 0.5) / n as f64 * params.size_m[0];
                let y = min[1] + (j as f64 + 0.5) / n as f64 * params.size_m[1];
                terrain.push(
                    fbm_d(
                        seeds.terrain,
                        x,
                        y,
                        params.relief_wavelength_m,
                        TERRAIN_OCTAVES,
                    )
                    .0,
                );
                urban.push(fbm(seeds.urban, x, y, URBAN_WAVELENGTH_M, URBAN_OCTAVES));
                forest.push(fbm(seeds.forest, x, y, FOREST_WAVELENGTH_M, FOREST_OCTAVES));
            }
        }
        let water_level = params.relief_m * quantile(terrain, params.water_fraction);
        let urban_thr = quantile(urban, 1.0 - params.urban_fraction);
        let forest_thr = quantile(forest, 1.0 - params.forest_fraction);
        let roads = RoadNet::generate(params.seed, min, max, params.main_road_spacing_m);
        let (az, el) = (SUN_AZIMUTH_DEG.to_radians(), SUN_ELEVATION_DEG.to_radians());
        let sun = [az.sin() * el.cos(), az.cos() * el.cos(), el.sin()];
        let low = if water_level.is_finite() {
            water_level.max(-params.relief_m)
        } else {
            -params.relief_m
        };
        let info = SceneInfo {
            name: format!("procedural seed {}", params.seed),
            min,
            max,
            gsd: params.gsd,
            height_range: (low, params.relief_m + MAX_OBJECT_M),
            crs: None,
            has_labels: true,
        };
        Ok(Self {
            params,
            info,
            seeds,
            water_level,
            urban_thr,
            forest_thr,
            roads,
            sun,
            shadow_per_m: 1.0 / el.tan(),
        })
    }

    /// The parameters the scene was built from.
    pub fn params(&self) -> &ProceduralParams {
        &self.params
    }

    /// Terrain height and gradient (no objects).
    fn terrain(&self, x: f64, y: f64) -> (f64, f64, f64) {
        let r = self.params.relief_m;
        let (v, gx, gy) = fbm_d(
            self.seeds.terrain,
            x,
            y,
            self.params.relief_wavelength_m,
            TERRAIN_OCTAVES,
        );
        (r * v, r * gx, r * gy)
    }

    fn is_urban(&self, x: f64, y: f64) -> bool {
        fbm(self.seeds.urban, x, y, URBAN_WAVELENGTH_M, URBAN_OCTAVES) > self.urban_thr
    }

    /// Hill-shading factor of a surface gradient (1 on flat ground).
    fn shade(&self, gx: f64, gy: f64) -> f64 {
        let n = [-gx, -gy, 1.0];
        let len = (n[0] * n[0] + n[1] * n[1] + 1.0).sqrt();
        let d = (n[0] * self.sun[0] + n[1] * self.sun[1] + n[2] * self.sun[2]) / len;
        let f = (d / self.sun[2]).clamp(0.0, 1.6);
        AMBIENT + (1.0 - AMBIENT) * f
    }

    /// One point of the scene. `colour = false` skips the colour (the
    /// elevation and label are computed exactly as with it).
    fn sample(&self, x: f64, y: f64, gsd: f64, colour: bool, cache: &mut LotCache) -> Px {
        let (t, gx, gy) = self.terrain(x, y);
        if let Some(r) = self.roads.query(x, y, 0.0) {
            let z = if t < self.water_level {
                self.water_level + BRIDGE_CLEARANCE_M
            } else {
                t
            };
            let mut rgb = [0.0; 3];
            if colour {
                let tex = texture(self.seeds.tex, x, y, 1.6, 3, gsd);
                rgb = scale3(ASPHALT, 1.0 + 0.08 * tex);
                let dash = if r.along.rem_euclid(DASH_M.1) < DASH_M.0 {
                    1.0
                } else {
                    0.0
                };
                let centre = dash * coverage(r.dist, MARKING_HALF_M, gsd);
                let edge = coverage(r.dist - (r.half_width - 0.5), MARKING_HALF_M, gsd);
                rgb = lerp3(rgb, MARKING, (centre + edge).min(1.0));
                rgb = scale3(rgb, self.shade(gx, gy));
            }
            return Px {
                rgb,
                z,
                label: LandCover::Road,
            };
        }
        if t < self.water_level {
            let mut rgb = [0.0; 3];
            if colour {
                let depth = ((self.water_level - t) / 4.0).min(1.0);
                let tex = texture(self.seeds.tex ^ 0x77, x, y, 6.0, 2, gsd);
                rgb = scale3(WATER, (1.0 - 0.3 * depth) * (1.0 + 0.02 * tex));
                rgb[1] += 12.0 * (1.0 - depth);
            }
            return Px {
                rgb,
                z: self.water_level,
                label: LandCover::Water,
            };
        }
        if self.is_urban(x, y) {
            self.urban(x, y, t, [gx, gy], gsd, colour, cache)
        } else {
            self.rural(x, y, t, [gx, gy], gsd, colour)
        }
    }

    fn district(&self, x: f64, y: f64) -> District {
        let di = (x / DISTRICT_M).floor() as i64;
        let dj = (y / DISTRICT_M).floor() as i64;
        let h = |k: u64| unit(hash3(self.seeds.district, di, dj, k));
        let theta = (h(0) - 0.5) * 2.0 * MAX_DISTRICT_ANGLE;
        let s = self.params.street_spacing_m;
        let pitch = [s * (0.8 + 0.5 * h(1)), s * (0.6 + 0.5 * h(2))];
        District {
            di,
            dj,
            cos: theta.cos(),
            sin: theta.sin(),
            centre: [
                (di as f64 + 0.5) * DISTRICT_M,
                (dj as f64 + 0.5) * DISTRICT_M,
            ],
            pitch,
            offset: [h(3) * pitch[0], h(4) * pitch[1]],
        }
    }

    /// Lot layout of a block: lot width, lot count, rows, row depth.
    fn block_layout(&self, d: &District, block: [i64; 2]) -> (f64, usize, usize, f64, u64) {
        let hb = hash3(
            self.seeds.lot ^ mix(((d.di as u64) << 32) ^ (d.dj as u64)),
            block[0],
            block[1],
            0,
        );
        let len_a = d.pitch[0] - 2.0 * STREET_HALF_M;
        let len_b = d.pitch[1] - 2.0 * STREET_HALF_M;
        let lw0 = LOT_WIDTH_M.0 + (LOT_WIDTH_M.1 - LOT_WIDTH_M.0) * unit(mix(hb));
        let n = ((len_a / lw0).floor() as usize).max(1);
        let rows = if len_b > 2.0 * ROW_MIN_M { 2 } else { 1 };
        (len_a / n as f64, n, rows, len_b / rows as f64, hb)
    }

    /// Block-local `(a, b)` to world.
    fn block_world(&self, d: &District, block: [i64; 2], a: f64, b: f64) -> [f64; 2] {
        let u = d.offset[0] + block[0] as f64 * d.pitch[0] + STREET_HALF_M + a;
        let v = d.offset[1] + block[1] as f64 * d.pitch[1] + STREET_HALF_M + b;
        d.world(u, v)
    }

    /// The building of a lot (pure function of the lot, memoised).
    fn lot_building(&self, d: &District, key: LotKey, cache: &mut LotCache) -> Option<Building> {
        let id = mix(hash3(
            self.seeds.lot ^ mix(((d.di as u64) << 32) ^ (d.dj as u64)),
            key.block[0],
            key.block[1],
            ((key.row as u64) << 32) | key.k as u64,
        ));
        let slot = (id as usize) % LOT_CACHE;
        if let Some(Some((k, b))) = cache.slots.get(slot)
            && *k == id
        {
            return *b;
        }
        let b = self.make_building(d, key, id);
        if let Some(s) = cache.slots.get_mut(slot) {
            *s = Some((id, b));
        }
        b
    }

    fn make_building(&self, d: &District, key: LotKey, id: u64) -> Option<Building> {
        let (lw, _n, rows, rd, hb) = self.block_layout(d, key.block);
        let mut rng = noise::SplitMix(id);
        if unit(mix(hb ^ 0xB10C)) < BLOCK_PARK_SHARE + BLOCK_PLAZA_SHARE {
            return None;
        }
        if rng.range(0.0, 1.0) >= self.params.building_density {
            return None;
        }
        let setback = rng.range(2.0, 7.0) + SIDEWALK_M;
        let side = rng.range(1.0, 3.0);
        let width = lw - 2.0 * side;
        let max_depth = (rd - setback - 2.0).min(25.0);
        if width < 6.0 || max_depth < 8.0 {
            return None;
        }
        let depth = rng.range(8.0, max_depth);
        let a0 = key.k as f64 * lw + side;
        let back = key.row + 1 == rows && rows == 2;
        let row0 = key.row as f64 * rd;
        let (b0, b1) = if back {
            (row0 + rd - setback - depth, row0 + rd - setback)
        } else {
            (row0 + setback, row0 + setback + depth)
        };
        let mut rects = [[a0, b0, a0 + width, b1], [0.0; 4]];
        let mut n_rects = 1;
        let spare = rd - setback - depth - 1.0;
        if rng.range(0.0, 1.0) < 0.3 && spare > 4.0 {
            let wing_w = width * rng.range(0.3, 0.5);
            let ext = rng.range(4.0, spare.min(15.0));
            let left = rng.range(0.0, 1.0) < 0.5;
            let (wa0, wa1) = if left {
                (a0, a0 + wing_w)
            } else {
                (a0 + width - wing_w, a0 + width)
            };
            rects[1] = if back {
                [wa0, b0 - ext, wa1, b0]
            } else {
                [wa0, b1, wa1, b1 + ext]
            };
            n_rects = 2;
        }
        let r = rng.range(0.0, 1.0);
        let height = BUILDING_HEIGHT_M.0 + (BUILDING_HEIGHT_M.1 - BUILDING_HEIGHT_M.0) * r * r * r;
        let mut base = f64::NEG_INFINITY;
        for rect in rects.iter().take(n_rects) {
            for (a, b) in [
                (rect[0], rect[1]),
                (rect[2], rect[1]),
                (rect[0], rect[3]),
                (rect[2], rect[3]),
                (0.5 * (rect[0] + rect[2]), 0.5 * (rect[1] + rect[3])),
            ] {
                let [x, y] = self.block_world(d, key.block, a, b);
                let inside = x >= d.di as f64 * DISTRICT_M
                    && x < (d.di + 1) as f64 * DISTRICT_M
                    && y >= d.dj as f64 * DISTRICT_M
                    && y < (d.dj + 1) as f64 * DISTRICT_M;
                if !inside || !self.is_urban(x, y) {
                    return None;
                }
                if self.roads.query(x, y, BUILDING_ROAD_CLEARANCE_M).is_some() {
                    return None;
                }
                let t = self.terrain(x, y).0;
                if t < self.water_level + 0.5 {
                    return None;
                }
                base = base.max(t);
            }
        }
        let (rise, ridge_along_a) =
            if n_rects == 1 && height < GABLE_MAX_HEIGHT_M && rng.range(0.0, 1.0) < 0.6 {
                let w = rects[0][2] - rects[0][0];
                let h = rects[0][3] - rects[0][1];
                let along_a = w >= h;
                (0.5 * w.min(h) * rng.range(0.35, 0.75), along_a)
            } else {
                (0.0, true)
            };
        let roof = ROOF_COLOURS[(rng.next_u64() % ROOF_COLOURS.len() as u64) as usize];
        let roof = scale3(roof, rng.range(0.85, 1.15));
        Some(Building {
            rects,
            n_rects,
            base,
            height,
            rise,
            ridge_along_a,
            roof,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn urban(
        &self,
        x: f64,
        y: f64,
        t: f64,
        grad: [f64; 2],
        gsd: f64,
        colour: bool,
        cache: &mut LotCache,
    ) -> Px {
        let d = self.district(x, y);
        let (dx, dy) = (x - d.centre[0], y - d.centre[1]);
        let u = dx * d.cos + dy * d.sin;
        let v = -dx * d.sin + dy * d.cos;
        let bu = ((u - d.offset[0]) / d.pitch[0]).floor();
        let bv = ((v - d.offset[1]) / d.pitch[1]).floor();
        let fu = u - d.offset[0] - bu * d.pitch[0];
        let fv = v - d.offset[1] - bv * d.pitch[1];
        let in_street = |f: f64, p: f64| f < STREET_HALF_M || f > p - STREET_HALF_M;
        if in_street(fu, d.pitch[0]) || in_street(fv, d.pitch[1]) {
            let mut rgb = [0.0; 3];
            if colour {
                let tex = texture(self.seeds.tex, x, y, 1.6, 3, gsd);
                rgb = scale3(STREET, (1.0 + 0.08 * tex) * self.shade(grad[0], grad[1]));
            }
            return Px {
                rgb,
                z: t,
                label: LandCover::Road,
            };
        }
        let block = [bu as i64, bv as i64];
        let (a, b) = (fu - STREET_HALF_M, fv - STREET_HALF_M);
        let (lw, n, rows, rd, hb) = self.block_layout(&d, block);
        let k = ((a / lw).floor().max(0.0) as usize).min(n - 1);
        let row = ((b / rd).floor().max(0.0) as usize).min(rows - 1);
        let key = LotKey { block, row, k };
        let kind = unit(mix(hb ^ 0xB10C));
        let park = kind < BLOCK_PARK_SHARE;
        let plaza = !park && kind < BLOCK_PARK_SHARE + BLOCK_PLAZA_SHARE;
        if !park
            && !plaza
            && let Some(bld) = self.lot_building(&d, key, cache)
            && let Some(i) = bld.contains(a, b)
        {
            let (z, ga, gb) = bld.roof_at(i, a, b);
            let mut rgb = [0.0; 3];
            if colour {
                let tex = texture(self.seeds.tex ^ 0x5, x, y, 2.0, 3, gsd);
                let (wgx, wgy) = (ga * d.cos - gb * d.sin, ga * d.sin + gb * d.cos);
                rgb = scale3(bld.roof, (1.0 + 0.06 * tex) * self.shade(wgx, wgy));
            }
            return Px {
                rgb,
                z,
                label: LandCover::Building,
            };
        }
        // Ground of the lot: sidewalk, lawn, paved lot, park or plaza.
        let len_a = d.pitch[0] - 2.0 * STREET_HALF_M;
        let len_b = d.pitch[1] - 2.0 * STREET_HALF_M;
        let sidewalk =
            a < SIDEWALK_M || b < SIDEWALK_M || a > len_a - SIDEWALK_M || b > len_b - SIDEWALK_M;
        let lot_hash = hash3(self.seeds.lot ^ hb, k as i64, row as i64, 9);
        let lawn = !sidewalk && !plaza && (park || unit(lot_hash) < URBAN_LAWN_SHARE);
        let tree_density = if park {
            0.3
        } else if lawn {
            0.12
        } else {
            0.0
        };
        let mut label = if lawn {
            LandCover::Grass
        } else {
            LandCover::Paved
        };
        let (mut z, mut rgb, mut sgrad) = (t, [0.0; 3], grad);
        let tree = if tree_density > 0.0 {
            self.tree(x, y, t, tree_density)
        } else {
            None
        };
        if let Some((tz, tg, tint)) = tree {
            label = LandCover::Forest;
            z = tz;
            sgrad = [grad[0] + tg[0], grad[1] + tg[1]];
            if colour {
                rgb = scale3(CROWN, tint);
            }
        } else if colour {
            let tex = texture(self.seeds.tex ^ 0x9, x, y, 3.0, 3, gsd);
            rgb = if lawn {
                scale3(GRASS, 1.05 + 0.1 * tex)
            } else {
                scale3(PAVED, 1.0 + 0.06 * tex)
            };
        }
        if colour {
            rgb = scale3(rgb, self.shade(sgrad[0], sgrad[1]));
            if !park && !plaza && self.in_building_shadow(&d, key, (lw, n, rows), a, b, z, cache) {
                rgb = scale3(rgb, SHADOW_FACTOR);
            }
        }
        Px { rgb, z, label }
    }

    /// Whether a building of this or a neighbouring lot of the block hides
    /// the sun from a point at elevation `z`.
    #[allow(clippy::too_many_arguments)]
    fn in_building_shadow(
        &self,
        d: &District,
        key: LotKey,
        layout: (f64, usize, usize),
        a: f64,
        b: f64,
        z: f64,
        cache: &mut LotCache,
    ) -> bool {
        let (_lw, n, rows) = layout;
        // Sun direction in block-local axes.
        let (sx, sy) = (self.sun[0], self.sun[1]);
        let h = sx.hypot(sy);
        let sa = (sx * d.cos + sy * d.sin) / h;
        let sb = (-sx * d.sin + sy * d.cos) / h;
        for row in 0..rows {
            for k in key.k.saturating_sub(1)..=(key.k + 1).min(n - 1) {
                let lk = LotKey {
                    block: key.block,
                    row,
                    k,
                };
                let Some(bld) = self.lot_building(d, lk, cache) else {
                    continue;
                };
                let top = bld.base + bld.height + 0.5 * bld.rise;
                if top <= z {
                    continue;
                }
                let reach = (top - z) * self.shadow_per_m;
                for r in bld.rects.iter().take(bld.n_rects) {
                    if ray_hits_rect(a, b, sa, sb, r, reach) {
                        return true;
                    }
                }
            }
        }
        false
    }

    /// The highest tree crown over `(x, y)` among candidates present with
    /// probability `density`: elevation, gradient and colour tint.
    fn tree(&self, x: f64, y: f64, t: f64, density: f64) -> Option<(f64, [f64; 2], f64)> {
        let ci = (x / TREE_CELL_M).floor() as i64;
        let cj = (y / TREE_CELL_M).floor() as i64;
        let mut best: Option<(f64, [f64; 2], f64)> = None;
        for j in cj - 1..=cj + 1 {
            for i in ci - 1..=ci + 1 {
                let h = hash3(self.seeds.tree, i, j, 0);
                if unit(h) >= density {
                    continue;
                }
                let h1 = mix(h);
                let h2 = mix(h1);
                let h3 = mix(h2);
                let h4 = mix(h3);
                let px = (i as f64 + 0.15 + 0.7 * unit(h1)) * TREE_CELL_M;
                let py = (j as f64 + 0.15 + 0.7 * unit(h2)) * TREE_CELL_M;
                let r = CROWN_RADIUS_M.0 + (CROWN_RADIUS_M.1 - CROWN_RADIUS_M.0) * unit(h3);
                let (ex, ey) = (x - px, y - py);
                let d2 = ex * ex + ey * ey;
                if d2 >= r * r {
                    continue;
                }
                let height = TREE_HEIGHT_M.0 + (TREE_HEIGHT_M.1 - TREE_HEIGHT_M.0) * unit(h4);
                let depth = (0.6 * height).min(1.2 * r);
                let q = (1.0 - d2 / (r * r)).sqrt();
                let z = t + height - depth * (1.0 - q);
                if best.is_none_or(|b| z > b.0) {
                    let dist = d2.sqrt();
                    let slope = depth * dist / (r * r) / q.max(0.2);
                    let g = if dist > 0.0 {
                        [-slope * ex / dist, -slope * ey / dist]
                    } else {
                        [0.0, 0.0]
                    };
                    let tint = 0.8 + 0.4 * unit(mix(h4));
                    best = Some((z, g, tint));
                }
            }
        }
        best
    }

    fn rural(&self, x: f64, y: f64, t: f64, grad: [f64; 2], gsd: f64, colour: bool) -> Px {
        let gi = (x / PARCEL_M).floor() as i64;
        let gj = (y / PARCEL_M).floor() as i64;
        let mut sites = [([0.0f64; 2], 0i64, 0i64); 9];
        let mut best = 0;
        let mut best_d2 = f64::INFINITY;
        let mut idx = 0;
        for j in gj - 1..=gj + 1 {
            for i in gi - 1..=gi + 1 {
                let h = hash3(self.seeds.parcel, i, j, 0);
                let s = [
                    (i as f64 + 0.1 + 0.8 * unit(h)) * PARCEL_M,
                    (j as f64 + 0.1 + 0.8 * unit(mix(h))) * PARCEL_M,
                ];
                let d2 = (x - s[0]).powi(2) + (y - s[1]).powi(2);
                if let Some(e) = sites.get_mut(idx) {
                    *e = (s, i, j);
                }
                if d2 < best_d2 {
                    best_d2 = d2;
                    best = idx;
                }
                idx += 1;
            }
        }
        let (site, pi, pj) = sites[best];
        let mut edge = f64::INFINITY;
        for (k, (o, _, _)) in sites.iter().enumerate() {
            if k == best {
                continue;
            }
            let sep = (o[0] - site[0]).hypot(o[1] - site[1]);
            if sep > 0.0 {
                let d_o = (x - o[0]).powi(2) + (y - o[1]).powi(2);
                edge = edge.min((d_o - best_d2) / (2.0 * sep));
            }
        }
        let ph = hash3(self.seeds.parcel, pi, pj, 1);
        let forest = fbm(
            self.seeds.forest,
            site[0],
            site[1],
            FOREST_WAVELENGTH_M,
            FOREST_OCTAVES,
        ) > self.forest_thr;
        let r = unit(ph);
        let class = if forest {
            LandCover::Forest
        } else if r < self.params.field_fraction {
            LandCover::Field
        } else if r < self.params.field_fraction + self.params.bare_fraction {
            LandCover::Bare
        } else {
            LandCover::Grass
        };
        let hedge = class != LandCover::Forest && edge < HEDGE_HALF_M;
        let density = if class == LandCover::Forest {
            0.9
        } else if hedge {
            0.35
        } else if class == LandCover::Grass {
            0.03
        } else {
            0.0
        };
        if density > 0.0
            && let Some((z, g, tint)) = self.tree(x, y, t, density)
        {
            let mut rgb = [0.0; 3];
            if colour {
                rgb = scale3(CROWN, tint * self.shade(grad[0] + g[0], grad[1] + g[1]));
            }
            return Px {
                rgb,
                z,
                label: LandCover::Forest,
            };
        }
        let label = if hedge { LandCover::Grass } else { class };
        let mut rgb = [0.0; 3];
        if colour {
            let tex = texture(self.seeds.tex ^ 0x13, x, y, 4.0, 3, gsd);
            rgb = match label {
                LandCover::Forest => scale3(FOREST_FLOOR, 1.0 + 0.15 * tex),
                LandCover::Field => self.field_colour(x, y, ph, gsd, tex),
                LandCover::Bare => scale3(BARE, 1.0 + 0.1 * tex),
                _ => {
                    let patch = fbm(self.seeds.tex ^ 0x21, x, y, 40.0, 2);
                    scale3(GRASS, 1.0 + 0.12 * patch + 0.06 * tex)
                }
            };
            rgb = scale3(rgb, self.shade(grad[0], grad[1]));
        }
        Px { rgb, z: t, label }
    }

    /// Striped field texture of parcel hash `ph`.
    fn field_colour(&self, x: f64, y: f64, ph: u64, gsd: f64, tex: f64) -> [f64; 3] {
        let h1 = mix(ph);
        let h2 = mix(h1);
        let h3 = mix(h2);
        let theta = unit(h1) * std::f64::consts::PI;
        let period = 1.5 + 4.5 * unit(h2);
        let amp = 0.08 + 0.17 * unit(h3);
        let base = FIELD_COLOURS[(mix(h3) % FIELD_COLOURS.len() as u64) as usize];
        let s = x * theta.cos() + y * theta.sin();
        let att = ((period - 2.0 * gsd) / (2.0 * gsd)).clamp(0.0, 1.0);
        let stripe = att * (std::f64::consts::TAU * s / period).sin();
        let tram = 20.0;
        let dt = s.rem_euclid(tram);
        let tram_cov = coverage(dt.min(tram - dt), 0.3, gsd);
        let patch = fbm(self.seeds.tex ^ 0x31, x, y, 30.0, 2);
        scale3(
            base,
            (1.0 + amp * stripe + 0.08 * patch + 0.04 * tex) * (1.0 - 0.3 * tram_cov),
        )
    }
}

/// Share of urban blocks that are parks, and plazas/parking.
const BLOCK_PARK_SHARE: f64 = 0.08;
const BLOCK_PLAZA_SHARE: f64 = 0.05;
/// Share of the building-free lots that are lawns (the rest is paved).
const URBAN_LAWN_SHARE: f64 = 0.65;

/// Whether the ray `(a, b) + s (sa, sb)`, `0 <= s < reach`, meets the
/// rectangle `[a0, b0, a1, b1]` (slab test).
fn ray_hits_rect(a: f64, b: f64, sa: f64, sb: f64, r: &[f64; 4], reach: f64) -> bool {
    let mut lo = 0.0f64;
    let mut hi = reach;
    for (p, dir, min, max) in [(a, sa, r[0], r[2]), (b, sb, r[1], r[3])] {
        if dir.abs() < 1e-12 {
            if p < min || p >= max {
                return false;
            }
        } else {
            let t0 = (min - p) / dir;
            let t1 = (max - p) / dir;
            lo = lo.max(t0.min(t1));
            hi = hi.min(t0.max(t1));
        }
    }
    lo < hi
}

fn to_u8(v: f64) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

impl Scene for ProceduralScene {
    fn info(&self) -> &SceneInfo {
        &self.info
    }

    fn window(&self, min: [f64; 2], max: [f64; 2], gsd: f64) -> Result<SceneWindow> {
        let (origin, width, height) = SceneWindow::grid(min, max, gsd, MAX_WINDOW_PIXELS)?;
        let n = width * height;
        let mut rgb = vec![[0u8; 3]; n];
        let mut elevation = vec![f32::NAN; n];
        let mut labels = vec![LandCover::Unknown as u8; n];
        if width > 0 {
            rgb.par_chunks_mut(width)
                .zip(elevation.par_chunks_mut(width))
                .zip(labels.par_chunks_mut(width))
                .enumerate()
                .for_each(|(row, ((rgb_row, z_row), l_row))| {
                    let mut cache = LotCache::new();
                    let y = origin[1] - (row as f64 + 0.5) * gsd;
                    for (col, ((c, z), l)) in rgb_row
                        .iter_mut()
                        .zip(z_row.iter_mut())
                        .zip(l_row.iter_mut())
                        .enumerate()
                    {
                        let x = origin[0] + (col as f64 + 0.5) * gsd;
                        if !self.info.contains(x, y) {
                            continue;
                        }
                        let p = self.sample(x, y, gsd, true, &mut cache);
                        *c = [to_u8(p.rgb[0]), to_u8(p.rgb[1]), to_u8(p.rgb[2])];
                        *z = p.z as f32;
                        *l = p.label as u8;
                    }
                });
        }
        Ok(SceneWindow {
            origin,
            gsd,
            width,
            height,
            rgb,
            elevation,
            labels: Some(labels),
        })
    }

    fn height_at(&self, x: f64, y: f64) -> Option<f64> {
        if !(x.is_finite() && y.is_finite() && self.info.contains(x, y)) {
            return None;
        }
        let mut cache = LotCache::new();
        Some(self.sample(x, y, self.info.gsd, false, &mut cache).z)
    }
}

#[cfg(test)]
mod tests;
