use super::testutil::{Chunking, Spec, TestPoint, geokey_directory, record, sample_points, write};
use super::*;
use proptest::prelude::*;
use skyloc_core::Location;
use skyloc_core::testing::shared_data;
use std::sync::OnceLock;

// ---------------------------------------------------------------- helpers

fn expected_position(spec: &Spec, p: &TestPoint) -> [f64; 3] {
    [
        f64::from(p.xyz[0]) * spec.scale[0] + spec.offset[0],
        f64::from(p.xyz[1]) * spec.scale[1] + spec.offset[1],
        f64::from(p.xyz[2]) * spec.scale[2] + spec.offset[2],
    ]
}

fn check_cloud(spec: &Spec, cloud: &PointCloud) {
    assert_eq!(cloud.len(), spec.points.len());
    cloud.validate().unwrap();
    let class_mask = if spec.format < 6 { 0x1F } else { 0xFF };
    let has_rgb = matches!(spec.format, 2 | 3 | 5 | 7 | 8 | 10);
    assert_eq!(cloud.colors.is_some(), has_rgb, "format {}", spec.format);
    for (i, p) in spec.points.iter().enumerate() {
        assert_eq!(cloud.positions[i], expected_position(spec, p), "point {i}");
        assert_eq!(cloud.intensity.as_ref().unwrap()[i], f32::from(p.intensity));
        assert_eq!(
            cloud.classification.as_ref().unwrap()[i],
            p.class & class_mask
        );
        if let Some(c) = &cloud.colors {
            assert_eq!(c[i], p.rgb, "point {i}");
        }
    }
}

fn minor_for(format: u8) -> u8 {
    if format >= 6 { 4 } else { 2 }
}

fn err_at(bytes: &[u8]) -> (u64, String) {
    match read_bytes(bytes) {
        Ok(_) => panic!("expected an error"),
        Err(ParseError {
            at: Location::Byte(b),
            message,
        }) => (b, message),
        Err(e) => panic!("expected a byte location, got {e}"),
    }
}

fn set_u32(bytes: &mut [u8], at: usize, v: u32) {
    bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
}

// ---------------------------------------------------------------- synthetic round trips

#[test]
fn every_point_format_uncompressed() {
    for format in 0..=10u8 {
        for minor in [0, 2, 3, 4] {
            let mut spec = Spec::new(minor, format, sample_points(300));
            spec.extra_bytes = if format % 2 == 0 { 3 } else { 0 };
            let bytes = write(&spec);
            let h = read_header(&bytes).unwrap();
            assert_eq!(h.point_format, format);
            assert_eq!(h.point_count, 300);
            assert!(!h.compressed);
            assert_eq!(h.version_minor, minor);
            assert_eq!(h.system_id, "TEST");
            assert_eq!(h.generating_software, "skyloc");
            assert_eq!((h.creation_day, h.creation_year), (100, 2024));
            check_cloud(&spec, &read_bytes(&bytes).unwrap());
        }
    }
}

#[test]
fn every_point_format_laz_fixed_chunks() {
    for format in 0..=10u8 {
        let mut spec = Spec::new(minor_for(format), format, sample_points(1234));
        spec.extra_bytes = if format % 3 == 0 { 5 } else { 0 };
        spec.compress = Some(Chunking::Fixed(500));
        let bytes = write(&spec);
        let h = read_header(&bytes).unwrap();
        assert!(h.compressed, "format {format}");
        assert_eq!(h.point_format, format);
        check_cloud(&spec, &read_bytes(&bytes).unwrap());
    }
}

#[test]
fn laz_variable_chunks_and_exact_multiples() {
    for format in [1u8, 3, 6, 8] {
        for (n, chunking) in [
            (1000, Chunking::Variable(333)),
            (1000, Chunking::Fixed(250)),
            (1, Chunking::Fixed(50_000)),
            (0, Chunking::Fixed(100)),
            (0, Chunking::Variable(10)),
        ] {
            let mut spec = Spec::new(minor_for(format), format, sample_points(n));
            spec.compress = Some(chunking);
            let bytes = write(&spec);
            let cloud = read_bytes(&bytes)
                .unwrap_or_else(|e| panic!("format {format} n {n} {chunking:?}: {e}"));
            check_cloud(&spec, &cloud);
        }
    }
}

/// Remove the chunk table of a LAZ file (offset -1, table bytes cut off).
fn strip_chunk_table(bytes: &[u8]) -> Vec<u8> {
    let h = read_header(bytes).unwrap();
    let start = h.offset_to_point_data as usize;
    let table = i64::from_le_bytes(bytes[start..start + 8].try_into().unwrap()) as usize;
    let mut out = bytes[..table].to_vec();
    out[start..start + 8].copy_from_slice(&(-1i64).to_le_bytes());
    out
}

