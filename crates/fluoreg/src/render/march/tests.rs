//! The trilinear marcher's tests: chords of known length, exact boxes, batches, empty-space
//! skipping, negative values and pose changes.

use super::*;
use crate::geometry::{CArm, Pose};
use crate::render::{render, render_batch, DrrValue};
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Vector3};

const MU: f32 = 0.02;

/// A ball of radius `r` mm, partial-volume edges, in a grid of 1 mm voxels.
fn ball(n: usize, r: f64) -> Volume<f32> {
    let g = Grid3::centred([n; 3], Vector3::repeat(1.0)).unwrap();
    let mut data = vec![0.0; g.len()];
    for k in 0..n {
        for j in 0..n {
            for i in 0..n {
                let p = g.point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
                let w = (0.5 - (p.coords.norm() - r)).clamp(0.0, 1.0);
                data[g.linear_index(i, j, k)] = MU * w as f32;
            }
        }
    }
    Volume::new(g, data).unwrap()
}

fn uniform_box(dims: [usize; 3], direction: Matrix3<f64>) -> Volume<f32> {
    let mut g = Grid3::centred(dims, Vector3::repeat(1.0)).unwrap();
    g.direction = direction;
    g.origin_mm = -(direction
        * Vector3::new(
            (dims[0] - 1) as f64 * 0.5,
            (dims[1] - 1) as f64 * 0.5,
            (dims[2] - 1) as f64 * 0.5,
        ));
    Volume::new(g.clone(), vec![MU; g.len()]).unwrap()
}

/// A ball chord of a test: the view, the pixel, the marcher's line integral, the exact one and
/// the ray's direction cosine on its main axis.
struct Chord {
    view: (f64, f64),
    pixel: (usize, usize),
    got: f64,
    expected: f64,
    cosine: f64,
}

