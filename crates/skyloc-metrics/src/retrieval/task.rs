//! End-to-end retrieval evaluation from files (what `skyloc eval retrieval`
//! calls), and its report.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::engine::{
    Descriptors, EngineOptions, outcome_from_ranked, rank_descriptors, rank_scores,
};
use super::io::{
    gta_gallery_locations, index_names, read_locations_csv, read_names, read_npy, read_pairs,
    read_ranked_lists, read_tile_index, resolve_pairs, select_rows, tile_name_zoom,
};
use super::metrics::{
    GalleryDistance, GeodesicDistance, PlanarDistance, RetrievalConfig, RetrievalMetrics,
    altitude_band, evaluate, evaluate_by,
};
use crate::{Error, Result};

/// Where gallery locations come from.
#[derive(Debug, Clone, PartialEq)]
pub enum GalleryLocations {
    /// No locations: SDM/Dis are not computed.
    None,
    /// From GTA-UAV tile names `{z}_0_{x}_{y}.png`.
    GtaTileNames,
    /// From a `name,x,y` CSV (every gallery name must appear; `x, y` =
    /// lon, lat in degrees for [`DistanceKind::Geodesic`]).
    Csv(PathBuf),
    /// From a skyloc-dataset tile index (`tiles.json`, any tile scheme):
    /// `center_loc`, or `center_lon_lat` for [`DistanceKind::Geodesic`].
    /// The index also gives every tile's zoom level.
    TileIndex(PathBuf),
}

/// How query-to-tile distances are measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DistanceKind {
    /// Euclidean in the location frame: `drone_loc_x_y` and planar gallery
    /// locations (GTA-UAV metres; degrees for DenseUAV's degree SDM).
    #[default]
    Planar,
    /// WGS-84 geodesic metres between `[lon, lat]` degrees (UAV-VisLoc):
    /// queries from `drone_loc_lat_lon`, gallery locations as lon/lat.
    Geodesic,
}

/// What the ranking comes from.
#[derive(Debug, Clone, PartialEq)]
pub enum RetrievalSource {
    /// Query and gallery descriptors (`.npy`, N x D, f32 or f16); the
    /// gallery rows follow the gallery name list.
    Descriptors {
        /// Query descriptors.
        query_npy: PathBuf,
        /// Query names, one per line, in descriptor row order.
        query_names: PathBuf,
        /// Gallery descriptors.
        gallery_npy: PathBuf,
        /// L2-normalise descriptors before scoring (the reference's
        /// features are normalised by the model; set this when yours are not).
        normalize: bool,
    },
    /// A Q x G similarity matrix `.npy` (higher is better): rows follow the
    /// query name list, columns the gallery name list.
    ScoreMatrix {
        /// The matrix.
        scores_npy: PathBuf,
        /// Query names in row order.
        query_names: PathBuf,
    },
    /// Ranked lists: one line per query, `query g1 g2 ...` (best first,
    /// possibly truncated).
    RankedLists {
        /// The text file.
        path: PathBuf,
    },
}

/// File inputs of a GTA-UAV-style evaluation.
#[derive(Debug, Clone, PartialEq)]
pub struct GtaInputs {
    /// Pair JSON (`{same|cross}-area-drone2sate-test.json`).
    pub pairs_json: PathBuf,
    /// Gallery names, one per line (descriptor row / score column order).
    pub gallery_names: PathBuf,
    /// The ranking input.
    pub source: RetrievalSource,
    /// Gallery locations.
    pub gallery_locations: GalleryLocations,
    /// How distances are measured.
    pub distance: DistanceKind,
    /// Altitude band edges for the per-band breakdown (empty: none).
    pub altitude_edges: Vec<f64>,
}

/// The conventions a report states in its header.
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct Conventions {
    /// Score and order.
    pub scores: String,
    /// Tie rule.
    pub tie_rule: String,
    /// AP forms.
    pub ap: String,
    /// Recall@top1% variants.
    pub recall_top_percent: String,
    /// Distances and SDM.
    pub distance: String,
}