#[test]
fn laz_without_chunk_table_is_read_sequentially() {
    for format in [0u8, 3, 6, 7, 8] {
        let mut spec = Spec::new(minor_for(format), format, sample_points(2500));
        spec.compress = Some(Chunking::Fixed(1000));
        let bytes = strip_chunk_table(&write(&spec));
        let cloud = read_bytes(&bytes).unwrap_or_else(|e| panic!("format {format}: {e}"));
        check_cloud(&spec, &cloud);
    }
    // Layered chunks of variable size are found by walking them.
    let mut spec = Spec::new(4, 7, sample_points(2500));
    spec.compress = Some(Chunking::Variable(700));
    let bytes = strip_chunk_table(&write(&spec));
    check_cloud(&spec, &read_bytes(&bytes).unwrap());
    // Point-wise variable chunks cannot be read without the table.
    let mut spec = Spec::new(2, 3, sample_points(2500));
    spec.compress = Some(Chunking::Variable(700));
    let bytes = strip_chunk_table(&write(&spec));
    let (_, msg) = err_at(&bytes);
    assert!(msg.contains("no chunk table"), "{msg}");
}

/// Turn a one-chunk point-wise-chunked LAZ file into LAZ 1.0 point-wise
/// (unchunked) data: no chunk-table offset, no table, compressor 1.
fn to_pointwise(bytes: &[u8], chunk_size_field: u32) -> Vec<u8> {
    let h = read_header(bytes).unwrap();
    let vlrs = read_vlrs(bytes, &h).unwrap();
    let laszip = vlrs.iter().find(|v| v.record_id == RECORD_LASZIP).unwrap();
    let vlr_at = laszip.data_offset as usize;
    let start = h.offset_to_point_data as usize;
    let table = i64::from_le_bytes(bytes[start..start + 8].try_into().unwrap()) as usize;
    let mut out = bytes[..start].to_vec();
    out.extend_from_slice(&bytes[start + 8..table]);
    out[vlr_at..vlr_at + 2].copy_from_slice(&1u16.to_le_bytes());
    set_u32(&mut out, vlr_at + 12, chunk_size_field);
    out
}

#[test]
fn laz_pointwise_unchunked() {
    for chunk_size_field in [0, 50_000, u32::MAX] {
        let mut spec = Spec::new(2, 3, sample_points(700));
        spec.compress = Some(Chunking::Fixed(50_000));
        let bytes = to_pointwise(&write(&spec), chunk_size_field);
        let cloud = read_bytes(&bytes).unwrap_or_else(|e| panic!("{chunk_size_field}: {e}"));
        check_cloud(&spec, &cloud);
    }
}

#[test]
fn laz_chunk_table_offset_at_end_of_file() {
    // A streaming writer leaves -1 at the start and appends the offset.
    let mut spec = Spec::new(2, 3, sample_points(1500));
    spec.compress = Some(Chunking::Fixed(400));
    let mut bytes = write(&spec);
    let start = read_header(&bytes).unwrap().offset_to_point_data as usize;
    let offset: [u8; 8] = bytes[start..start + 8].try_into().unwrap();
    bytes[start..start + 8].copy_from_slice(&(-1i64).to_le_bytes());
    bytes.extend_from_slice(&offset);
    check_cloud(&spec, &read_bytes(&bytes).unwrap());
}

#[test]
fn parallel_decode_matches_serial() {
    let n = 3 * POINTS_PER_TASK + 17;
    let spec = Spec::new(2, 3, sample_points(n));
    let bytes = write(&spec);
    let h = read_header(&bytes).unwrap();
    let parallel = read_bytes(&bytes).unwrap();
    let mut serial = allocate(n, true);
    let layout = Layout::of(&h);
    decode(
        &bytes[h.offset_to_point_data as usize..],
        &layout,
        out_of(&mut serial),
    );
    assert_eq!(parallel.positions, serial.positions);
    assert_eq!(parallel.colors, serial.colors);
    assert_eq!(parallel.intensity, serial.intensity);
    assert_eq!(parallel.classification, serial.classification);
    check_cloud(&spec, &parallel);
    // Same again through LAZ with many chunks.
    let mut spec = spec;
    spec.compress = Some(Chunking::Fixed(10_000));
    let laz = read_bytes(&write(&spec)).unwrap();
    assert_eq!(laz.positions, parallel.positions);
    assert_eq!(laz.colors, parallel.colors);
}

// ---------------------------------------------------------------- header validation

fn small_las() -> Vec<u8> {
    write(&Spec::new(2, 3, sample_points(10)))
}

