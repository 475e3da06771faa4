use super::*;
use crate::geometry::{CArm, Pose};
use crate::grid::Grid3;
use crate::phantom::{head_phantom, PhantomOptions};
use crate::xray_mask::find_exclusions;
use nalgebra::Vector3;
use rand::SeedableRng;

/// A cube of `mu` (1/mm) filling a 30^3 grid of 4 mm.
fn cube(mu: f32) -> Volume<f32> {
    let grid = Grid3::new(
        [30; 3],
        Vector3::repeat(4.0),
        Vector3::repeat(-58.0),
        nalgebra::Matrix3::identity(),
    )
    .unwrap();
    Volume::new(grid, vec![mu; 30 * 30 * 30]).unwrap()
}

fn camera() -> Camera {
    CArm::reference(48, 48, 4.0).camera().unwrap()
}

/// Noise-free, scatter-free, unprocessed settings.
fn ideal(kvp: f64) -> XraySettings {
    XraySettings {
        kvp,
        scatter_to_primary: 0.0,
        photons_per_pixel: 1e9,
        blur_sigma_px: 0.0,
        collimation: 0.0,
        marker: false,
        output: IntensityModel::LineIntegral,
        ..XraySettings::default()
    }
}

#[test]
fn the_primary_hardens_thick_paths_and_lowers_bone_contrast_with_kvp() {
    // Water: the effective attenuation per unit of line integral falls with the path (beam
    // hardening), and is close to 1 (the CT's 70 keV) for a 80 kVp beam.
    let water = cube(0.02);
    let identity = Isometry3::identity();
    let drr = render(
        &RayMarcher::new(&water, None).unwrap(),
        &camera(),
        &identity,
        DrrValue::LineIntegral,
    );
    let sim = XraySimulator::new(&water, 0.02, &ideal(80.0)).unwrap();
    let p = sim.primary(&camera(), &identity);
    let effective: Vec<(f32, f64)> = drr
        .data
        .iter()
        .zip(&p.data)
        .filter(|(l, _)| **l > 0.2)
        .map(|(&l, &p)| (l, -(p as f64).ln() / l as f64))
        .collect();
    let thin = effective.iter().min_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
    let thick = effective.iter().max_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
    assert!(thick.0 > 2.0 * thin.0, "{thin:?} {thick:?}");
    assert!(thick.1 < thin.1, "beam hardening: {thin:?} {thick:?}");
    assert!(thin.1 > 0.9 && thin.1 < 1.6, "{thin:?}");

    // Bone (1500 HU and up: all bone) against soft tissue: bone's extra attenuation per unit of
    // CT line integral is larger at 60 kVp than at 120 kVp.
    let bone = cube(0.05);
    let ratio = |kvp: f64| {
        let a = XraySimulator::new(&bone, 0.02, &ideal(kvp)).unwrap();
        let b = XraySimulator::new(&water, 0.02, &ideal(kvp)).unwrap();
        let centre = 24 * 48 + 24;
        let la = -(a.primary(&camera(), &identity).data[centre] as f64).ln();
        let lb = -(b.primary(&camera(), &identity).data[centre] as f64).ln();
        la / lb
    };
    let (low, high) = (ratio(60.0), ratio(120.0));
    assert!(
        low > high + 0.1,
        "bone contrast 60 kVp {low}, 120 kVp {high}"
    );
}

#[test]
fn scatter_has_the_stated_ratio_and_noise_is_poisson() {
    let mut primary = Image2::filled(40, 40, 1.0f32);
    for y in 10..30 {
        for x in 10..30 {
            primary.data[y * 40 + x] = 0.2;
        }
    }
    let total = processing::add_scatter(&primary, 0.8, 6.0);
    let (mut sp, mut ss) = (0.0, 0.0);
    for (p, t) in primary.data.iter().zip(&total.data) {
        if *p < 0.95 {
            sp += *p as f64;
            ss += (*t - *p) as f64;
        }
    }
    assert!((ss / sp - 0.8).abs() < 1e-4, "{}", ss / sp);

    // A flat field of 400 photons: counts with mean and variance 400.
    let flat = Image2::filled(100, 100, 1.0f32);
    let all = Image2::filled(100, 100, true);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let counts = processing::detect(&flat, &all, 400.0, 0.0, &mut rng);
    let n = counts.data.len() as f64;
    let mean = counts.data.iter().map(|&v| v as f64).sum::<f64>() / n;
    let var = counts
        .data
        .iter()
        .map(|&v| (v as f64 - mean).powi(2))
        .sum::<f64>()
        / n;
    assert!((mean - 400.0).abs() < 2.0, "{mean}");
    assert!((var / 400.0 - 1.0).abs() < 0.08, "{var}");
}

