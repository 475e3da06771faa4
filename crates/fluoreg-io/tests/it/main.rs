//! Tests on the real images of `FLUOREG_DATA` (`../shared/data`); skipped, saying so, without.

use std::path::PathBuf;

use nalgebra::{Matrix3, Vector3};

/// The data folder, or `None` (with a note on stderr) when `FLUOREG_DATA` is unset.
fn data(test: &str) -> Option<PathBuf> {
    match std::env::var_os("FLUOREG_DATA") {
        Some(dir) => Some(PathBuf::from(dir)),
        None => {
            eprintln!("{test}: skipped (set FLUOREG_DATA to the shared data folder)");
            None
        }
    }
}

#[test]
fn chest_ct_loads_in_lps_with_its_hu_range_and_corner_position() {
    let Some(dir) = data("chest_ct_loads_in_lps_with_its_hu_range_and_corner_position") else {
        return;
    };
    let v = fluoreg_io::read_nifti(&dir.join("chest_ct.nii.gz")).unwrap();
    assert_eq!(v.grid.dims, [512, 512, 133]);
    let (lo, hi) = v
        .data
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert_eq!((lo, hi), (-2048.0, 3071.0));
    assert!((v.grid.spacing_mm - Vector3::new(0.703125, 0.703125, 2.5)).norm() < 1e-6);
    // The sform is RAS with a negative x axis: in LPS the i axis runs +x, j runs -y.
    let expected = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    assert!((v.grid.direction - expected).abs().max() < 1e-9);
    // The far corner voxel, from the file's srow (read independently): RAS (-193.297, 171.700,
    // -10.0), so LPS (193.297, -171.700, -10.0).
    let corner = v.grid.point_from_index(&Vector3::new(511.0, 511.0, 132.0));
    assert!(
        (corner.coords - Vector3::new(193.296875, -171.7, -10.0)).norm() < 1e-3,
        "{corner}"
    );
}

/// Relative RMS difference `sqrt(sum (a - b)^2 / sum b^2)` over the pixels where the reference
/// is above `floor` (the pixels the volume covers).
fn relative_rms(a: &[f32], reference: &[f32], floor: f32) -> (f64, usize) {
    let (mut num, mut den, mut n) = (0.0f64, 0.0f64, 0usize);
    for (&x, &r) in a.iter().zip(reference) {
        if r > floor {
            num += ((x - r) as f64).powi(2);
            den += (r as f64).powi(2);
            n += 1;
        }
    }
    ((num / den).sqrt(), n)
}

#[test]
fn trilinear_drr_of_the_chest_ct_matches_plastimatchs_exact_reference() {
    let Some(dir) = data("trilinear_drr_of_the_chest_ct_matches_plastimatchs_exact_reference")
    else {
        return;
    };
    use fluoreg::{render, CArm, DrrValue, HuToMu, Pose, RayMarcher};
    let hu = fluoreg_io::read_nifti(&dir.join("chest_ct.nii.gz")).unwrap();
    let mu = HuToMu::plastimatch().apply(&hu);
    drop(hu);
    // PEERS.md's reference geometry: the grid centre on the isocentre, source 850 mm anterior,
    // detector 1020 mm from it, 256 x 256 pixels of 1.5 mm, row 0 superior, column 0 right.
    let centre = mu.grid.centre_in_ct();
    let placement = Pose::new([-centre.x, -centre.y, -centre.z, 0.0, 0.0, 0.0], centre);
    let camera = CArm::new(850.0, 1020.0, 256, 256, 1.5).camera().unwrap();
    let marcher = RayMarcher::new(&mu, None).unwrap();
    let drr = render(
        &marcher,
        &camera,
        &placement.world_from_ct(),
        DrrValue::LineIntegral,
    );
    let reference =
        fluoreg_io::read_mha_image(&dir.join("reference/chest_ap_256_plastimatch_exact.mha"))
            .unwrap();
    assert_eq!((reference.width, reference.height), (256, 256));
    let (rel, covered) = relative_rms(&drr.data, &reference.data, 1e-3);
    eprintln!(
        "trilinear vs plastimatch exact, 256 x 256: relative RMS {rel:.5} over {covered} pixels"
    );
    // Measured 2026-12-12: see BENCHMARKS.md. Trilinear interpolation is not Siddon's exact
    // path: PEERS.md expects about 0.5 % mean absolute difference.
    assert!(rel < 0.01, "relative RMS {rel}");
    assert!(
        covered > 256 * 200,
        "the volume covers most of the detector: {covered}"
    );
}