#[test]
fn header_errors_name_the_offset() {
    let good = small_las();
    assert_eq!(err_at(&good[..100]).0, 100);

    let mut b = good.clone();
    b[0] = b'X';
    let (at, msg) = err_at(&b);
    assert_eq!(at, 0);
    assert!(msg.contains("LASF"), "{msg}");

    let mut b = good.clone();
    b[25] = 7;
    let (at, msg) = err_at(&b);
    assert_eq!(at, 24);
    assert!(msg.contains("1.7"), "{msg}");

    let mut b = good.clone();
    b[94..96].copy_from_slice(&200u16.to_le_bytes());
    assert_eq!(err_at(&b).0, 94);

    let mut b = good.clone();
    set_u32(&mut b, 96, 100);
    assert_eq!(err_at(&b).0, 96);
    let mut b = good.clone();
    set_u32(&mut b, 96, 1 << 30);
    assert_eq!(err_at(&b).0, 96);

    let mut b = good.clone();
    set_u32(&mut b, 100, 3);
    let (at, msg) = err_at(&b);
    assert_eq!(at, 100);
    assert!(msg.contains("VLR"), "{msg}");

    let mut b = good.clone();
    b[104] = 11;
    let (at, msg) = err_at(&b);
    assert_eq!(at, 104);
    assert!(msg.contains("format 11"), "{msg}");

    let mut b = good.clone();
    b[105..107].copy_from_slice(&33u16.to_le_bytes());
    let (at, msg) = err_at(&b);
    assert_eq!(at, 105);
    assert!(msg.contains("34"), "{msg}");

    let mut b = good.clone();
    set_u32(&mut b, 107, 11);
    let (at, msg) = err_at(&b);
    assert_eq!(at, 107);
    assert!(msg.contains("do not fit"), "{msg}");

    let mut b = good.clone();
    b[139..147].copy_from_slice(&0.0f64.to_le_bytes());
    assert_eq!(err_at(&b).0, 139);
    let mut b = good.clone();
    b[171..179].copy_from_slice(&f64::NAN.to_le_bytes());
    assert_eq!(err_at(&b).0, 171);

    // Compressed flag without a LASzip record.
    let mut b = good.clone();
    b[104] = 3 | 0x80;
    let (_, msg) = err_at(&b);
    assert!(msg.contains("LASzip"), "{msg}");

    // Full error text names the file.
    let e = read_bytes(&b).unwrap_err().in_file("x.laz");
    assert!(e.to_string().starts_with("x.laz: byte 104:"), "{e}");
}

#[test]
fn las_1_4_counts_and_evlr_bounds() {
    let mut spec = Spec::new(4, 6, sample_points(40));
    spec.evlrs
        .push(("LASF_Projection".into(), 2112, b"GEOGCS[\"x\"]\0".to_vec()));
    let good = write(&spec);
    let h = read_header(&good).unwrap();
    assert_eq!(h.point_count, 40);
    assert_eq!(h.points_by_return[0], 40);
    assert_eq!(h.evlr_count, 1);
    let vlrs = read_vlrs(&good, &h).unwrap();
    assert!(vlrs[0].extended);
    assert_eq!(vlrs[0].data, b"GEOGCS[\"x\"]\0");

    // 64-bit count too large for the file.
    let mut b = good.clone();
    b[247..255].copy_from_slice(&41u64.to_le_bytes());
    assert_eq!(err_at(&b).0, 247);
    // Legacy count alone is used when the 64-bit one is 0.
    let mut b = good.clone();
    b[247..255].copy_from_slice(&0u64.to_le_bytes());
    set_u32(&mut b, 107, 40);
    assert_eq!(read_header(&b).unwrap().point_count, 40);
    // EVLRs past the end.
    let mut b = good.clone();
    set_u32(&mut b, 243, 1000);
    assert_eq!(err_at(&b).0, 243);
    let mut b = good;
    let len = b.len() as u64;
    b[235..243].copy_from_slice(&(len - 10).to_le_bytes());
    assert!(read_bytes(&b).is_err());
}

#[test]
fn vlr_overrunning_point_data_is_an_error() {
    let mut spec = Spec::new(2, 0, sample_points(5));
    spec.vlrs.push(("someone".into(), 1, vec![1, 2, 3, 4]));
    let mut b = write(&spec);
    // Record length field of the first VLR (header 227 + 20).
    b[247..249].copy_from_slice(&500u16.to_le_bytes());
    let (at, msg) = err_at(&b);
    assert_eq!(at, 247);
    assert!(msg.contains("run past"), "{msg}");
}

#[test]
fn laz_item_mismatch_is_an_error() {
    let mut spec = Spec::new(2, 3, sample_points(20));
    spec.compress = Some(Chunking::Fixed(100));
    let good = write(&spec);
    let h = read_header(&good).unwrap();
    let vlrs = read_vlrs(&good, &h).unwrap();
    let laszip = vlrs.iter().find(|v| v.record_id == RECORD_LASZIP).unwrap();
    let items_at = laszip.data_offset as usize + 34;
    // Claim point format 2 instead of 3: items no longer match.
    let mut b = good.clone();
    b[104] = 2 | 0x80;
    b[105..107].copy_from_slice(&34u16.to_le_bytes());
    assert!(err_at(&b).1.contains("LASzip item"));
    // Unknown item version.
    let mut b = good.clone();
    b[items_at + 4] = 9;
    assert_eq!(err_at(&b).0, items_at as u64 + 4);
    // Chunk table claims too many chunks.
    let mut b = good;
    let start = h.offset_to_point_data as usize;
    let table = i64::from_le_bytes(b[start..start + 8].try_into().unwrap()) as usize;
    set_u32(&mut b, table + 4, u32::MAX);
    let (at, msg) = err_at(&b);
    assert_eq!(at, table as u64 + 4);
    assert!(msg.contains("chunks"), "{msg}");
}

#[test]
fn laz_point_count_bomb_is_rejected() {
    let mut spec = Spec::new(4, 6, sample_points(10));
    spec.compress = Some(Chunking::Fixed(100));
    let mut b = write(&spec);
    b[247..255].copy_from_slice(&(u64::MAX / 64).to_le_bytes());
    let (_, msg) = err_at(&b);
    assert!(msg.contains("expansion"), "{msg}");
}

// ---------------------------------------------------------------- CRS