#[test]
fn processed_images_are_16_bit_with_a_border_and_a_marker_that_are_found() {
    let volume = head_phantom(&PhantomOptions {
        seed: 2,
        dims: [32; 3],
        voxel_mm: 6.0,
    })
    .unwrap();
    let sim = XraySimulator::new(&volume, 0.02, &XraySettings::default()).unwrap();
    let pose = Pose::new([0.0; 6], volume.grid.centre_in_ct());
    let cam = CArm::reference(96, 96, 2.5).camera().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let x = sim.simulate(&cam, &pose.world_from_ct(), &mut rng);
    assert_eq!(x.model, IntensityModel::Processed);
    assert!(x
        .image
        .data
        .iter()
        .all(|&v| (0.0..=65535.0).contains(&v) && v.fract() == 0.0));
    // What the pixels alone give masks the border and the marker, and keeps most of the field.
    let found = find_exclusions(&x.image);
    assert!(
        found.border_lines.iter().all(|&n| n >= 5),
        "{:?}",
        found.border_lines
    );
    assert!(found.markers >= 1);
    let field = x.field.data.iter().filter(|&&f| f).count();
    let kept = found
        .mask
        .data
        .iter()
        .zip(&x.field.data)
        .filter(|(&m, &f)| m && f)
        .count();
    let leaked = found
        .mask
        .data
        .iter()
        .zip(&x.field.data)
        .filter(|(&m, &f)| m && !f)
        .count();
    assert_eq!(leaked, 0, "no border or marker pixel is kept");
    assert!(kept as f64 > 0.85 * field as f64, "{kept} of {field}");
    // Bone is bright: the processed image correlates positively with the DRR in the field.
    let drr = render(
        &RayMarcher::new(&volume, None).unwrap(),
        &cam,
        &pose.world_from_ct(),
        DrrValue::LineIntegral,
    );
    let pairs: Vec<(f64, f64)> = drr
        .data
        .iter()
        .zip(&x.image.data)
        .zip(&x.field.data)
        .filter(|(_, &f)| f)
        .map(|((&a, &b), _)| (a as f64, b as f64))
        .collect();
    let n = pairs.len() as f64;
    let (ma, mb) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let cov: f64 = pairs.iter().map(|p| (p.0 - ma) * (p.1 - mb)).sum();
    assert!(cov > 0.0);
}

#[test]
fn raw_output_round_trips_to_the_log_and_bad_settings_are_named() {
    let water = cube(0.02);
    let identity = Isometry3::identity();
    let raw = XraySimulator::new(
        &water,
        0.02,
        &XraySettings {
            output: IntensityModel::Raw,
            ..ideal(80.0)
        },
    )
    .unwrap();
    let log = XraySimulator::new(&water, 0.02, &ideal(80.0)).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let counts = raw.simulate(&camera(), &identity, &mut rng).image;
    let l = log.simulate(&camera(), &identity, &mut rng).image;
    let back = IntensityModel::Raw.registration_target(&counts, None);
    // The same up to the flat-field constant (the open beam is in view: nearly 0).
    let offset = back.data[0] - l.data[0];
    for (a, b) in back.data.iter().zip(&l.data) {
        assert!((a - b - offset).abs() < 1e-3, "{a} {b}");
    }
    assert!(offset.abs() < 1e-3);

    for (field, settings) in [
        (
            "kvp",
            XraySettings {
                kvp: 200.0,
                ..XraySettings::default()
            },
        ),
        (
            "photons_per_pixel",
            XraySettings {
                photons_per_pixel: f64::NAN,
                ..XraySettings::default()
            },
        ),
        (
            "bone_full_hu",
            XraySettings {
                bone_full_hu: 50.0,
                ..XraySettings::default()
            },
        ),
    ] {
        let e = XraySimulator::new(&water, 0.02, &settings).err().unwrap();
        assert!(e.to_string().contains(field), "{e}");
    }
}