/// The chords of a 25 mm ball (1 mm voxels) through six pixels of a straight (AP) and two
/// tilted views, the tilted ones crossing the voxel grid diagonally, traced by `marcher`.
/// Magnification 1020 / 850 = 1.2: pixel offset k (1 mm pixels) is k / 1.2 mm at the
/// isocentre; the ray passes the ball's centre at about that distance. Rays stay within 0.8 r
/// of the centre: grazing rays within a voxel or two of the surface see the voxelised surface
/// itself and differ by a few percent.
fn ball_chords(marcher: &RayMarcher, r: f64) -> Vec<Chord> {
    let mut chords = Vec::new();
    for view in [(0.0, 0.0), (35.0, 20.0), (-60.0, -45.0)] {
        let cam = CArm::reference(81, 81, 1.0)
            .with_angles(view.0, view.1)
            .camera()
            .unwrap();
        let drr = render(
            marcher,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        for pixel in [(40, 40), (55, 40), (40, 62), (52, 52), (25, 30), (60, 47)] {
            let (o, d) = cam.ray_through_pixel(pixel.0 as f64, pixel.1 as f64);
            let dist = (Point3::origin() - o).cross(&d).norm() / d.norm();
            assert!(dist < 0.8 * r, "test ray too close to the surface");
            chords.push(Chord {
                view,
                pixel,
                got: drr.get(pixel.0, pixel.1) as f64,
                expected: MU as f64 * 2.0 * (r * r - dist * dist).sqrt(),
                cosine: d.normalize().abs().max(),
            });
        }
    }
    chords
}

#[test]
fn ball_chords_central_and_oblique_within_one_percent() {
    let r = 25.0;
    let vol = ball(64, r);
    let marcher = RayMarcher::new(&vol, None).unwrap();
    for c in ball_chords(&marcher, r) {
        assert!(
            (c.got - c.expected).abs() <= 0.01 * c.expected,
            "view {:?} pixel {:?}: {} vs {}",
            c.view,
            c.pixel,
            c.got,
            c.expected
        );
    }
    let cam = CArm::reference(81, 81, 1.0).camera().unwrap();
    let drr = render(
        &marcher,
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    // A ray that misses the ball (but crosses the volume) gives 0; one outside the box too.
    assert!(drr.get(0, 0) < 1e-6);
    let wide = CArm::reference(400, 3, 1.0).camera().unwrap();
    let drr = render(
        &marcher,
        &wide,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    assert_eq!(drr.get(0, 1), 0.0);
}

/// Two-voxel slabs are a coarser model: the midpoint rule over slabs of two voxels. Inside
/// the ball mu is constant and every slab's midpoint sample is exact; only the slab where the
/// ray crosses the surface errs, by at most half of that slab's share of the path (its sample
/// either in or out of a step, or on a ramp the rule integrates exactly). So a chord's error is
/// at most `mu * l` for its two crossings, `l` the slab's length along the ray: 2 voxels over
/// the ray's direction cosine on its main axis. On the central AP ray that is 2 mm of a 50 mm
/// chord, 4 %, where one-voxel slabs stay within 1 % (the test above).
#[test]
fn two_voxel_slab_chords_err_by_at_most_one_slab_length_of_mu() {
    let r = 25.0;
    let vol = ball(64, r);
    let marcher = RayMarcher::new(&vol, Some(2.0)).unwrap();
    let mut worst_share = 0.0f64;
    for c in ball_chords(&marcher, r) {
        let bound = MU as f64 * 2.0 / c.cosine;
        let error = (c.got - c.expected).abs();
        assert!(
            error <= bound,
            "view {:?} pixel {:?}: error {error} over {bound}",
            c.view,
            c.pixel
        );
        worst_share = worst_share.max(error / bound);
    }
    // The bound is the model's, not a loose catch-all: some chord uses a good part of it.
    assert!(worst_share > 0.1, "{worst_share}");
}

#[test]
fn box_chords_are_exact_for_oblique_rays_poses_and_directions() {
    let vol = uniform_box([40, 30, 20], Matrix3::identity());
    let marcher = RayMarcher::new(&vol, Some(0.7)).unwrap();
    let cam = CArm::reference(41, 41, 0.5).camera().unwrap();
    let drr = render(
        &marcher,
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    for (u, v) in [(20, 20), (0, 0), (40, 13), (33, 40)] {
        // The ray crosses the two y faces (y = -15, 15) with x, z inside the box.
        let (_, d) = cam.ray_through_pixel(u as f64, v as f64);
        let expected = MU as f64 * 30.0 * d.norm() / d.y.abs();
        let got = drr.get(u, v) as f64;
        assert!(
            (got - expected).abs() < 1e-5 * expected,
            "{got} vs {expected}"
        );
    }
    // Rotated 30 degrees about z: the central ray crosses the 40 x 30 rectangle obliquely,
    // chord = min(40 / sin 30, 30 / cos 30) = 34.641 mm.
    let pose = Pose::new([0.0, 0.0, 0.0, 0.0, 0.0, 30.0], Point3::origin());
    let centre_px = |m: &RayMarcher, p: &Isometry3<f64>| {
        render(m, &cam, p, DrrValue::LineIntegral).get(20, 20) as f64
    };
    let got = centre_px(&marcher, &pose.world_from_ct());
    let expected = MU as f64 * 30.0 / 30f64.to_radians().cos();
    assert!(
        (got - expected).abs() < 1e-5 * expected,
        "{got} vs {expected}"
    );
    // The same box written with a rotated direction matrix renders like the rotated pose.
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), 30f64.to_radians());
    let tilted = RayMarcher::new(&uniform_box([40, 30, 20], rot.into_inner()), Some(0.7)).unwrap();
    let a = render(
        &tilted,
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    let b = render(
        &marcher,
        &cam,
        &pose.world_from_ct(),
        DrrValue::LineIntegral,
    );
    let max_diff = a
        .data
        .iter()
        .zip(&b.data)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f32::max);
    assert!(max_diff < 1e-4, "{max_diff}");
}

#[test]
fn batch_matches_single_renders_and_intensity_is_beer_lambert() {
    let vol = ball(32, 12.0);
    let marcher = RayMarcher::new(&vol, None).unwrap();
    let cam = CArm::reference(24, 20, 2.0).camera().unwrap();
    let poses: Vec<Isometry3<f64>> = (0..5)
        .map(|i| {
            Pose::new(
                [i as f64, 0.0, -(i as f64), 0.0, 3.0 * i as f64, 0.0],
                Point3::origin(),
            )
            .world_from_ct()
        })
        .collect();
    let batch = render_batch(&marcher, &cam, &poses, DrrValue::LineIntegral);
    for (p, img) in poses.iter().zip(&batch) {
        assert_eq!(img, &render(&marcher, &cam, p, DrrValue::LineIntegral));
    }
    let intensity = render(
        &marcher,
        &cam,
        &poses[0],
        DrrValue::Intensity { i0: 1000.0 },
    );
    for (i, l) in intensity.data.iter().zip(&batch[0].data) {
        assert!((i - 1000.0 * (-l).exp()).abs() < 1e-3);
    }
}

#[test]
fn empty_space_skipping_changes_no_pixel() {
    let v = crate::render::testing::thresholded_phantom(1);
    let fast = RayMarcher::new(&v, None).unwrap();
    assert!(fast.empty_fraction() > 0.2, "{}", fast.empty_fraction());
    let slow = fast.clone().without_empty_space_skipping();
    crate::render::testing::assert_same_drrs(&fast, &slow, &v, 1e-6);
}

/// A lateral view's packets (slabs across `i`) are traced by the SIMD loops in the copy of
/// the volume with `i` and `j` swapped: the DRRs (AP, lateral, oblique) match the scalar
/// loop's, which reads the volume as it is, and the copy is made only once a lateral view
/// is traced.
#[test]
#[cfg_attr(
    not(fluoreg_host_avx2),
    ignore = "the swapped copy is read by the SIMD inner loops, and this CPU has no AVX2"
)]
fn lateral_views_traced_in_the_swapped_copy_match_the_scalar_loop() {
    let v = crate::render::testing::thresholded_phantom(1);
    let fastest = RayMarcher::new(&v, None).unwrap();
    let scalar = fastest.clone().with_inner_loop("scalar").unwrap();
    let before = fastest.bytes_held();
    let ap = CArm::reference(32, 32, 8.0).camera().unwrap();
    let pose = Pose::new([0.0; 6], v.grid.centre_in_ct()).world_from_ct();
    render(&fastest, &ap, &pose, DrrValue::LineIntegral);
    assert_eq!(fastest.bytes_held(), before, "an AP view needs no copy");
    crate::render::testing::assert_same_drrs(&fastest, &scalar, &v, 1e-6);
    let copy = v.grid.dims.iter().map(|d| d + 2).product::<usize>() * 2;
    assert_ne!(
        fastest.inner_loop(),
        "scalar",
        "an AVX2 CPU runs a SIMD loop"
    );
    assert_eq!(fastest.bytes_held(), before + copy);
    assert_eq!(
        scalar.bytes_held(),
        before,
        "the scalar loop reads the volume as it is"
    );
}