const UTM15_WKT: &str = r#"PROJCS["WGS 84 / UTM zone 15N",GEOGCS["WGS 84",AUTHORITY["EPSG","4326"]],AUTHORITY["EPSG","32615"]]"#;

#[test]
fn crs_from_geokeys_and_wkt() {
    let points = sample_points(3);
    // Projected GeoKey.
    let mut spec = Spec::new(2, 0, points.clone());
    spec.vlrs.push((
        "LASF_Projection".into(),
        34735,
        geokey_directory(&[(1024, 0, 1, 1), (3072, 0, 1, 32615)]),
    ));
    let cloud = read_bytes(&write(&spec)).unwrap();
    assert_eq!(cloud.crs, Some(skyloc_core::crs::Crs::from_epsg(32615)));

    // Geographic only, with double and ASCII params that must be in range.
    let mut spec = Spec::new(2, 0, points.clone());
    spec.vlrs.push((
        "LASF_Projection".into(),
        34735,
        geokey_directory(&[(2048, 0, 1, 4326), (2057, 34736, 1, 0), (1026, 34737, 7, 0)]),
    ));
    spec.vlrs.push((
        "LASF_Projection".into(),
        34736,
        6378137.0f64.to_le_bytes().to_vec(),
    ));
    spec.vlrs
        .push(("LASF_Projection".into(), 34737, b"WGS 84|\0".to_vec()));
    let bytes = write(&spec);
    let h = read_header(&bytes).unwrap();
    let keys = geokeys(&read_vlrs(&bytes, &h).unwrap()).unwrap().unwrap();
    assert_eq!(keys.epsg(), Some(4326));
    assert_eq!(keys.double_values(2057), Some(&[6378137.0][..]));
    assert_eq!(keys.ascii_value(1026), Some("WGS 84"));
    assert_eq!(read_bytes(&bytes).unwrap().crs.unwrap().epsg, Some(4326));

    // A key pointing past the doubles is an error at that key.
    let mut spec = Spec::new(2, 0, points.clone());
    spec.vlrs.push((
        "LASF_Projection".into(),
        34735,
        geokey_directory(&[(2057, 34736, 2, 0)]),
    ));
    let (at, msg) = err_at(&write(&spec));
    assert_eq!(at, 227 + 54 + 8);
    assert!(msg.contains("2057"), "{msg}");

    // User-defined without WKT: no CRS.
    let mut spec = Spec::new(2, 0, points.clone());
    spec.vlrs.push((
        "LASF_Projection".into(),
        34735,
        geokey_directory(&[(3072, 0, 1, 32767)]),
    ));
    assert_eq!(read_bytes(&write(&spec)).unwrap().crs, None);

    // WKT wins; its EPSG comes from the WKT.
    let mut spec = Spec::new(4, 6, points.clone());
    spec.global_encoding = GLOBAL_ENCODING_WKT;
    spec.vlrs.push((
        "LASF_Projection".into(),
        2112,
        format!("{UTM15_WKT}\0").into_bytes(),
    ));
    let bytes = write(&spec);
    assert!(read_header(&bytes).unwrap().wkt_crs());
    let crs = read_bytes(&bytes).unwrap().crs.unwrap();
    assert_eq!(crs.epsg, Some(32615));
    assert_eq!(crs.wkt.as_deref(), Some(UTM15_WKT));

    // WKT in an EVLR without an authority, GeoKeys give the code.
    let mut spec = Spec::new(4, 7, points);
    spec.vlrs.push((
        "LASF_Projection".into(),
        34735,
        geokey_directory(&[(2048, 0, 1, 4326)]),
    ));
    spec.evlrs.push((
        "LASF_Projection".into(),
        2112,
        b"GEOGCS[\"WGS84\"]\0".to_vec(),
    ));
    let crs = read_bytes(&write(&spec)).unwrap().crs.unwrap();
    assert_eq!(crs.epsg, Some(4326));
    assert_eq!(crs.wkt.as_deref(), Some("GEOGCS[\"WGS84\"]"));
}

#[test]
fn color_depth_helper() {
    assert!(colors_are_8bit(&[[0, 255, 3]]));
    assert!(!colors_are_8bit(&[[0, 256, 3]]));
    assert!(!colors_are_8bit(&[]));
}

// ---------------------------------------------------------------- real data

fn real(rel: &str) -> Option<(Vec<u8>, PointCloud)> {
    let path = shared_data(rel)?;
    let bytes = std::fs::read(&path).unwrap();
    let cloud = read(&path).unwrap_or_else(|e| panic!("{e}"));
    Some((bytes, cloud))
}

/// Every decoded point lies inside the header bounds (± half a scale step).
fn assert_within_header_bounds(bytes: &[u8], cloud: &PointCloud) {
    let h = read_header(bytes).unwrap();
    let b = cloud.bounds().unwrap();
    for k in 0..3 {
        let tol = h.scale[k] / 2.0;
        assert!(
            b.min[k] >= h.min[k] - tol,
            "axis {k}: {} < {}",
            b.min[k],
            h.min[k]
        );
        assert!(
            b.max[k] <= h.max[k] + tol,
            "axis {k}: {} > {}",
            b.max[k],
            h.max[k]
        );
    }
}

