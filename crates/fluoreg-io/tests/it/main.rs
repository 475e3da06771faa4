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
fn drrs_of_the_chest_ct_match_plastimatchs_exact_reference() {
    let Some(dir) = data("drrs_of_the_chest_ct_match_plastimatchs_exact_reference") else {
        return;
    };
    use fluoreg::{render, CArm, DrrValue, HuToMu, Pose, RayMarcher, Renderer, Siddon};
    let hu = fluoreg_io::read_nifti(&dir.join("chest_ct.nii.gz")).unwrap();
    let mu = HuToMu::plastimatch().apply(&hu);
    drop(hu);
    // PEERS.md's reference geometry: the grid centre on the isocentre, source 850 mm anterior,
    // detector 1020 mm from it, row 0 superior, column 0 patient right.
    let centre = mu.grid.centre_in_ct();
    let placement = Pose::new([-centre.x, -centre.y, -centre.z, 0.0, 0.0, 0.0], centre);
    let renderers: [(&str, Box<dyn Renderer>); 2] = [
        ("trilinear", Box::new(RayMarcher::new(&mu, None).unwrap())),
        ("siddon", Box::new(Siddon::new(&mu).unwrap())),
    ];
    let mut drrs = Vec::new();
    for (size, pixel_mm) in [(256usize, 1.5), (512, 0.75)] {
        let camera = CArm::new(850.0, 1020.0, size, size, pixel_mm)
            .camera()
            .unwrap();
        let name = format!("reference/chest_ap_{size}_plastimatch_exact.mha");
        let reference = fluoreg_io::read_mha_image(&dir.join(name)).unwrap();
        assert_eq!((reference.width, reference.height), (size, size));
        for (label, renderer) in &renderers {
            let drr = render(
                renderer.as_ref(),
                &camera,
                &placement.world_from_ct(),
                DrrValue::LineIntegral,
            );
            let (rel, covered) = relative_rms(&drr.data, &reference.data, 1e-3);
            eprintln!("{label} vs plastimatch exact, {size} x {size}: relative RMS {rel:.2e} over {covered} pixels");
            assert!(
                covered > size * size * 3 / 4,
                "the volume covers most of the detector"
            );
            // Measured 2026-12-12 (BENCHMARKS.md): trilinear 0.635 % at 256 (interpolation is
            // not the exact path; PEERS.md expects about 0.5 %); Siddon is the reference's own
            // algorithm. Issue 4 asks for 1 %.
            assert!(rel < 0.01, "{label} {size}: relative RMS {rel}");
            if size == 256 {
                drrs.push(drr);
            }
        }
    }
    // The two renderers agree with each other on real data too.
    let (rel, _) = relative_rms(&drrs[0].data, &drrs[1].data, 1e-3);
    eprintln!("trilinear vs siddon, 256 x 256: relative RMS {rel:.2e}");
    assert!(rel < 0.01);
}
