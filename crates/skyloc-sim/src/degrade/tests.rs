use super::*;

fn image(w: usize, h: usize, f: impl Fn(usize, usize, usize) -> u8) -> Raster<u8> {
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            for ch in 0..3 {
                data.push(f(x, y, ch));
            }
        }
    }
    Raster::new(w, h, 3, data).unwrap()
}

fn gradient(w: usize, h: usize) -> Raster<u8> {
    image(w, h, |x, y, ch| ((x * 7 + y * 3 + ch * 50) % 256) as u8)
}

fn flat(w: usize, h: usize, v: u8) -> Raster<u8> {
    image(w, h, |_, _, _| v)
}

#[test]
fn srgb_round_trip_and_quantiser() {
    for v in 0..=255u8 {
        let l = srgb_to_linear(f64::from(v) / 255.0);
        assert!((linear_to_srgb(l) * 255.0 - f64::from(v)).abs() < 1e-9);
        assert_eq!(Quantiser::new(None).quantise(l), v);
    }
    let q = Quantiser::new(None);
    assert_eq!(q.quantise(-1.0), 0);
    assert_eq!(q.quantise(2.0), 255);
    assert_eq!(q.quantise(f64::NAN), 0);
    // Independent: 0.5 linear is sRGB 0.7354 -> 187.5... -> 188.
    assert_eq!(q.quantise(0.5), (linear_to_srgb(0.5) * 255.0).round() as u8);
    let g = Quantiser::new(Some(2.0));
    assert_eq!(g.quantise(0.25), 128);
    // The table-accelerated quantiser equals the binary search everywhere,
    // including on the boundaries themselves.
    let mut rng = SplitMix64::new(1);
    for q in [
        Quantiser::new(None),
        Quantiser::new(Some(1.0)),
        Quantiser::new(Some(8.0)),
    ] {
        let mut xs: Vec<f64> = (0..20_000).map(|_| rng.uniform() * 1.1 - 0.05).collect();
        xs.extend(q.bounds.iter().flat_map(|&b| {
            [
                b,
                f64::from_bits(b.to_bits() - 1),
                f64::from_bits(b.to_bits() + 1),
            ]
        }));
        xs.extend([0.0, 1.0, 1e-300, 0.999_999_999]);
        for x in xs {
            assert_eq!(q.quantise(x), q.quantise_reference(x), "{x}");
        }
    }
}

#[test]
fn mean_luminance_of_known_images() {
    assert!((mean_luminance(&flat(4, 3, 255)).unwrap() - 1.0).abs() < 1e-12);
    assert_eq!(mean_luminance(&flat(4, 3, 0)).unwrap(), 0.0);
    let g = mean_luminance(&flat(4, 3, 128)).unwrap();
    assert!((g - 0.215_860_5).abs() < 1e-6, "{g}");
    let bad = Raster::new(2, 2, 1, vec![0u8; 4]).unwrap();
    assert!(mean_luminance(&bad).is_err());
}

#[test]
fn low_light_scales_luminance_before_noise() {
    let img = image(64, 48, |x, y, ch| (60 + (x * 2 + y + ch * 20) % 190) as u8);
    let p = LowLightParams {
        exposure: 0.1,
        full_well_e: 1e12,
        read_noise_e: 0.0,
        gain: 1.0,
        colour_cast: None,
        output_gamma: None,
    };
    let out = low_light(&img, &p, 1).unwrap();
    let (a, b) = (mean_luminance(&img).unwrap(), mean_luminance(&out).unwrap());
    assert!((b / a - 0.1).abs() < 0.003, "ratio {}", b / a);
    // Gain compensates exposure.
    let out = low_light(&img, &LowLightParams { gain: 10.0, ..p }, 1).unwrap();
    let r = mean_luminance(&out).unwrap() / a;
    assert!((r - 1.0).abs() < 0.01, "{r}");
}

fn mean_var(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let v: Vec<f64> = v.collect();
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (
        m,
        v.iter().map(|x| (x - m) * (x - m)).sum::<f64>() / (n - 1.0),
    )
}

