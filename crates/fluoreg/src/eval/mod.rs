//! Evaluation: target registration error, projection error, seeded random poses and noise;
//! [`score()`] (the one scoring of the demo, `register`, experiments and tests), [`setup`] (a
//! volume with AP and lateral views, seeded cases) and [`experiment`] (the experiment
//! protocols and their summaries). A public namespace of the crate, beside its root.

pub mod experiment;
pub mod score;
pub mod setup;

pub use score::{default_target_points, score, Score};

use nalgebra::{Isometry3, Point3, Rotation3, Unit, Vector3};
use rand::Rng;

use crate::geometry::{angles_deg_from_rotation, Camera, Pose, PoseParams};
use crate::register::View;
use crate::render::{render, DrrValue, Renderer};
use crate::volume::Image2;

/// Target points: a regular grid with `step_mm` spacing filling a cube of side `side_mm`
/// centred on `centre_in_ct` (CT coordinates). The defaults of the paper's evaluation are a
/// 200 mm cube and a 10 mm step (21^3 = 9261 points).
pub fn target_points(centre_in_ct: &Point3<f64>, side_mm: f64, step_mm: f64) -> Vec<Point3<f64>> {
    let n = (side_mm / step_mm).floor() as i64;
    let half = n as f64 * step_mm / 2.0;
    let mut points = Vec::with_capacity(((n + 1) * (n + 1) * (n + 1)) as usize);
    for k in 0..=n {
        for j in 0..=n {
            for i in 0..=n {
                let offset =
                    Vector3::new(i as f64, j as f64, k as f64) * step_mm - Vector3::repeat(half);
                points.push(centre_in_ct + offset);
            }
        }
    }
    points
}

/// Mean target registration error (mm): the mean distance between each point mapped by the
/// true and by the found `world_from_ct` (van de Kraats et al., IEEE TMI 24(9), 2005).
pub fn mean_tre(
    true_world_from_ct: &Isometry3<f64>,
    found_world_from_ct: &Isometry3<f64>,
    points_in_ct: &[Point3<f64>],
) -> f64 {
    let sum: f64 = points_in_ct
        .iter()
        .map(|p| (true_world_from_ct * p - found_world_from_ct * p).norm())
        .sum();
    sum / points_in_ct.len().max(1) as f64
}

/// Mean projection error (pixels) in one view: the mean 2D distance between the projections
/// of each point mapped by the true and by the found pose. Points that do not project in front
/// of the source under both poses are skipped; with none left the error is 0.
pub fn mean_projection_error(
    camera: &Camera,
    true_world_from_ct: &Isometry3<f64>,
    found_world_from_ct: &Isometry3<f64>,
    points_in_ct: &[Point3<f64>],
) -> f64 {
    let (mut sum, mut count) = (0.0, 0usize);
    for p in points_in_ct {
        let a = camera.project(&(true_world_from_ct * p));
        let b = camera.project(&(found_world_from_ct * p));
        if let (Some(a), Some(b)) = (a, b) {
            sum += (a - b).norm();
            count += 1;
        }
    }
    if count == 0 {
        0.0
    } else {
        sum / count as f64
    }
}

/// A random pose offset in parameter form: a translation with a uniformly random direction and
/// a length uniform in `[0, max_translation_mm]`, and a rotation about a uniformly random axis
/// by an angle uniform in `[0, max_rotation_deg]`, written as `Rx Ry Rz` angles.
pub fn random_offset(
    rng: &mut impl Rng,
    max_translation_mm: f64,
    max_rotation_deg: f64,
) -> PoseParams {
    let t = random_unit(rng).into_inner() * rng.gen_range(0.0..=max_translation_mm);
    let angle = rng.gen_range(0.0..=max_rotation_deg).to_radians();
    let r = Rotation3::from_axis_angle(&random_unit(rng), angle);
    let [rx, ry, rz] = angles_deg_from_rotation(r.matrix());
    [t.x, t.y, t.z, rx, ry, rz]
}

/// A direction drawn uniformly on the unit sphere (normalised Gaussian triple, by rejection of
/// the cube's corners).
pub(crate) fn random_unit(rng: &mut impl Rng) -> Unit<Vector3<f64>> {
    loop {
        let v = Vector3::new(
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
            rng.gen_range(-1.0..1.0),
        );
        let n2: f64 = v.norm_squared();
        if n2 > 1e-6 && n2 <= 1.0 {
            return Unit::new_normalize(v);
        }
    }
}

/// Add uniform noise in place: each pixel gets a value drawn from `[-a, a]` with
/// `a = fraction / 2 * (max - min)` of the image, so `fraction = 0.2` is noise spanning 20 %
/// of the image's range (the paper's "20 % uniform noise").
pub fn add_uniform_noise(image: &mut Image2<f32>, fraction: f64, rng: &mut impl Rng) {
    let (lo, hi) = image
        .data
        .iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        });
    let a = (fraction / 2.0 * (hi - lo) as f64) as f32;
    if !(a > 0.0 && a.is_finite()) {
        return;
    }
    for v in image.data.iter_mut() {
        *v += rng.gen_range(-a..=a);
    }
}

