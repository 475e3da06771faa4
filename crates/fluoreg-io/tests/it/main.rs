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