#[test]
fn low_light_noise_matches_poisson_gaussian() {
    // Flat grey 128, linear output (gamma 1) so variance is in code units.
    let img = flat(200, 200, 128);
    let lin = srgb_to_linear(128.0 / 255.0);
    for (full_well, read) in [(200.0, 2.0), (40.0, 1.5)] {
        let p = LowLightParams {
            exposure: 1.0,
            full_well_e: full_well,
            read_noise_e: read,
            gain: 1.0,
            colour_cast: None,
            output_gamma: Some(1.0),
        };
        let out = low_light(&img, &p, 7).unwrap();
        let (m, v) = mean_var(out.data.iter().map(|&b| f64::from(b)));
        let lambda = lin * full_well; // 43.2 (normal branch), 8.6 (exact)
        let scale = 255.0 / full_well;
        let expect_m = lambda * scale;
        // Quantisation adds 1/12 code^2.
        let expect_v = (lambda + read * read) * scale * scale + 1.0 / 12.0;
        assert!(
            (m - expect_m).abs() < 0.05 * expect_m.sqrt(),
            "{m} vs {expect_m}"
        );
        assert!((v / expect_v - 1.0).abs() < 0.03, "{v} vs {expect_v}");
    }
}

#[test]
fn exact_poisson_sampler_statistics() {
    let mut rng = SplitMix64::new(3);
    let n = 100_000;
    let lambda = 3.0;
    let xs: Vec<f64> = (0..n).map(|_| rng.poisson(lambda)).collect();
    let (m, v) = mean_var(xs.iter().copied());
    assert!((m - 3.0).abs() < 0.03 && (v - 3.0).abs() < 0.08, "{m} {v}");
    let p0 = xs.iter().filter(|&&x| x == 0.0).count() as f64 / n as f64;
    assert!((p0 - (-3.0f64).exp()).abs() < 0.004, "{p0}");
    assert!(xs.iter().all(|x| x.fract() == 0.0));
    assert_eq!(rng.poisson(0.0), 0.0);
}

#[test]
fn low_light_presets_darken_and_are_deterministic() {
    let img = gradient(64, 48);
    let base = mean_luminance(&img).unwrap();
    let mut last = base;
    for p in [
        LowLightParams::evening(),
        LowLightParams::night(),
        LowLightParams::dark_night(),
    ] {
        let a = low_light(&img, &p, 5).unwrap();
        assert_eq!(a, low_light(&img, &p, 5).unwrap());
        assert_ne!(a.data, low_light(&img, &p, 6).unwrap().data);
        let l = mean_luminance(&a).unwrap();
        assert!(l < last, "{l} !< {last}");
        last = l;
    }
    assert!(
        low_light(
            &img,
            &LowLightParams {
                exposure: -1.0,
                ..Default::default()
            },
            0
        )
        .is_err()
    );
}

#[test]
fn drop_fraction_is_exact() {
    let img = flat(77, 53, 200);
    for (fraction, block) in [(0.7, 16), (0.0, 8), (1.0, 5), (0.33, 1), (0.5, 100)] {
        let p = DropParams {
            fraction,
            block_px: block,
            fill: [0; 3],
        };
        let out = drop_blocks(&img, &p, 9).unwrap();
        let black = out.data.chunks(3).filter(|p| p == &[0, 0, 0]).count();
        assert_eq!(black, (fraction * 77.0 * 53.0).round() as usize);
        assert_eq!(out, drop_blocks(&img, &p, 9).unwrap());
    }
    let p = DropParams::default();
    assert_ne!(
        drop_blocks(&img, &p, 1).unwrap().data,
        drop_blocks(&img, &p, 2).unwrap().data
    );
    assert!(drop_blocks(&img, &DropParams { fraction: 1.5, ..p }, 0).is_err());
}