impl Conventions {
    /// The conventions of this crate's retrieval metrics, for an SDM scale.
    pub fn retrieval(cfg: &RetrievalConfig) -> Self {
        Self {
            scores: "dot product of descriptors, ranked descending; only pair_pos positives count (semi-positives are misses)".into(),
            tie_rule: "equal scores ordered by gallery index ascending".into(),
            ap: "AP = GTA-UAV form (sklearn average_precision_score, distinct scores); AP(U1652) = University-1652 trapezoid form; both x100".into(),
            recall_top_percent: "R@top1%(ref) = reference cmc[round(0.01*N)] (banker's rounding; = R@(round(N/100)+1)); R@top1% = R@ceil(N/100)".into(),
            distance: format!(
                "Dis@K = mean over the top K of the distance (location units) from the query to the tile centre; SDM@K weights (K-i), exp(-{} d); accuracy curve: Dis@1 < t (strict)",
                cfg.sdm_scale
            ),
        }
    }
}

/// Result of [`evaluate_gta`].
#[derive(Debug, Clone, PartialEq, Serialize, schemars::JsonSchema)]
pub struct RetrievalReport {
    /// Conventions used.
    pub conventions: Conventions,
    /// All queries.
    pub all: RetrievalMetrics,
    /// Breakdown by altitude band (empty when no edges or heights).
    pub by_altitude: BTreeMap<String, RetrievalMetrics>,
    /// Breakdown by the zoom level of each query's best positive tile (see
    /// `ResolvedQueries::best_positive`); empty when some gallery tile's
    /// zoom is unknown (names in no known scheme and no tile index).
    pub by_zoom: BTreeMap<u32, RetrievalMetrics>,
    /// JSON records skipped because they have no positive.
    pub skipped_without_positive: usize,
}

fn load_descriptors(npy: &Path, names: &Path) -> Result<(super::io::NpyMatrix, Vec<String>)> {
    let m = read_npy(npy)?;
    let n = read_names(names)?;
    if m.rows != n.len() {
        return Err(Error::file(
            npy,
            format!(
                "{} descriptors but {} names in {}",
                m.rows,
                n.len(),
                names.display()
            ),
        ));
    }
    Ok((m, n))
}