fn sums(cloud: &PointCloud) -> (u64, u64, [u64; 3]) {
    let si = cloud
        .intensity
        .as_ref()
        .unwrap()
        .iter()
        .map(|&v| v as u64)
        .sum();
    let sc = cloud
        .classification
        .as_ref()
        .unwrap()
        .iter()
        .map(|&v| u64::from(v))
        .sum();
    let mut rgb = [0u64; 3];
    for c in cloud.colors.as_deref().unwrap_or_default() {
        for k in 0..3 {
            rgb[k] += u64::from(c[k]);
        }
    }
    (si, sc, rgb)
}

#[test]
fn autzen_las_and_laz_are_identical() {
    let Some((las_bytes, las)) = real("autzen/autzen_trim.las") else {
        return;
    };
    let Some((laz_bytes, laz)) = real("autzen/autzen_trim.laz") else {
        return;
    };
    assert!(!read_header(&las_bytes).unwrap().compressed);
    assert!(read_header(&laz_bytes).unwrap().compressed);
    assert_eq!(las.len(), 110_000);
    assert_eq!(laz.len(), 110_000);
    assert_eq!(las.positions, laz.positions);
    assert_eq!(las.colors, laz.colors);
    assert_eq!(las.intensity, laz.intensity);
    assert_eq!(las.classification, laz.classification);
    // Reference values from laspy 2.7 (one-off cross-check).
    assert_eq!(las.positions[0], [637177.98, 849393.9500000001, 411.19]);
    assert_eq!(
        las.positions[109_999],
        [636037.88, 849336.9400000001, 423.2]
    );
    assert_eq!(
        sums(&las),
        (11_220_547, 136_107, [12_255_922, 13_168_529, 10_938_029])
    );
    assert_eq!(las.colors.as_ref().unwrap()[0], [84, 102, 93]);
    // 8-bit colours stored in the 16-bit fields.
    assert!(colors_are_8bit(las.colors.as_ref().unwrap()));
    assert_within_header_bounds(&las_bytes, &las);
    assert_within_header_bounds(&laz_bytes, &laz);
    // CRS: user-defined GeoTIFF keys plus an ESRI-style WKT without an EPSG code.
    for cloud in [&las, &laz] {
        let crs = cloud.crs.as_ref().unwrap();
        assert_eq!(crs.epsg, None);
        assert_eq!(crs.name(), Some("NAD_1983_HARN_Lambert_Conformal_Conic"));
        assert!(
            crs.wkt
                .as_deref()
                .unwrap()
                .contains(r#"UNIT["foot",0.3048"#)
        );
    }
}

#[test]
fn autzen_thin_halves_make_the_whole() {
    let Some((whole_bytes, whole)) = real("autzen/autzen-thin.las") else {
        return;
    };
    let Some((_, a)) = real("autzen/thin-1.las") else {
        return;
    };
    let Some((_, b)) = real("autzen/thin-2.las") else {
        return;
    };
    assert_eq!(whole.len(), 10_653);
    assert_eq!(a.len() + b.len(), whole.len());
    assert_eq!((a.len(), b.len()), (5327, 5326));
    assert_within_header_bounds(&whole_bytes, &whole);
    let key = |p: &[f64; 3]| p.map(|v| (v * 100.0).round() as i64);
    let mut halves: Vec<_> = a.positions.iter().chain(&b.positions).map(key).collect();
    let mut all: Vec<_> = whole.positions.iter().map(key).collect();
    halves.sort_unstable();
    all.sort_unstable();
    assert_eq!(halves, all);
    assert_eq!(whole.crs, None); // no VLRs at all
    // User-defined GeoKeys without WKT (Lambert conformal conic given by
    // parameters, no EPSG code): recorded by their citation.
    let crs = a.crs.as_ref().unwrap();
    assert_eq!(crs.epsg, None);
    assert_eq!(crs.name(), Some("NAD_1983_HARN_Lambert_Conformal_Conic"));
    assert_eq!(b.crs, a.crs);
    let bytes = std::fs::read(shared_data("autzen/thin-1.las").unwrap()).unwrap();
    let h = read_header(&bytes).unwrap();
    let keys = geokeys(&read_vlrs(&bytes, &h).unwrap()).unwrap().unwrap();
    assert_eq!(keys.short(KEY_PROJECTED_CS_TYPE), Some(GEOKEY_USER_DEFINED));
    assert_eq!(keys.epsg(), None);
}

#[test]
fn laspy_simple_files() {
    let Some((bytes, simple)) = real("laspy/simple.las") else {
        return;
    };
    let h = read_header(&bytes).unwrap();
    assert_eq!(
        (h.version_major, h.version_minor, h.point_format),
        (1, 2, 3)
    );
    assert_eq!(h.point_count, 1065);
    assert_eq!(simple.len(), 1065);
    assert_eq!(simple.positions[0], [637012.24, 849028.31, 431.66]);
    assert_eq!(sums(&simple), (81_361, 1_341, [129_567, 118_582, 134_764]));
    assert_within_header_bounds(&bytes, &simple);

    let Some((bytes, s14)) = real("laspy/simple1_4.las") else {
        return;
    };
    let h = read_header(&bytes).unwrap();
    assert_eq!(
        (h.version_minor, h.point_format, h.point_count),
        (4, 7, 22_600)
    );
    assert_eq!(h.evlr_count, 1);
    assert_eq!(s14.len(), 22_600);
    assert_eq!(s14.positions[0], [1.0, 1.0, 100.0]);
    assert_eq!(s14.colors.as_ref().unwrap()[0], [25600, 26624, 26880]);
    assert_eq!(sums(&s14), (0, 0, [961_731_840, 883_670_784, 827_690_240]));
    assert_within_header_bounds(&bytes, &s14);
    // WKT (in an EVLR) has no authority; GeoKeys say 4326.
    let crs = s14.crs.unwrap();
    assert_eq!(crs.epsg, Some(4326));
    assert!(
        crs.wkt
            .unwrap()
            .starts_with("GEOGCS[\"Geographic Coordinate System\"")
    );
}

#[test]
fn laspy_append_bug_laz_format_8() {
    let Some((bytes, cloud)) = real("laspy/append-bug.laz") else {
        return;
    };
    let h = read_header(&bytes).unwrap();
    assert_eq!(
        (h.version_minor, h.point_format, h.point_record_length),
        (4, 8, 41)
    );
    assert!(h.compressed);
    assert!(h.wkt_crs());
    assert_eq!(cloud.len(), 37_805);
    assert_eq!(cloud.positions[0], [698011.6, 6259973.14, 96.43]);
    assert_eq!(cloud.positions[37_804], [699000.0, 6259618.67, 143.36]);
    assert_eq!(cloud.colors.as_ref().unwrap()[0], [32768, 35328, 37376]);
    assert_eq!(
        sums(&cloud),
        (
            6_365_322,
            163_690,
            [1_067_533_312, 1_118_697_984, 1_065_674_240]
        )
    );
    assert_within_header_bounds(&bytes, &cloud);
    let crs = cloud.crs.unwrap();
    assert_eq!(crs.epsg, Some(2154));
    assert_eq!(crs.name(), Some("RGF93 / Lambert-93"));
}

#[test]
fn brighton_model_laz() {
    let Some((bytes, cloud)) = real("brighton/model.laz") else {
        return;
    };
    assert_eq!(cloud.len(), 940_393);
    assert_eq!(cloud.positions[0], [576714.16, 5188194.0600000005, 162.96]);
    assert_eq!(cloud.positions[940_392], [576752.53, 5188153.72, 163.96]);
    assert_eq!(
        sums(&cloud),
        (0, 0, [128_790_111, 133_612_761, 111_334_277])
    );
    assert_eq!(cloud.colors.as_ref().unwrap()[0], [26, 32, 40]);
    assert_within_header_bounds(&bytes, &cloud);
    assert_eq!(cloud.crs, Some(skyloc_core::crs::Crs::from_epsg(32615)));
    assert_eq!(cloud.crs.unwrap().utm_zone(), Some((15, true)));
}

#[test]
fn read_names_the_file_on_error() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.las");
    std::fs::write(&path, b"LASF").unwrap();
    let e = read(&path).unwrap_err().to_string();
    assert!(e.contains("bad.las") && e.contains("byte 4"), "{e}");
}