#[test]
fn salt_pepper_count_is_exact() {
    let img = flat(101, 37, 100);
    let p = SaltPepperParams::default();
    let out = salt_pepper(&img, &p, 4).unwrap();
    let changed: Vec<&[u8]> = out
        .data
        .chunks(3)
        .filter(|p| p != &[100, 100, 100])
        .collect();
    assert_eq!(changed.len(), (0.02 * 101.0 * 37.0f64).round() as usize);
    assert!(
        changed
            .iter()
            .all(|p| p == &[0, 0, 0] || p == &[255, 255, 255])
    );
    let white = changed.iter().filter(|p| p[0] == 255).count();
    assert!(white > 10 && white < changed.len() - 10);
    assert_eq!(out, salt_pepper(&img, &p, 4).unwrap());
    assert_ne!(out.data, salt_pepper(&img, &p, 5).unwrap().data);
    let all = salt_pepper(
        &img,
        &SaltPepperParams {
            fraction: 1.0,
            salt_probability: 1.0,
        },
        0,
    )
    .unwrap();
    assert!(all.data.iter().all(|&v| v == 255));
}

#[test]
fn shrink_constant_is_identity_and_checkerboard_loses_detail() {
    let c = image(50, 30, |_, _, ch| [10, 128, 250][ch]);
    assert_eq!(shrink(&c, &ShrinkParams::default()).unwrap(), c);
    let board = image(50, 30, |x, y, _| if (x + y) % 2 == 0 { 0 } else { 255 });
    let out = shrink(&board, &ShrinkParams { factor: 0.2 }).unwrap();
    // The 1-px checkerboard averages to mid-grey everywhere.
    assert!(
        out.data.iter().all(|&v| (120..=135).contains(&v)),
        "{:?}",
        &out.data[..12]
    );
    // Factor 1 is the identity.
    assert_eq!(
        shrink(&board, &ShrinkParams { factor: 1.0 }).unwrap(),
        board
    );
    // A coarse left/right split keeps its mean level.
    let half = image(40, 20, |x, _, _| if x < 20 { 0 } else { 200 });
    let out = shrink(&half, &ShrinkParams { factor: 0.25 }).unwrap();
    assert_eq!(out.get(0, 5, 0), Some(0));
    assert_eq!(out.get(39, 5, 0), Some(200));
    assert!(shrink(&half, &ShrinkParams { factor: 0.0 }).is_err());
}

#[test]
fn area_weights_sum_to_one() {
    for (n, m) in [(50, 10), (37, 7), (5, 5), (9, 1)] {
        for taps in area_weights(n, m) {
            let s: f32 = taps.iter().map(|t| t.1).sum();
            assert!((s - 1.0).abs() < 1e-6);
        }
    }
}

#[test]
fn motion_blur_spreads_an_impulse() {
    let mut img = flat(41, 41, 0);
    let centre = (20 * 41 + 20) * 3;
    img.data[centre..centre + 3].fill(255);
    for (len, angle, along_x) in [(9.0, 0.0, true), (7.0, 90.0, false), (5.0, 180.0, true)] {
        let out = motion_blur(
            &img,
            &MotionBlurParams {
                length_px: len,
                angle_deg: angle,
            },
        )
        .unwrap();
        let lit: Vec<(usize, usize)> = (0..41)
            .flat_map(|y| (0..41).map(move |x| (x, y)))
            .filter(|&(x, y)| out.get(x, y, 0).unwrap() > 0)
            .collect();
        assert_eq!(lit.len(), len as usize, "{lit:?}");
        for &(x, y) in &lit {
            if along_x {
                assert_eq!(y, 20);
            } else {
                assert_eq!(x, 20);
            }
        }
        let sum: u32 = out.data.iter().step_by(3).map(|&v| u32::from(v)).sum();
        assert!((i64::from(sum) - 255).abs() <= len as i64, "{sum}");
    }
    // Diagonal kernel sums to 1 and is symmetric.
    let k = line_kernel(&MotionBlurParams {
        length_px: 12.0,
        angle_deg: 30.0,
    });
    let s: f32 = k.iter().map(|t| t.2).sum();
    assert!((s - 1.0).abs() < 1e-5);
    for &(dx, dy, w) in &k {
        let m = k.iter().find(|t| t.0 == -dx && t.1 == -dy).unwrap();
        assert!((m.2 - w).abs() < 1e-6);
    }
    // Kernels wider than the image clamp at both edges.
    let tiny = gradient(3, 2);
    let long = MotionBlurParams {
        length_px: 21.0,
        angle_deg: 0.0,
    };
    let out = motion_blur(&tiny, &long).unwrap();
    let manual: Vec<u8> = (0..2usize)
        .flat_map(|y| {
            let tiny = &tiny;
            (0..3i32).flat_map(move |x| {
                (0..3).map(move |ch| {
                    let s: f32 = (-10i32..=10)
                        .map(|d| f32::from(tiny.get((x + d).clamp(0, 2) as usize, y, ch).unwrap()))
                        .sum();
                    (s / 21.0).round() as u8
                })
            })
        })
        .collect();
    for (a, b) in out.data.iter().zip(&manual) {
        assert!(a.abs_diff(*b) <= 1, "{:?} vs {manual:?}", out.data);
    }
    // Constant images are unchanged (edges clamped).
    let c = flat(20, 10, 77);
    assert_eq!(motion_blur(&c, &MotionBlurParams::default()).unwrap(), c);
}