/// The marcher of `v` with each inner loop this CPU runs, with one-voxel slabs and with
/// two-voxel ones (traced in the pair copies), named.
fn every_loop_and_slab(v: &Volume<f32>) -> Vec<(String, RayMarcher)> {
    let mut all = Vec::new();
    for slab in [1.0, 2.0] {
        let fastest = RayMarcher::new(v, Some(slab)).unwrap();
        for name in fastest.inner_loops() {
            let marcher = fastest.clone().with_inner_loop(name).unwrap();
            all.push((format!("{name}, {slab}-voxel slabs"), marcher));
        }
    }
    all
}

/// A DRR is traced by tiles, whose packets take turns in one loop; every pixel gets the value
/// its ray gets traced alone, to the bit, on a detector whose sides are not multiples of the
/// tile's (37 x 21: part tiles on the right and at the bottom), for an AP, a lateral and an
/// oblique pose, on every inner loop this CPU runs, with one- and two-voxel slabs (a packet
/// whose rays cut different axes is traced once per axis).
#[test]
fn tiles_of_packets_give_each_ray_its_own_value() {
    let v = crate::render::testing::thresholded_phantom(3);
    let centre = v.grid.centre_in_ct();
    let cam = CArm::reference(37, 21, 6.0).camera().unwrap();
    for (name, marcher) in every_loop_and_slab(&v) {
        for angles in [[0.0, 0.0, 0.0], [0.0, 0.0, 90.0], [20.0, -35.0, 50.0]] {
            let [rx, ry, rz] = angles;
            let pose = Pose::new([2.0, -3.0, 1.0, rx, ry, rz], centre).world_from_ct();
            let drr = render(&marcher, &cam, &pose, DrrValue::LineIntegral);
            let rays = ViewRays::new(&cam, &pose, &v.grid);
            for r in 0..cam.height() {
                for c in 0..cam.width() {
                    let (d, len) = rays.direction(c as f64, r as f64);
                    let alone = marcher.trace(&rays.source, &d, len);
                    assert_eq!(
                        drr.data[r * cam.width() + c].to_bits(),
                        alone.to_bits(),
                        "{name}, angles {angles:?}, pixel ({c}, {r})"
                    );
                }
            }
        }
    }
}