/// Runs a GTA-UAV-style evaluation from files. Unknown, duplicate or
/// missing names and size mismatches are errors naming the file.
pub fn evaluate_gta(
    inputs: &GtaInputs,
    cfg: &RetrievalConfig,
    opts: &EngineOptions,
) -> Result<RetrievalReport> {
    let gnames = read_names(&inputs.gallery_names)?;
    let gidx = index_names(&gnames);
    let n_gallery = gnames.len();
    let records = read_pairs(&inputs.pairs_json)?;
    let mut opts = *opts;
    opts.top_k = opts.top_k.max(cfg.required_top_k());
    let (resolved, outcomes) = match &inputs.source {
        RetrievalSource::Descriptors {
            query_npy,
            query_names,
            gallery_npy,
            normalize,
        } => {
            let (qm, qnames) = load_descriptors(query_npy, query_names)?;
            let gm = read_npy(gallery_npy)?;
            if gm.rows != n_gallery {
                return Err(Error::file(
                    gallery_npy,
                    format!(
                        "{} descriptors but {n_gallery} names in {}",
                        gm.rows,
                        inputs.gallery_names.display()
                    ),
                ));
            }
            if qm.cols != gm.cols {
                return Err(Error::invalid(format!(
                    "query descriptors have dimension {}, gallery {}",
                    qm.cols, gm.cols
                )));
            }
            let resolved =
                resolve_pairs(&inputs.pairs_json, &records, &index_names(&qnames), &gidx)?;
            let mut queries = Descriptors::new(
                select_rows(&qm, &resolved.rows)?,
                resolved.rows.len(),
                qm.cols,
            )?;
            drop(qm);
            let (gcols, grows) = (gm.cols, gm.rows);
            let mut gallery = Descriptors::new(gm.data, grows, gcols)?;
            if *normalize {
                queries.l2_normalize();
                gallery.l2_normalize();
            }
            let out = rank_descriptors(&queries, &gallery, &resolved.positives, &opts)?;
            (resolved, out)
        }
        RetrievalSource::ScoreMatrix {
            scores_npy,
            query_names,
        } => {
            let (m, qnames) = load_descriptors(scores_npy, query_names)?;
            if m.cols != n_gallery {
                return Err(Error::file(
                    scores_npy,
                    format!("{} columns but {n_gallery} gallery names", m.cols),
                ));
            }
            let resolved =
                resolve_pairs(&inputs.pairs_json, &records, &index_names(&qnames), &gidx)?;
            let rows = select_rows(&m, &resolved.rows)?;
            let out = rank_scores(
                &rows,
                resolved.rows.len(),
                n_gallery,
                &resolved.positives,
                opts.top_k,
            )?;
            (resolved, out)
        }
        RetrievalSource::RankedLists { path } => {
            let lists = read_ranked_lists(path, &gidx)?;
            let qnames: Vec<String> = lists.iter().map(|l| l.0.clone()).collect();
            let resolved =
                resolve_pairs(&inputs.pairs_json, &records, &index_names(&qnames), &gidx)?;
            let out = resolved
                .rows
                .iter()
                .zip(&resolved.positives)
                .map(|(&r, pos)| {
                    let ranked = lists.get(r).map(|l| l.1.as_slice()).unwrap_or(&[]);
                    outcome_from_ranked(ranked, pos, n_gallery, opts.top_k)
                })
                .collect::<Result<Vec<_>>>()?;
            (resolved, out)
        }
    };
    let geodesic = inputs.distance == DistanceKind::Geodesic;
    let index = match &inputs.gallery_locations {
        GalleryLocations::TileIndex(p) => Some((p, read_tile_index(p)?)),
        _ => None,
    };
    let glocs = match &inputs.gallery_locations {
        GalleryLocations::None => None,
        GalleryLocations::GtaTileNames => {
            if geodesic {
                return Err(Error::invalid(
                    "GTA-UAV tile names give planar (metre-frame) locations, not lon/lat: use a tile index or CSV for geodesic distances",
                ));
            }
            Some(gta_gallery_locations(&gnames)?)
        }
        GalleryLocations::Csv(p) => {
            let map = read_locations_csv(p)?;
            Some(
                gnames
                    .iter()
                    .map(|n| {
                        map.get(n).copied().ok_or_else(|| {
                            Error::file(p, format!("gallery name '{n}' has no location"))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?,
            )
        }
        GalleryLocations::TileIndex(_) => {
            let Some((p, map)) = &index else {
                return Err(Error::invalid("tile index not read"));
            };
            Some(
                gnames
                    .iter()
                    .map(|n| {
                        let t = map.get(n).ok_or_else(|| {
                            Error::file(p, format!("gallery name '{n}' is not in the tile index"))
                        })?;
                        if geodesic {
                            t.center_lon_lat.ok_or_else(|| {
                                Error::file(
                                    p,
                                    format!(
                                        "tile '{n}' has no center_lon_lat (map CRS without lon/lat)"
                                    ),
                                )
                            })
                        } else {
                            Ok(t.center_loc)
                        }
                    })
                    .collect::<Result<Vec<_>>>()?,
            )
        }
    };
    let query_locs = if geodesic {
        &resolved.lon_lats
    } else {
        &resolved.locations
    };
    let (planar, geo) = match (query_locs, &glocs) {
        (Some(q), Some(g)) if geodesic => {
            let d = GeodesicDistance {
                query: q,
                gallery: g,
            };
            d.check(outcomes.len(), n_gallery)?;
            (None, Some(d))
        }
        (Some(q), Some(g)) => {
            let d = PlanarDistance {
                query: q,
                gallery: g,
            };
            d.check(outcomes.len(), n_gallery)?;
            (Some(d), None)
        }
        (None, Some(_)) => {
            return Err(Error::file(
                &inputs.pairs_json,
                if geodesic {
                    "geodesic distances need drone_loc_lat_lon in every record with a positive"
                } else {
                    "gallery locations given but some records lack drone_loc_x_y"
                },
            ));
        }
        _ => (None, None),
    };
    let dist = match (&planar, &geo) {
        (Some(d), _) => Some(d as &dyn GalleryDistance),
        (_, Some(d)) => Some(d as &dyn GalleryDistance),
        _ => None,
    };
    let all = evaluate(&outcomes, None, n_gallery, dist, cfg)?;
    let by_altitude = match (&resolved.heights, inputs.altitude_edges.is_empty()) {
        (Some(h), false) => {
            let labels: Vec<String> = h
                .iter()
                .map(|&v| altitude_band(v, &inputs.altitude_edges))
                .collect();
            evaluate_by(&outcomes, &labels, n_gallery, dist, cfg)?
        }
        _ => BTreeMap::new(),
    };
    let zoom_of = |g: usize| -> Option<u32> {
        let name = gnames.get(g)?;
        match &index {
            Some((_, map)) => map.get(name).map(|t| t.zoom),
            None => tile_name_zoom(name),
        }
    };
    let zooms: Option<Vec<u32>> = resolved.best_positive.iter().map(|&g| zoom_of(g)).collect();
    let by_zoom = match zooms {
        Some(z) => evaluate_by(&outcomes, &z, n_gallery, dist, cfg)?,
        None => BTreeMap::new(),
    };
    let mut conventions = Conventions::retrieval(cfg);
    if geodesic {
        conventions.distance = format!(
            "{} (distances: WGS-84 geodesic metres between [lon, lat] degrees)",
            conventions.distance
        );
    }
    Ok(RetrievalReport {
        conventions,
        all,
        by_altitude,
        by_zoom,
        skipped_without_positive: resolved.skipped_without_positive,
    })
}

#[cfg(test)]
mod tests {
    use super::super::io::write_npy_f32;
    use super::*;

    #[test]
    fn end_to_end_from_files() {
        let dir = tempfile::tempdir().unwrap();
        let p = |n: &str| dir.path().join(n);
        // Gallery: 4 tiles at zoom 7 (86.4 m); queries are copies of tiles.
        let gnames = ["7_0_0_0.png", "7_0_1_0.png", "7_0_0_1.png", "7_0_1_1.png"];
        std::fs::write(p("g.txt"), gnames.join("\n")).unwrap();
        let g = [1.0f32, 0.0, 0.0, 1.0, 0.6, 0.8, -1.0, 0.0];
        write_npy_f32(&p("g.npy"), 4, 2, &g).unwrap();
        std::fs::write(p("q.txt"), "qa\nqb\nqc\n").unwrap();
        let q = [1.0f32, 0.0, 0.0, 1.0, -1.0, 0.0];
        write_npy_f32(&p("q.npy"), 3, 2, &q).unwrap();
        let json = r#"[
          {"drone_img_name":"qa","drone_loc_x_y":[43.2,43.2],"pair_pos_sate_img_list":["7_0_0_0.png"],"drone_metadata":{"height":120}},
          {"drone_img_name":"qb","drone_loc_x_y":[129.6,43.2],"pair_pos_sate_img_list":["7_0_0_0.png"],"drone_metadata":{"height":220}},
          {"drone_img_name":"qc","drone_loc_x_y":[0,0],"pair_pos_sate_img_list":[],"drone_metadata":{"height":220}}
        ]"#;
        std::fs::write(p("t.json"), json).unwrap();
        let inputs = GtaInputs {
            pairs_json: p("t.json"),
            gallery_names: p("g.txt"),
            source: RetrievalSource::Descriptors {
                query_npy: p("q.npy"),
                query_names: p("q.txt"),
                gallery_npy: p("g.npy"),
                normalize: false,
            },
            gallery_locations: GalleryLocations::GtaTileNames,
            altitude_edges: vec![200.0],
            distance: DistanceKind::Planar,
        };
        let cfg = RetrievalConfig {
            sdm_ks: vec![1],
            dis_ks: vec![1],
            ..RetrievalConfig::default()
        };
        let r = evaluate_gta(&inputs, &cfg, &EngineOptions::default()).unwrap();
        assert_eq!(r.all.queries, 2);
        assert_eq!(r.skipped_without_positive, 1);
        // qa: top-1 is tile 0 (its positive, at its own location): hit, 0 m.
        // qb = (0,1): scores 0, 1, 0.8, 0 -> order 1, 2, 0(tie with 3, lower index), 3:
        // positive 0 at rank 2; top-1 tile 1 centre (129.6, 43.2): 0 m.
        assert_eq!(r.all.recall[0].value, 50.0);
        assert!((r.all.ap_sklearn - 100.0 * (1.0 + 1.0 / 3.0) / 2.0).abs() < 1e-9);
        let sp = r.all.spatial.as_ref().unwrap();
        assert!(sp.dis[0].value.abs() < 1e-9);
        assert_eq!(r.by_altitude.len(), 2);
        assert_eq!(r.by_altitude["<200"].recall[0].value, 100.0);
        assert_eq!(r.by_altitude[">=200"].recall[0].value, 0.0);
        let md = crate::report::retrieval_markdown("test", &r);
        assert!(md.contains("| all | 50.00 |"), "{md}");
        // The same ranking from a score matrix and from ranked lists.
        let scores: Vec<f32> = (0..3)
            .flat_map(|i| (0..4).map(move |j| q[2 * i] * g[2 * j] + q[2 * i + 1] * g[2 * j + 1]))
            .collect();
        write_npy_f32(&p("s.npy"), 3, 4, &scores).unwrap();
        let mut si = inputs.clone();
        si.source = RetrievalSource::ScoreMatrix {
            scores_npy: p("s.npy"),
            query_names: p("q.txt"),
        };
        let cfg5 = RetrievalConfig {
            sdm_ks: vec![1],
            dis_ks: vec![1],
            ..RetrievalConfig::default()
        };
        let rs = evaluate_gta(&si, &cfg5, &EngineOptions::default()).unwrap();
        assert_eq!(rs.all, r.all);
        std::fs::write(
            p("ranked.txt"),
            "qa 7_0_0_0.png 7_0_1_0.png 7_0_0_1.png 7_0_1_1.png\nqb 7_0_1_0.png 7_0_0_1.png 7_0_0_0.png 7_0_1_1.png\n",
        )
        .unwrap();
        si.source = RetrievalSource::RankedLists {
            path: p("ranked.txt"),
        };
        let rl = evaluate_gta(&si, &cfg5, &EngineOptions::default()).unwrap();
        assert_eq!(rl.all.recall, r.all.recall);
        assert_eq!(rl.all.ap_sklearn, r.all.ap_sklearn);
        // Bad input: name count differs from descriptor count.
        std::fs::write(p("q.txt"), "qa\nqb\n").unwrap();
        let e = evaluate_gta(&inputs, &cfg, &EngineOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("q.npy") && e.contains("3 descriptors but 2 names"),
            "{e}"
        );
    }

    #[test]
    fn tile_index_zoom_breakdown_and_geodesic_distances() {
        let dir = tempfile::tempdir().unwrap();
        let p = |n: &str| dir.path().join(n);
        // UAV-VisLoc-style names: their zoom and lon/lat come from the index.
        let gnames = ["01_1_000_000.png", "01_2_001_000.png"];
        std::fs::write(p("g.txt"), gnames.join("\n")).unwrap();
        let index = r#"{"scheme": {"VisLoc": {"area": "01"}}, "tiles": [
          {"name": "01_1_000_000.png", "zoom": 1, "x": 0, "y": 0, "center_loc": [0, 0], "center_lon_lat": [0.0, 0.0]},
          {"name": "01_2_001_000.png", "zoom": 2, "x": 1, "y": 0, "center_loc": [111, 0], "center_lon_lat": [0.001, 0.0]}
        ]}"#;
        std::fs::write(p("tiles.json"), index).unwrap();
        write_npy_f32(&p("g.npy"), 2, 2, &[1.0, 0.0, 0.0, 1.0]).unwrap();
        std::fs::write(p("q.txt"), "qa\nqb\n").unwrap();
        // Both queries rank tile 0 first.
        write_npy_f32(&p("q.npy"), 2, 2, &[1.0, 0.0, 0.8, 0.6]).unwrap();
        // qb's best positive (weight 0.6) is the zoom-2 tile; it sits on it.
        let json = r#"[
          {"drone_img_name":"qa","drone_loc_lat_lon":[0.0,0.0],"pair_pos_sate_img_list":["01_1_000_000.png"],"pair_pos_sate_weight_list":[0.5]},
          {"drone_img_name":"qb","drone_loc_lat_lon":[0.0,0.001],"pair_pos_sate_img_list":["01_1_000_000.png","01_2_001_000.png"],"pair_pos_sate_weight_list":[0.45,0.6]}
        ]"#;
        std::fs::write(p("t.json"), json).unwrap();
        let inputs = GtaInputs {
            pairs_json: p("t.json"),
            gallery_names: p("g.txt"),
            source: RetrievalSource::Descriptors {
                query_npy: p("q.npy"),
                query_names: p("q.txt"),
                gallery_npy: p("g.npy"),
                normalize: false,
            },
            gallery_locations: GalleryLocations::TileIndex(p("tiles.json")),
            altitude_edges: Vec::new(),
            distance: DistanceKind::Geodesic,
        };
        let cfg = RetrievalConfig {
            sdm_ks: vec![1],
            dis_ks: vec![1],
            ..RetrievalConfig::default()
        };
        let r = evaluate_gta(&inputs, &cfg, &EngineOptions::default()).unwrap();
        assert_eq!(r.by_zoom.keys().copied().collect::<Vec<_>>(), vec![1, 2]);
        assert_eq!(r.by_zoom[&1].queries, 1);
        assert_eq!(r.by_zoom[&2].queries, 1);
        // On the equator a short geodesic is the arc a * dlon (a = 6378137 m).
        let arc = 6_378_137.0 * 0.001_f64.to_radians();
        let dis2 = r.by_zoom[&2].spatial.as_ref().unwrap().dis[0].value;
        assert!((dis2 - arc).abs() < 1e-3, "{dis2} vs {arc}");
        let all = r.all.spatial.as_ref().unwrap().dis[0].value;
        assert!((all - arc / 2.0).abs() < 1e-3);
        assert!(r.conventions.distance.contains("geodesic"));
        let md = crate::report::retrieval_markdown("t", &r);
        assert!(md.contains("| zoom 2 |"), "{md}");
        // The same files, planar: centre_loc in the loc frame, and a query
        // set without drone_loc_x_y is refused rather than scored.
        let mut planar = inputs.clone();
        planar.distance = DistanceKind::Planar;
        let e = evaluate_gta(&planar, &cfg, &EngineOptions::default())
            .unwrap_err()
            .to_string();
        assert!(e.contains("drone_loc_x_y"), "{e}");
        // A gallery name missing from the index names the index.
        let one = r#"{"tiles": [{"name": "01_1_000_000.png", "zoom": 1, "center_loc": [0, 0], "center_lon_lat": [0.0, 0.0]}]}"#;
        std::fs::write(p("tiles.json"), one).unwrap();
        let e = evaluate_gta(&inputs, &cfg, &EngineOptions::default())
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("tiles.json") && e.contains("01_2_001_000.png"),
            "{e}"
        );
    }

    #[test]
    fn tile_name_zooms() {
        use super::super::io::tile_name_zoom;
        assert_eq!(tile_name_zoom("5_0_3_4.png"), Some(5));
        assert_eq!(tile_name_zoom("17/65536/43690.png"), Some(17));
        assert_eq!(tile_name_zoom("tiles/17/65536/43690.png"), Some(17));
        assert_eq!(tile_name_zoom("01_7_014_014.png"), None);
        assert_eq!(tile_name_zoom("a/b.png"), None);
    }
}