#[test]
fn haze_limits() {
    let img = gradient(30, 20);
    let p = HazeParams {
        beta_per_m: 0.01,
        airlight: [220, 225, 230],
        distance_m: 0.0,
    };
    assert_eq!(haze(&img, None, &p).unwrap(), img);
    let far = haze(
        &img,
        None,
        &HazeParams {
            distance_m: 1e5,
            ..p
        },
    )
    .unwrap();
    assert!(far.data.chunks(3).all(|px| px == [220, 225, 230]));
    // Depth: 0 at left half, NaN (sky) at right half.
    let depth = Raster::new(
        30,
        20,
        1,
        (0..600)
            .map(|i| if i % 30 < 15 { 0.0 } else { f32::NAN })
            .collect(),
    )
    .unwrap();
    let out = haze(&img, Some(&depth), &p).unwrap();
    assert_eq!(out.get(3, 4, 1), img.get(3, 4, 1));
    assert_eq!(out.get(20, 4, 1), Some(225));
    // Intermediate: exact Koschmieder in linear light at 100 m.
    let grey = flat(4, 4, 50);
    let mid = haze(
        &grey,
        None,
        &HazeParams {
            distance_m: 100.0,
            ..p
        },
    )
    .unwrap();
    let t = (-1.0f64).exp();
    let lin = srgb_to_linear(50.0 / 255.0) * t + srgb_to_linear(220.0 / 255.0) * (1.0 - t);
    assert_eq!(
        mid.get(0, 0, 0),
        Some((linear_to_srgb(lin) * 255.0).round() as u8)
    );
    let wrong = Raster::new(3, 3, 1, vec![0f32; 9]).unwrap();
    assert!(haze(&img, Some(&wrong), &p).is_err());
}