/// The samples are fixed to the volume, so a pose moved in tiny equal steps moves every
/// pixel by nearly equal increments: no pixel jumps where its ray gains or loses a sample
/// (equal steps along each ray, the marcher before slabs, shifted every sample of a ray
/// whose sample count changed).
#[test]
fn a_tiny_pose_change_moves_pixels_without_jumps() {
    let vol = ball(48, 18.0);
    let marcher = RayMarcher::new(&vol, None).unwrap();
    let cam = CArm::reference(64, 64, 1.0)
        .with_angles(20.0, 10.0)
        .camera()
        .unwrap();
    let drr = |k: usize| {
        let pose = Pose::new(
            [0.3, -0.2, k as f64 * 1e-3, 1.0, 2.0, 0.5],
            Point3::origin(),
        );
        render(
            &marcher,
            &cam,
            &pose.world_from_ct(),
            DrrValue::LineIntegral,
        )
        .data
    };
    let frames: Vec<Vec<f32>> = (0..=20).map(drr).collect();
    let (mut steady, mut jump) = (0.0f64, 0.0f64);
    for p in 0..frames[0].len() {
        let steps: Vec<f64> = frames
            .windows(2)
            .map(|w| w[1][p] as f64 - w[0][p] as f64)
            .collect();
        let mean = steps.iter().sum::<f64>() / steps.len() as f64;
        steady = steady.max(mean.abs());
        jump = steps.iter().fold(jump, |m, s| m.max((s - mean).abs()));
    }
    // Increments differ where samples cross voxel boundaries (trilinear interpolation's
    // kinks): 0.1 of the largest increment here; the marcher before slabs jumped by 1.35.
    assert!(steady > 0.0);
    assert!(jump <= 0.25 * steady, "jump {jump} against steady {steady}");
}