/// A detector's view of a line-integral image: photon counts `N ~ Poisson(i0 exp(-L))` per
/// pixel (Beer-Lambert with quantum noise), then a Gaussian blur of `blur_sigma_px` pixels (the
/// detector's point spread; 0: none). The result relates to the DRR's line integral through a
/// decreasing, non-linear map, as a real radiograph does.
pub fn detected_intensity(
    line_integral: &Image2<f32>,
    i0: f64,
    blur_sigma_px: f64,
    rng: &mut impl Rng,
) -> Image2<f32> {
    let counts = line_integral
        .data
        .iter()
        .map(|&l| {
            let mean = i0 * (-(l as f64)).exp();
            match rand_distr::Poisson::new(mean) {
                Ok(p) => rng.sample(p) as f32,
                Err(_) => 0.0,
            }
        })
        .collect();
    let image = Image2 {
        width: line_integral.width,
        height: line_integral.height,
        data: counts,
    };
    if blur_sigma_px > 0.0 {
        crate::pyramid::blur_image(&image, blur_sigma_px)
    } else {
        image
    }
}

/// The flat-field log transform of a radiograph: `L = ln(i0 / max(I, 0.5))`, the line integral
/// a detector reading `I` of unattenuated intensity `i0` implies (a count below half a photon
/// is taken as half, so zero counts stay finite). It turns an intensity image back into the
/// DRR's units, where the NCC family applies.
pub fn line_integral_from_intensity(intensity: &Image2<f32>, i0: f64) -> Image2<f32> {
    Image2 {
        width: intensity.width,
        height: intensity.height,
        data: intensity
            .data
            .iter()
            .map(|&i| (i0 / (i as f64).max(0.5)).ln() as f32)
            .collect(),
    }
}

/// Simulated X-ray targets: a DRR of the volume at the true pose in every camera, with
/// uniform noise of `noise_fraction` of each image's range (see [`add_uniform_noise`]).
pub fn simulate_views(
    renderer: &dyn Renderer,
    cameras: &[(String, Camera)],
    truth: &Pose,
    noise_fraction: f64,
    value: DrrValue,
    rng: &mut impl Rng,
) -> Vec<View> {
    cameras
        .iter()
        .map(|(name, camera)| {
            let mut image = render(renderer, camera, &truth.world_from_ct(), value);
            add_uniform_noise(&mut image, noise_fraction, rng);
            View::new(name.clone(), camera.clone(), image)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};
    use rand::SeedableRng;

    #[test]
    fn tre_is_zero_for_equal_poses_and_the_shift_for_a_translation() {
        let pts = target_points(&Point3::new(5.0, 6.0, 7.0), 200.0, 10.0);
        assert_eq!(pts.len(), 21 * 21 * 21);
        let a = Pose::new([1.0, 2.0, 3.0, 4.0, 5.0, 6.0], Point3::origin()).world_from_ct();
        assert!(mean_tre(&a, &a, &pts).abs() < 1e-12);
        let b = Pose::new([1.0, 5.0, 7.0, 4.0, 5.0, 6.0], Point3::origin()).world_from_ct();
        assert!((mean_tre(&a, &b, &pts) - 5.0).abs() < 1e-9);
    }

    #[test]
    fn projection_error_on_a_hand_computed_case() {
        // AP reference view, magnification 1.2 at the isocentre, 1.5 mm pixels: a 10 mm shift
        // along x of a point at the isocentre moves its projection 8 pixels.
        let cam = CArm::reference(64, 64, 1.5).camera().unwrap();
        let a = Isometry3::identity();
        let b = Isometry3::translation(10.0, 0.0, 0.0);
        let pe = mean_projection_error(&cam, &a, &b, &[Point3::origin()]);
        assert!((pe - 8.0).abs() < 1e-9);
        // A shift along the beam (y) of the isocentre point does not move it.
        let c = Isometry3::translation(0.0, 25.0, 0.0);
        assert!(mean_projection_error(&cam, &a, &c, &[Point3::origin()]).abs() < 1e-12);
    }

    #[test]
    fn random_offsets_respect_their_bounds_and_seed() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..200 {
            let p = random_offset(&mut rng, 20.0, 10.0);
            assert!(Vector3::new(p[0], p[1], p[2]).norm() <= 20.0 + 1e-9);
            let r = crate::geometry::rotation_from_angles_deg([p[3], p[4], p[5]]);
            let angle = Rotation3::from_matrix_unchecked(r).angle().to_degrees();
            assert!(angle <= 10.0 + 1e-9, "{angle}");
        }
        let mut a = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut b = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        assert_eq!(
            random_offset(&mut a, 5.0, 5.0),
            random_offset(&mut b, 5.0, 5.0)
        );
    }

    #[test]
    fn detected_intensity_follows_beer_lambert_on_average() {
        let li = Image2::new(2, 1, vec![0.0f32, 2.0]).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        let (mut a, mut b) = (0.0, 0.0);
        for _ in 0..2000 {
            let d = detected_intensity(&li, 1000.0, 0.0, &mut rng);
            a += d.data[0] as f64 / 2000.0;
            b += d.data[1] as f64 / 2000.0;
        }
        assert!((a - 1000.0).abs() < 3.0, "{a}");
        assert!((b - 1000.0 * (-2.0f64).exp()).abs() < 1.5, "{b}");
        let back =
            line_integral_from_intensity(&Image2::new(2, 1, vec![1000.0, 0.0]).unwrap(), 1000.0);
        assert!(back.data[0].abs() < 1e-6 && (back.data[1] - 2000f32.ln()).abs() < 1e-4);
    }

    #[test]
    fn noise_spans_the_requested_fraction() {
        let mut img = Image2::new(
            100,
            100,
            (0..10_000).map(|i| (i % 2) as f32 * 10.0).collect(),
        )
        .unwrap();
        let before = img.clone();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        add_uniform_noise(&mut img, 0.2, &mut rng);
        let max_dev = img
            .data
            .iter()
            .zip(&before.data)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0f32, f32::max);
        assert!(max_dev <= 1.0 + 1e-6 && max_dev > 0.9, "{max_dev}");
    }
}