#[test]
fn degradation_serde_and_apply() {
    let all = [
        Degradation::LowLight(LowLightParams::dark_night()),
        Degradation::Drop(DropParams::default()),
        Degradation::Shrink(ShrinkParams::default()),
        Degradation::SaltPepper(SaltPepperParams::default()),
        Degradation::MotionBlur(MotionBlurParams {
            length_px: 11.0,
            angle_deg: 33.0,
        }),
        Degradation::Haze(HazeParams::default()),
    ];
    let img = gradient(32, 24);
    for d in all {
        let json = serde_json::to_string(&d).unwrap();
        assert!(
            json.starts_with(&format!("{{\"kind\":\"{}\"", d.kind())),
            "{json}"
        );
        let back: Degradation = serde_json::from_str(&json).unwrap();
        assert_eq!(back, d);
        let a = d.apply(&img, None, 3).unwrap();
        assert_eq!(a, back.apply(&img, None, 3).unwrap());
        assert_eq!((a.width, a.height, a.bands), (32, 24, 3));
    }
    let d: Degradation = serde_json::from_str(r#"{"kind":"salt_pepper","fraction":0.1}"#).unwrap();
    assert_eq!(
        d,
        Degradation::SaltPepper(SaltPepperParams {
            fraction: 0.1,
            salt_probability: 0.5
        })
    );
    let chain = [
        Degradation::Haze(HazeParams::default()),
        Degradation::LowLight(LowLightParams::night()),
    ];
    let c = Degradation::apply_all(&chain, &img, None, 1).unwrap();
    assert_eq!(c, Degradation::apply_all(&chain, &img, None, 1).unwrap());
}

#[test]
fn rows_are_independent_of_threads() {
    let img = gradient(64, 40);
    let p = LowLightParams::night();
    let par = low_light(&img, &p, 11).unwrap();
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    let ser = pool.install(|| low_light(&img, &p, 11).unwrap());
    assert_eq!(par, ser);
}

#[test]
fn season_identity_keeps_every_byte_and_autumn_turns_foliage() {
    let img = gradient(64, 40);
    let identity = SeasonParams {
        gains: [1.0; 3],
        saturation: 1.0,
        vegetation_hue_deg: 0.0,
        vegetation_value: 1.0,
    };
    assert_eq!(season(&img, &identity).unwrap().data, img.data);
    // Grey pixels are not vegetation: only the light's gains act on them.
    let grey = flat(8, 8, 128);
    let neutral = SeasonParams {
        gains: [1.0; 3],
        saturation: 0.5,
        ..SeasonParams::autumn()
    };
    assert_eq!(season(&grey, &neutral).unwrap().data, grey.data);
    // Foliage green (60, 140, 50): autumn moves its hue towards yellow
    // (red rises relative to green); a roof's red (150, 60, 50) is not
    // vegetation and keeps its hue order.
    let leaf = image(4, 4, |_, _, ch| [60u8, 140, 50][ch]);
    let a = season(&leaf, &SeasonParams::autumn()).unwrap();
    let (r, g) = (f64::from(a.data[0]), f64::from(a.data[1]));
    assert!(r / g > 60.0 / 140.0 + 0.3, "{:?}", &a.data[..3]);
    let roof = image(4, 4, |_, _, ch| [150u8, 60, 50][ch]);
    let b = season(&roof, &SeasonParams::autumn()).unwrap();
    assert!(
        b.data[0] > b.data[1] && b.data[1] >= b.data[2],
        "{:?}",
        &b.data[..3]
    );
    // Hue rotation by 0 and back by a full turn is the identity.
    let c = [0.2, 0.55, 0.2];
    for (x, y) in rotate_hue(c, 360.0, 1.0).iter().zip(c) {
        assert!((x - y).abs() < 1e-12);
    }
    let bad = SeasonParams {
        saturation: f64::NAN,
        ..SeasonParams::autumn()
    };
    assert!(
        season(&img, &bad)
            .unwrap_err()
            .to_string()
            .contains("season.saturation")
    );
}

#[test]
fn cloud_shadows_only_darken_deterministically() {
    let img = flat(200, 150, 180);
    let p = CloudShadowParams {
        clouds_per_megapixel: 100.0,
        ..CloudShadowParams::default()
    };
    let a = cloud_shadow(&img, &p, 7).unwrap();
    assert!(a.data.iter().all(|&v| v <= 180));
    // Some pixels darkened to near the full darkness, some untouched.
    let darkest = *a.data.iter().min().unwrap();
    let lin = |v: u8| srgb_to_linear(f64::from(v) / 255.0);
    assert!(
        lin(darkest) < lin(180) * (1.0 - 0.5 * p.darkness),
        "{darkest}"
    );
    assert_eq!(a, cloud_shadow(&img, &p, 7).unwrap());
    assert_ne!(a, cloud_shadow(&img, &p, 8).unwrap());
    let none = CloudShadowParams { darkness: 0.0, ..p };
    assert_eq!(cloud_shadow(&img, &none, 7).unwrap().data, img.data);
    // Through the record, with its seed.
    let rec = Degradation::CloudShadow(p);
    assert_eq!(rec.kind(), "cloud_shadow");
    assert_eq!(rec.apply(&img, None, 7).unwrap(), a);
    let json = serde_json::to_string(&Degradation::Season(SeasonParams::winter())).unwrap();
    assert!(json.contains("\"kind\":\"season\""), "{json}");
    let back: Degradation = serde_json::from_str(&json).unwrap();
    assert_eq!(back, Degradation::Season(SeasonParams::winter()));
}
