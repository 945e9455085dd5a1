//! A tiny LAS / LAZ writer for building test fixtures (test builds only).

use super::header::{HEADER_SIZE_1_0, HEADER_SIZE_1_3, HEADER_SIZE_1_4, min_record_length};
use laz::{LasZipCompressor, LazVlrBuilder};
use std::io::{Cursor, Seek, SeekFrom, Write};

/// One point in integer (stored) coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct TestPoint {
    pub xyz: [i32; 3],
    pub intensity: u16,
    /// Full classification byte (formats 0-5 may carry flag bits 5-7).
    pub class: u8,
    pub rgb: [u16; 3],
}

/// How LAZ chunks are laid out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Chunking {
    Fixed(u32),
    /// Variable-size chunks of these many points each (the last takes the rest).
    Variable(usize),
}

/// A file to write.
#[derive(Debug, Clone)]
pub(crate) struct Spec {
    pub minor: u8,
    pub format: u8,
    pub extra_bytes: u16,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    pub points: Vec<TestPoint>,
    /// (user id, record id, payload)
    pub vlrs: Vec<(String, u16, Vec<u8>)>,
    /// LAS 1.4 EVLRs written after the point data.
    pub evlrs: Vec<(String, u16, Vec<u8>)>,
    pub compress: Option<Chunking>,
    pub global_encoding: u16,
}

impl Spec {
    pub(crate) fn new(minor: u8, format: u8, points: Vec<TestPoint>) -> Self {
        Self {
            minor,
            format,
            extra_bytes: 0,
            scale: [0.01, 0.01, 0.001],
            offset: [1000.0, 2000.0, -5.0],
            points,
            vlrs: Vec::new(),
            evlrs: Vec::new(),
            compress: None,
            global_encoding: 0,
        }
    }

    pub(crate) fn record_len(&self) -> u16 {
        min_record_length(self.format).unwrap_or(0) + self.extra_bytes
    }
}

/// `n` deterministic points with varied values.
pub(crate) fn sample_points(n: usize) -> Vec<TestPoint> {
    (0..n)
        .map(|i| {
            let i = i as i32;
            TestPoint {
                xyz: [
                    i * 37 - 5000,
                    (i % 7919) * 91 % 7919 - 3000,
                    ((i64::from(i) * i64::from(i)) % 10007) as i32 - 2000,
                ],
                intensity: (i as u16).wrapping_mul(251),
                class: (i % 19) as u8 | if i % 7 == 0 { 0x80 } else { 0 },
                rgb: [
                    (i as u16).wrapping_mul(1031),
                    (i as u16).wrapping_mul(2053),
                    (i as u16).wrapping_mul(4099),
                ],
            }
        })
        .collect()
}

/// Encode one point record of `spec.format`.
pub(crate) fn record(spec: &Spec, p: &TestPoint, index: usize) -> Vec<u8> {
    let len = usize::from(spec.record_len());
    let mut r = vec![0u8; len];
    for k in 0..3 {
        r[4 * k..4 * k + 4].copy_from_slice(&p.xyz[k].to_le_bytes());
    }
    r[12..14].copy_from_slice(&p.intensity.to_le_bytes());
    let legacy = spec.format < 6;
    let gps = 1000.0 + index as f64 * 0.25;
    if legacy {
        r[14] = 0b0000_1001; // return 1 of 1
        r[15] = p.class;
        r[16] = 3; // scan angle rank
        r[17] = 7; // user data
        r[18..20].copy_from_slice(&42u16.to_le_bytes());
        if spec.format != 0 && spec.format != 2 {
            r[20..28].copy_from_slice(&gps.to_le_bytes());
        }
    } else {
        r[14] = 0b0001_0001;
        r[15] = 0;
        r[16] = p.class;
        r[17] = 7;
        r[18..20].copy_from_slice(&(-120i16).to_le_bytes());
        r[20..22].copy_from_slice(&42u16.to_le_bytes());
        r[22..30].copy_from_slice(&gps.to_le_bytes());
    }
    let rgb_at = match spec.format {
        2 => Some(20),
        3 | 5 => Some(28),
        7 | 8 | 10 => Some(30),
        _ => None,
    };
    if let Some(at) = rgb_at {
        for k in 0..3 {
            r[at + 2 * k..at + 2 * k + 2].copy_from_slice(&p.rgb[k].to_le_bytes());
        }
    }
    if matches!(spec.format, 8 | 10) {
        r[36..38].copy_from_slice(&(p.rgb[0] ^ 0x5A5A).to_le_bytes());
    }
    let base = usize::from(min_record_length(spec.format).unwrap_or(0));
    for (k, b) in r[base..].iter_mut().enumerate() {
        *b = (index + k) as u8;
    }
    r
}

fn vlr_bytes(user: &str, id: u16, data: &[u8], extended: bool) -> Vec<u8> {
    let mut v = Vec::new();
    v.extend_from_slice(&0u16.to_le_bytes());
    let mut u = [0u8; 16];
    u[..user.len()].copy_from_slice(user.as_bytes());
    v.extend_from_slice(&u);
    v.extend_from_slice(&id.to_le_bytes());
    if extended {
        v.extend_from_slice(&(data.len() as u64).to_le_bytes());
    } else {
        v.extend_from_slice(&(data.len() as u16).to_le_bytes());
    }
    let mut d = [0u8; 32];
    d[..4].copy_from_slice(b"test");
    v.extend_from_slice(&d);
    v.extend_from_slice(data);
    v
}