/// Throughput on the real files; run with
/// `cargo test -p skyloc-core --release --lib las::tests::speed -- --ignored --nocapture`.
#[test]
#[ignore = "timing, not a check"]
fn speed() {
    for rel in [
        "autzen/autzen_trim.las",
        "autzen/autzen_trim.laz",
        "brighton/model.laz",
    ] {
        let Some(path) = shared_data(rel) else {
            continue;
        };
        let bytes = std::fs::read(&path).unwrap();
        let reps = 20;
        let mut best = f64::INFINITY;
        let mut n = 0;
        for _ in 0..reps {
            let t = std::time::Instant::now();
            let cloud = read_bytes(&bytes).unwrap();
            best = best.min(t.elapsed().as_secs_f64());
            n = cloud.len();
        }
        println!(
            "{rel}: {n} points, best of {reps}: {:.2} ms, {:.1} M points/s ({} threads)",
            best * 1e3,
            n as f64 / best / 1e6,
            rayon::current_num_threads()
        );
    }
}

// ---------------------------------------------------------------- fuzzing

use skyloc_core::testing::fuzz_cases;

/// Small valid files of many kinds, the seeds of the mutations.
fn seeds() -> &'static [Vec<u8>] {
    static SEEDS: OnceLock<Vec<Vec<u8>>> = OnceLock::new();
    SEEDS.get_or_init(|| {
        let mut out = Vec::new();
        for (minor, format, n) in [
            (0u8, 0u8, 3usize),
            (2, 3, 5),
            (3, 5, 2),
            (4, 6, 4),
            (4, 10, 2),
        ] {
            let mut spec = Spec::new(minor, format, sample_points(n));
            spec.vlrs.push((
                "LASF_Projection".into(),
                34735,
                geokey_directory(&[(3072, 0, 1, 32615), (2057, 34736, 1, 0)]),
            ));
            spec.vlrs.push((
                "LASF_Projection".into(),
                34736,
                1.5f64.to_le_bytes().to_vec(),
            ));
            if minor == 4 {
                spec.evlrs.push((
                    "LASF_Projection".into(),
                    2112,
                    UTM15_WKT.as_bytes().to_vec(),
                ));
            }
            out.push(write(&spec));
        }
        for (format, chunking, n) in [
            (3u8, Chunking::Fixed(4), 10usize),
            (1, Chunking::Variable(3), 8),
            (0, Chunking::Fixed(100), 6),
            (7, Chunking::Fixed(4), 9),
            (8, Chunking::Variable(5), 11),
            (6, Chunking::Fixed(3), 7),
        ] {
            let mut spec = Spec::new(minor_for(format), format, sample_points(n));
            spec.extra_bytes = if format == 0 { 2 } else { 0 };
            spec.compress = Some(chunking);
            out.push(write(&spec));
        }
        let mut spec = Spec::new(2, 2, sample_points(6));
        spec.compress = Some(Chunking::Fixed(50_000));
        out.push(to_pointwise(&write(&spec), 0));
        out
    })
}