/// The 16-bit volume with a zero offset: negative values (a library user's volume need
/// not be mu >= 0) and a mix of signs render as their f32 values would, to the
/// quantisation step.
#[test]
fn negative_and_mixed_values_render_through_the_zero_offset() {
    let negative = {
        let mut v = uniform_box([40, 30, 20], Matrix3::identity());
        v.data.iter_mut().for_each(|x| *x = -*x);
        v
    };
    let cam = CArm::reference(41, 41, 0.5).camera().unwrap();
    let drr = render(
        &RayMarcher::new(&negative, Some(0.7)).unwrap(),
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    let (_, d) = cam.ray_through_pixel(20.0, 20.0);
    let expected = -(MU as f64) * 30.0 * d.norm() / d.y.abs();
    let got = drr.get(20, 20) as f64;
    assert!(
        (got - expected).abs() < 1e-5 * expected.abs(),
        "{got} vs {expected}"
    );
    // Half the box negative, half positive: the two halves' chords cancel on rays through
    // the middle of both, and each half alone gives its own sign.
    let mut mixed = uniform_box([40, 30, 20], Matrix3::identity());
    for k in 0..20 {
        for j in 0..30 {
            for i in 0..20 {
                let n = mixed.grid.linear_index(i, j, k);
                mixed.data[n] = -MU;
            }
        }
    }
    let marcher = RayMarcher::new(&mixed, Some(0.7)).unwrap();
    let siddon = crate::render::Siddon::new(&mixed).unwrap();
    let a = render(
        &marcher,
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    let b = render(
        &siddon,
        &cam,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    for (u, v) in [(5, 20), (35, 20), (10, 3), (30, 38)] {
        let (x, y) = (a.get(u, v), b.get(u, v));
        assert!(
            x.signum() == y.signum() && (x - y).abs() < 1e-4,
            "({u}, {v}): {x} vs {y}"
        );
    }
}

#[test]
fn bad_volumes_and_steps_are_refused() {
    let mut vol = ball(8, 2.0);
    assert!(RayMarcher::new(&vol, Some(0.0)).is_err());
    vol.data[3] = f32::NAN;
    assert!(RayMarcher::new(&vol, None).is_err());
}

/// The pair copy against its definition, voxel by voxel: plane `c` across the axis is the
/// mean of padded planes `2 c + 1` and `2 c + 2` (the last padded plane where `2 c + 2` is
/// past it), rounded half to even, the copy's last plane repeating the one before, the
/// copy of axis 0 with its first two axes swapped; odd and even sizes, random values.
#[test]
fn the_pair_copy_averages_each_slabs_two_planes() {
    let mut state = 7u64;
    for dims in [[5, 4, 3], [4, 7, 6], [3, 3, 3], [6, 5, 8]] {
        let data: Vec<u16> = (0..dims.iter().product::<usize>())
            .map(|_| {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                (state >> 48) as u16
            })
            .collect();
        let at = |x: [usize; 3]| data[x[0] + dims[0] * (x[1] + dims[1] * x[2])];
        for axis in 0..3 {
            let copy = pair_copy(&data, dims, axis);
            let planes = pair_planes(dims[axis]);
            let mut copy_dims = dims;
            copy_dims[axis] = planes;
            if axis == 0 {
                copy_dims.swap(0, 1);
            }
            assert_eq!(
                copy.len(),
                copy_dims.iter().product::<usize>(),
                "{dims:?} {axis}"
            );
            for (e, &got) in copy.iter().enumerate() {
                let mut x = [
                    e % copy_dims[0],
                    e / copy_dims[0] % copy_dims[1],
                    e / (copy_dims[0] * copy_dims[1]),
                ];
                if axis == 0 {
                    x.swap(0, 1);
                }
                let c = x[axis].min(planes - 2);
                let (mut a, mut b) = (x, x);
                a[axis] = 2 * c + 1;
                b[axis] = (2 * c + 2).min(dims[axis] - 1);
                let mean = (at(a) as f64 + at(b) as f64) / 2.0;
                assert_eq!(
                    got as f64,
                    mean.round_ties_even(),
                    "{dims:?} axis {axis} element {x:?}"
                );
            }
        }
    }
}

/// With two-voxel slabs every ray is traced in the pair copy of its slab axis: its DRRs
/// (AP, lateral, oblique) match those of the same slabs traced in the volume as it is
/// (trilinear samples midway between each slab's planes, the planes' exact mean) to the
/// copy's rounding, half a 16-bit step per sample, and the copies are made on first use.
#[test]
fn two_voxel_slabs_traced_in_the_pair_copies_match_the_midway_samples() {
    let v = crate::render::testing::thresholded_phantom(2);
    let fastest = RayMarcher::new(&v, Some(2.0)).unwrap();
    for name in fastest.inner_loops() {
        let paired = fastest.clone().with_inner_loop(name).unwrap();
        let before = paired.bytes_held();
        let as_is = paired.clone();
        for copy in &as_is.paired {
            copy.set(Vec::new()).expect("no copy made yet");
        }
        let made = |m: &RayMarcher| m.paired.each_ref().map(|c| c.get().is_some());
        let (ap, pose) = crate::render::testing::comparison_views(&v, 8, 8, 6.0)[0].clone();
        render(&paired, &ap, &pose, DrrValue::LineIntegral);
        assert_eq!(
            made(&paired),
            [false, true, false],
            "an AP view's copy only"
        );
        midway_samples_match(&v, &paired, &as_is, name);
        assert_eq!(
            made(&paired),
            [true, true, true],
            "every axis's copy, once used"
        );
        assert!(paired.bytes_held() > before);
    }
}

/// The DRRs of [`two_voxel_slabs_traced_in_the_pair_copies_match_the_midway_samples`].
fn midway_samples_match(v: &Volume<f32>, paired: &RayMarcher, as_is: &RayMarcher, name: &str) {
    for (view, (cam, pose)) in crate::render::testing::comparison_views(v, 40, 32, 6.0)
        .into_iter()
        .enumerate()
    {
        let a = render(paired, &cam, &pose, DrrValue::LineIntegral);
        let b = render(as_is, &cam, &pose, DrrValue::LineIntegral);
        let rays = ViewRays::new(&cam, &pose, &v.grid);
        for (p, (x, y)) in a.data.iter().zip(&b.data).enumerate() {
            let (d, len) = rays.direction((p % cam.width()) as f64, (p / cam.width()) as f64);
            let lane = paired.lane(&rays.source, &d, len);
            // Half a step per sample, and f32 rounding of the sums.
            let bound = 0.5 * paired.scale * lane.weight * f64::from(lane.end - lane.begin)
                + 1e-5 * f64::from(y.abs());
            assert!(
                (f64::from(*x) - f64::from(*y)).abs() <= bound,
                "{name}, view {view}, pixel {p}: {x} against {y} (bound {bound})"
            );
        }
        assert!(a.data.iter().any(|&x| x > 1.0), "the views see the phantom");
    }
}