/// Write the whole file.
pub(crate) fn write(spec: &Spec) -> Vec<u8> {
    let header_size = match spec.minor {
        0..=2 => HEADER_SIZE_1_0,
        3 => HEADER_SIZE_1_3,
        _ => HEADER_SIZE_1_4,
    };
    let record_len = spec.record_len();
    let records: Vec<u8> = spec
        .points
        .iter()
        .enumerate()
        .flat_map(|(i, p)| record(spec, p, i))
        .collect();

    let mut vlrs = spec.vlrs.clone();
    let laz_vlr = spec.compress.map(|chunking| {
        let builder = LazVlrBuilder::default()
            .with_point_format(spec.format, spec.extra_bytes)
            .unwrap();
        let builder = match chunking {
            Chunking::Fixed(n) => builder.with_fixed_chunk_size(n),
            Chunking::Variable(_) => builder.with_variable_chunk_size(),
        };
        let vlr = builder.build();
        let mut data = Vec::new();
        vlr.write_to(&mut data).unwrap();
        vlrs.push(("laszip encoded".to_string(), 22204, data));
        vlr
    });
    let vlr_block: Vec<u8> = vlrs
        .iter()
        .flat_map(|(u, id, d)| vlr_bytes(u, *id, d, false))
        .collect();
    let offset_to_points = u32::from(header_size) + vlr_block.len() as u32;

    let mut h = vec![0u8; usize::from(header_size)];
    h[0..4].copy_from_slice(b"LASF");
    h[6..8].copy_from_slice(&spec.global_encoding.to_le_bytes());
    h[24] = 1;
    h[25] = spec.minor;
    h[26..30].copy_from_slice(b"TEST");
    h[58..64].copy_from_slice(b"skyloc");
    h[90..92].copy_from_slice(&100u16.to_le_bytes());
    h[92..94].copy_from_slice(&2024u16.to_le_bytes());
    h[94..96].copy_from_slice(&header_size.to_le_bytes());
    h[96..100].copy_from_slice(&offset_to_points.to_le_bytes());
    h[100..104].copy_from_slice(&(vlrs.len() as u32).to_le_bytes());
    h[104] = spec.format | if spec.compress.is_some() { 0x80 } else { 0 };
    h[105..107].copy_from_slice(&record_len.to_le_bytes());
    let n = spec.points.len();
    let legacy_count = if spec.format < 6 || spec.minor < 4 {
        n as u32
    } else {
        0
    };
    h[107..111].copy_from_slice(&legacy_count.to_le_bytes());
    h[111..115].copy_from_slice(&legacy_count.to_le_bytes());
    for k in 0..3 {
        h[131 + 8 * k..139 + 8 * k].copy_from_slice(&spec.scale[k].to_le_bytes());
        h[155 + 8 * k..163 + 8 * k].copy_from_slice(&spec.offset[k].to_le_bytes());
        let vals = spec
            .points
            .iter()
            .map(|p| f64::from(p.xyz[k]) * spec.scale[k] + spec.offset[k]);
        let max = vals.clone().fold(f64::MIN, f64::max);
        let min = vals.fold(f64::MAX, f64::min);
        let (max, min) = if n == 0 { (0.0, 0.0) } else { (max, min) };
        h[179 + 16 * k..187 + 16 * k].copy_from_slice(&max.to_le_bytes());
        h[187 + 16 * k..195 + 16 * k].copy_from_slice(&min.to_le_bytes());
    }
    if spec.minor >= 4 {
        h[247..255].copy_from_slice(&(n as u64).to_le_bytes());
        h[255..263].copy_from_slice(&(n as u64).to_le_bytes());
    }

    let mut file = Cursor::new(Vec::new());
    file.write_all(&h).unwrap();
    file.write_all(&vlr_block).unwrap();
    match (laz_vlr, spec.compress) {
        (Some(vlr), Some(chunking)) => {
            let mut c = LasZipCompressor::new(&mut file, vlr).unwrap();
            match chunking {
                Chunking::Fixed(_) => c.compress_many(&records).unwrap(),
                Chunking::Variable(per) => {
                    let bytes_per = per.max(1) * usize::from(record_len);
                    c.compress_chunks(records.chunks(bytes_per)).unwrap();
                }
            }
            c.done().unwrap();
        }
        _ => file.write_all(&records).unwrap(),
    }
    file.seek(SeekFrom::End(0)).unwrap();
    if spec.minor >= 4 && !spec.evlrs.is_empty() {
        let start = file.position();
        for (u, id, d) in &spec.evlrs {
            file.write_all(&vlr_bytes(u, *id, d, true)).unwrap();
        }
        let mut out = file.into_inner();
        out[235..243].copy_from_slice(&start.to_le_bytes());
        out[243..247].copy_from_slice(&(spec.evlrs.len() as u32).to_le_bytes());
        return out;
    }
    file.into_inner()
}

/// A GeoKey directory payload with the given (id, location, count, value)
/// entries.
pub(crate) fn geokey_directory(keys: &[(u16, u16, u16, u16)]) -> Vec<u8> {
    let mut words = vec![1u16, 1, 0, keys.len() as u16];
    for &(a, b, c, d) in keys {
        words.extend_from_slice(&[a, b, c, d]);
    }
    words.iter().flat_map(|w| w.to_le_bytes()).collect()
}