/// Header fields whose edits matter most (offset, width).
const HEADER_FIELDS: [(usize, usize); 14] = [
    (24, 1),
    (25, 1),
    (94, 2),
    (96, 4),
    (100, 4),
    (104, 1),
    (105, 2),
    (107, 4),
    (131, 8),
    (227, 8),
    (235, 8),
    (243, 4),
    (247, 8),
    (0, 4),
];

#[derive(Debug, Clone)]
enum Mutation {
    Flip(usize, u8),
    Overwrite(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
    /// Write a number into a header field (index into HEADER_FIELDS).
    Field(usize, u64),
    /// Write a 32-bit number anywhere (VLR lengths, chunk table, layers).
    Word(usize, u32),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let interesting = prop_oneof![
        Just(0u64),
        Just(1),
        Just(u64::from(u8::MAX)),
        Just(u64::from(u16::MAX)),
        Just(u64::from(u32::MAX)),
        Just(u64::MAX),
        Just(1u64 << 31),
        0u64..4096,
        any::<u64>(),
    ];
    prop_oneof![
        (any::<usize>(), 0u8..8).prop_map(|(i, b)| Mutation::Flip(i, b)),
        (any::<usize>(), any::<u8>()).prop_map(|(i, v)| Mutation::Overwrite(i, v)),
        any::<usize>().prop_map(Mutation::Truncate),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(i, v)| Mutation::Insert(i, v)),
        (any::<usize>(), 1usize..64).prop_map(|(i, n)| Mutation::Remove(i, n)),
        (0..HEADER_FIELDS.len(), interesting.clone()).prop_map(|(f, v)| Mutation::Field(f, v)),
        (any::<usize>(), interesting.prop_map(|v| v as u32))
            .prop_map(|(i, v)| Mutation::Word(i, v)),
    ]
}

fn apply(bytes: &mut Vec<u8>, m: &Mutation) {
    let len = bytes.len();
    if len == 0 {
        return;
    }
    match m {
        Mutation::Flip(i, b) => bytes[i % len] ^= 1 << b,
        Mutation::Overwrite(i, v) => bytes[i % len] = *v,
        Mutation::Truncate(n) => bytes.truncate(n % len),
        Mutation::Insert(i, v) => {
            let at = i % (len + 1);
            bytes.splice(at..at, v.iter().copied());
        }
        Mutation::Remove(i, n) => {
            let at = i % len;
            let end = (at + n).min(len);
            bytes.drain(at..end);
        }
        Mutation::Field(f, v) => {
            let (at, width) = HEADER_FIELDS[*f];
            if at + width <= len {
                bytes[at..at + width].copy_from_slice(&v.to_le_bytes()[..width]);
            }
        }
        Mutation::Word(i, v) => {
            if len >= 4 {
                let at = i % (len - 3);
                bytes[at..at + 4].copy_from_slice(&v.to_le_bytes());
            }
        }
    }
}

/// A decoded cloud must be self-consistent.
fn check_result(r: std::result::Result<PointCloud, ParseError>) {
    if let Ok(cloud) = r {
        cloud.validate().unwrap();
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: fuzz_cases(), ..ProptestConfig::default() })]

    /// Mutated headers of real-like small files go through `read_header`.
    #[test]
    fn fuzz_las_header_no_panic(
        seed in 0usize..64,
        muts in proptest::collection::vec(mutation(), 1..6),
        random in proptest::collection::vec(any::<u8>(), 0..400),
    ) {
        let seeds = seeds();
        let mut bytes = seeds[seed % seeds.len()].clone();
        // Work on the header block (plus a little) so edits hit fields.
        bytes.truncate(400);
        for m in &muts {
            apply(&mut bytes, m);
        }
        let _ = read_header(&bytes);
        let mut r = random;
        if r.len() >= 4 && seed % 2 == 0 {
            r[..4].copy_from_slice(b"LASF");
        }
        let _ = read_header(&r);
    }

    /// Whole mutated LAS and LAZ files, and random bytes, go through
    /// `read_bytes`.
    #[test]
    fn fuzz_las_no_panic(
        seed in 0usize..64,
        muts in proptest::collection::vec(mutation(), 1..5),
        random in proptest::collection::vec(any::<u8>(), 0..2000),
    ) {
        let seeds = seeds();
        let mut bytes = seeds[seed % seeds.len()].clone();
        for m in &muts {
            apply(&mut bytes, m);
        }
        check_result(read_bytes(&bytes));
        let mut r = random;
        if r.len() >= 4 && seed % 2 == 0 {
            r[..4].copy_from_slice(b"LASF");
        }
        check_result(read_bytes(&r));
    }

    /// LAZ point data corrupted past the header: the LASzip record, the
    /// chunk table and the compressed chunks.
    #[test]
    fn fuzz_laz_no_panic(
        seed in 0usize..7,
        muts in proptest::collection::vec(mutation(), 1..4),
    ) {
        let seeds = seeds();
        let laz: Vec<&Vec<u8>> = seeds.iter().filter(|s| s[104] & 0x80 != 0).collect();
        let mut bytes = laz[seed % laz.len()].clone();
        let start = read_header(&bytes).unwrap().header_size as usize;
        for m in &muts {
            // Keep the public header intact so the damage is in the LAZ parts.
            let mut tail = bytes.split_off(start);
            apply(&mut tail, m);
            bytes.extend_from_slice(&tail);
        }
        check_result(read_bytes(&bytes));
    }
}

#[test]
fn record_writer_layout() {
    // The test writer itself: XYZ and classification at the spec offsets.
    let spec = Spec::new(4, 6, sample_points(2));
    let r = record(&spec, &spec.points[1], 1);
    assert_eq!(r.len(), 30);
    assert_eq!(
        i32::from_le_bytes(r[0..4].try_into().unwrap()),
        spec.points[1].xyz[0]
    );
    assert_eq!(r[16], spec.points[1].class);
}

#[test]
#[ignore = "timing, not a check"]
fn speed_laz_breakdown() {
    let Some(path) = shared_data("brighton/model.laz") else {
        return;
    };
    let bytes = std::fs::read(&path).unwrap();
    let h = read_header(&bytes).unwrap();
    let vlrs = read_vlrs(&bytes, &h).unwrap();
    let rec = vlrs.iter().find(|v| v.record_id == RECORD_LASZIP).unwrap();
    let vlr = ::laz::LazVlr::from_buffer(rec.data).unwrap();
    let start = h.offset_to_point_data as usize;
    let mut out = vec![0u8; h.point_count as usize * usize::from(h.point_record_length)];
    let time = |name: &str, f: &mut dyn FnMut()| {
        let mut best = f64::INFINITY;
        for _ in 0..10 {
            let t = std::time::Instant::now();
            f();
            best = best.min(t.elapsed().as_secs_f64());
        }
        println!("{name}: {:.1} ms", best * 1e3);
    };
    use std::io::{Seek, SeekFrom};
    time("laz::ParLasZipDecompressor", &mut || {
        let mut c = std::io::Cursor::new(&bytes[..]);
        c.seek(SeekFrom::Start(start as u64)).unwrap();
        let mut d = ::laz::ParLasZipDecompressor::new(c, vlr.clone()).unwrap();
        d.decompress_many(&mut out).unwrap();
    });
    time("laz::LasZipDecompressor (1 thread)", &mut || {
        let mut c = std::io::Cursor::new(&bytes[..]);
        c.seek(SeekFrom::Start(start as u64)).unwrap();
        let mut d = ::laz::LasZipDecompressor::new(c, vlr.clone()).unwrap();
        d.decompress_many(&mut out).unwrap();
    });
    time("read_bytes", &mut || {
        read_bytes(&bytes).unwrap();
    });
}

/// A corrupt LAZ stream that makes the `laz` crate's decoder index out of
/// bounds (found by `fuzz_laz_no_panic`): an error, not a panic.
fn corrupt_stream_case() -> Vec<u8> {
    let mut spec = Spec::new(4, 7, sample_points(9));
    spec.compress = Some(Chunking::Fixed(4));
    let mut bytes = write(&spec);
    let start = read_header(&bytes).unwrap().header_size as usize;
    let mut tail = bytes.split_off(start);
    apply(&mut tail, &Mutation::Word(10743521371674242352, u32::MAX));
    bytes.extend_from_slice(&tail);
    bytes
}

#[test]
fn laz_corrupt_stream_is_an_error() {
    let (_, msg) = err_at(&corrupt_stream_case());
    assert!(msg.contains("LASzip decoder failed"), "{msg}");
}

/// A decoder that recurses while reading (as the `laz` crate's GPS-time
/// decoder does on corrupt streams) gets an error from its input once the
/// stack is deep, instead of overflowing the stack.
#[test]
fn depth_guard_stops_runaway_recursion() {
    use std::io::Read;
    fn dive(r: &mut super::laz::DepthGuard<&[u8]>, depth: usize) -> std::io::Result<usize> {
        let mut b = [0u8; 1];
        r.read_exact(&mut b)?;
        let pad = std::hint::black_box([b[0]; 512]);
        dive(r, depth + 1).map(|d| d.max(usize::from(pad[depth % 512])))
    }
    // 4 MiB of input would need gigabytes of stack without the guard.
    let data = vec![0u8; 4 << 20];
    let outcome = super::laz::on_decoder_threads(|| {
        let mut guard = super::laz::DepthGuard::new(&data[..]);
        Ok(dive(&mut guard, 0))
    })
    .unwrap();
    let e = outcome.unwrap_err();
    assert!(e.to_string().contains("too deep"), "{e}");
}
