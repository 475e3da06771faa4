//! Tests on the real images of `FLUOREG_DATA` (`../shared/data`). Each is
//! `#[ignore = "needs FLUOREG_DATA"]`, so it shows as ignored without the data; `.ci/run` runs
//! them with `--ignored real_data` when the data is there.

use std::path::PathBuf;

use nalgebra::{Matrix3, Vector3};

/// The data folder; a test run explicitly without `FLUOREG_DATA` fails here.
fn data() -> PathBuf {
    PathBuf::from(
        std::env::var_os("FLUOREG_DATA").expect(
            "this test needs FLUOREG_DATA (the shared data folder); it is ignored by default",
        ),
    )
}

mod real_data {
    use super::*;

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn chest_ct_loads_in_lps_with_its_hu_range_and_corner_position() {
        let dir = data();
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
    #[ignore = "needs FLUOREG_DATA"]
    fn drrs_of_the_chest_ct_match_plastimatchs_exact_reference() {
        let dir = data();
        use fluoreg::{render, CArm, DrrValue, HuToMu, Pose, RayMarcher, Renderer, Siddon};
        let hu = fluoreg_io::read_nifti(&dir.join("chest_ct.nii.gz")).unwrap();
        let mu = HuToMu::plastimatch().apply(&hu);
        drop(hu);
        // The reference geometry (docs/reference-geometry.md): the grid centre on the isocentre, source 850 mm anterior,
        // detector 1020 mm from it, row 0 superior, column 0 patient right.
        let centre = mu.grid.centre_in_ct();
        let placement = Pose::new([-centre.x, -centre.y, -centre.z, 0.0, 0.0, 0.0], centre);
        let renderers: [(&str, Box<dyn Renderer>); 2] = [
            ("trilinear", Box::new(RayMarcher::new(&mu, None).unwrap())),
            ("siddon", Box::new(Siddon::new(&mu).unwrap())),
        ];
        let mut drrs = Vec::new();
        for (size, pixel_mm) in [(256usize, 1.5), (512, 0.75)] {
            let camera = CArm::reference(size, size, pixel_mm).camera().unwrap();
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
                // not the exact path; docs/reference-geometry.md expects about 0.5 %); Siddon is the reference's own
                // algorithm; the bound asked for is 1 %.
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

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn the_dicom_ct_series_is_spaced_by_its_positions_not_its_slice_thickness() {
        let dir = data();
        let (v, info) = fluoreg_io::read_dicom_series(&dir.join("abdomen_ct_dicom"), None).unwrap();
        assert_eq!(v.grid.dims, [512, 512, 20]);
        assert_eq!(
            info.transfer_syntax, "1.2.840.10008.1.2.4.90",
            "JPEG 2000 lossless"
        );
        assert_eq!(info.slice_thickness_mm, Some(3.0));
        assert!(
            (v.grid.spacing_mm[2] - 2.0).abs() < 1e-6,
            "{}",
            v.grid.spacing_mm
        );
        assert!(
            (v.grid.spacing_mm[0] - 0.9765625).abs() < 1e-4,
            "{}",
            v.grid.spacing_mm
        );
        // Slices run from z = -804.5 to -766.5 mm (sorted along the normal, +z for axial LPS).
        let first = v.grid.point_from_index(&Vector3::new(0.0, 0.0, 0.0));
        let last = v.grid.point_from_index(&Vector3::new(0.0, 0.0, 19.0));
        assert!(
            (first.z + 804.5).abs() < 1e-6 && (last.z + 766.5).abs() < 1e-6,
            "{first} {last}"
        );
        // Air in a corner, soft tissue at the centre of the middle slice.
        let corner = v.data[v.grid.linear_index(5, 5, 10)];
        assert!((-1100.0..-900.0).contains(&corner), "{corner}");
        let mut centre: Vec<f32> = (0..21)
            .flat_map(|dj| (0..21).map(move |di| (246 + di, 246 + dj)))
            .map(|(i, j)| v.data[v.grid.linear_index(i, j, 10)])
            .collect();
        centre.sort_by(f32::total_cmp);
        let median = centre[centre.len() / 2];
        assert!(
            (-100.0..150.0).contains(&median),
            "soft tissue near 40 HU, got {median}"
        );
    }

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn the_chest_radiographs_header_geometry_is_read_as_written() {
        use fluoreg::Shutter;
        use fluoreg_io::xray_header::{read_xray_header, Found, GeometryOverrides};
        for name in ["chest_xray_cr.dcm", "chest_xray_cr_j2k.dcm"] {
            let h = read_xray_header(&data().join(name)).unwrap();
            assert_eq!(h.source_to_detector_mm, Found::Value(1996.0));
            assert_eq!(h.source_to_patient_mm, Found::Missing);
            assert!(matches!(h.pixel_spacing_mm, Found::Implausible(_)));
            assert_eq!(h.view_position.as_deref(), Some("PA"));
            assert_eq!(
                h.collimator,
                vec![Shutter::Rectangle {
                    left: -184.0,
                    right: 184.0,
                    upper: 907.0,
                    lower: 1299.0
                }]
            );
            // PA from ViewPosition, L\F seen from the detector: a mirrored camera with the
            // source posterior; the patient's left lands right of the centre.
            let overrides = GeometryOverrides {
                source_to_patient_mm: Some(1800.0),
                pixel_spacing_mm: Some([0.2, 0.2]),
                ..Default::default()
            };
            let (p, _) = h.positioner(0, &overrides).unwrap();
            let cam = p.camera().unwrap();
            assert!(cam.is_mirrored() && cam.source_in_world().y > 1799.0);
            let left = cam.project(&nalgebra::Point3::new(50.0, 0.0, 0.0)).unwrap();
            assert!(left.x > 920.0 + 10.0, "{left}");
            let image = fluoreg_io::read_dicom_image(&data().join(name), 0)
                .unwrap()
                .image;
            let m = h.mask(&image, true).unwrap();
            // Columns 1..=184, rows 907..=1299 (1-based) stay visible: 184 x 393 pixels.
            assert_eq!(m.outside_shutters, 1841 * 1955 - 184 * 393);
            assert_eq!(m.warnings.len(), 2, "{:?}", m.warnings);
        }
    }

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn the_chest_radiograph_reads_the_same_from_both_transfer_syntaxes() {
        let dir = data();
        let plain = fluoreg_io::read_dicom_image(&dir.join("chest_xray_cr.dcm"), 0).unwrap();
        let j2k = fluoreg_io::read_dicom_image(&dir.join("chest_xray_cr_j2k.dcm"), 0).unwrap();
        assert_eq!((plain.image.width, plain.image.height), (1841, 1955));
        assert_eq!(plain.photometric, "MONOCHROME1");
        assert_eq!(
            plain.image.data, j2k.image.data,
            "lossless: identical pixels"
        );
        // MONOCHROME1 inverted: larger = more attenuation, so the lungs (centre left and right of
        // the spine) are darker than the spine between them.
        let mean = |x0: usize, y0: usize| -> f32 {
            let mut s = 0.0;
            for y in y0..y0 + 100 {
                for x in x0..x0 + 100 {
                    s += plain.image.data[y * 1841 + x];
                }
            }
            s / 10_000.0
        };
        let (lung_right, spine, lung_left) = (mean(450, 800), mean(870, 800), mean(1300, 800));
        assert!(
            spine > lung_right && spine > lung_left,
            "spine {spine}, lungs {lung_right} {lung_left}"
        );
        assert!(
            fluoreg_io::read_dicom_image(&dir.join("chest_xray_cr.dcm"), 1)
                .unwrap_err()
                .to_string()
                .contains("NumberOfFrames")
        );
    }

    /// The abdomen series copied into a fresh folder, minus the files `skip` names by index.
    fn copy_series(from: &std::path::Path, skip: &[usize]) -> (tempfile::TempDir, Vec<PathBuf>) {
        let dir = tempfile::tempdir().unwrap();
        let mut files: Vec<PathBuf> = std::fs::read_dir(from)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        let mut copied = Vec::new();
        for (k, f) in files.iter().enumerate() {
            if !skip.contains(&k) {
                let to = dir.path().join(f.file_name().unwrap());
                std::fs::copy(f, &to).unwrap();
                copied.push(to);
            }
        }
        (dir, copied)
    }

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn dicom_folders_with_two_series_or_a_missing_slice_are_refused_clearly() {
        use dicom_core::{DataElement, PrimitiveValue, VR};
        let data = data();
        let series = data.join("abdomen_ct_dicom");
        // A stray non-DICOM file is skipped and listed.
        let (dir, _) = copy_series(&series, &[]);
        std::fs::write(dir.path().join("README.txt"), "notes").unwrap();
        let (v, info) = fluoreg_io::read_dicom_series(dir.path(), None).unwrap();
        assert_eq!(v.grid.dims[2], 20);
        assert_eq!(info.skipped.len(), 1);
        // A missing slice in the middle: uneven spacing.
        let (dir, _) = copy_series(&series, &[9]);
        let e = fluoreg_io::read_dicom_series(dir.path(), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("missing slice") && e.contains("4.000 mm apart"),
            "{e}"
        );
        // Two series: refused without a choice, each readable with one.
        let (dir, files) = copy_series(&series, &[]);
        for f in &files[..5] {
            let mut obj = dicom_object::open_file(f).unwrap();
            obj.put(DataElement::new(
                dicom_dictionary_std::tags::SERIES_INSTANCE_UID,
                VR::UI,
                PrimitiveValue::from("1.2.826.0.1.3680043.2.1125.99"),
            ));
            obj.write_to_file(f).unwrap();
        }
        let e = fluoreg_io::read_dicom_series(dir.path(), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("2 series") && e.contains("(5 slices)") && e.contains("(15 slices)"),
            "{e}"
        );
        let (v, _) =
            fluoreg_io::read_dicom_series(dir.path(), Some("1.2.826.0.1.3680043.2.1125.99"))
                .unwrap();
        assert_eq!(v.grid.dims[2], 5);
        let e = fluoreg_io::read_dicom_series(dir.path(), Some("9.9"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("no series 9.9"), "{e}");
    }

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn a_damaged_slice_is_an_error_naming_it_never_dropped() {
        let series = data().join("abdomen_ct_dicom");
        // Truncated first and middle slices, cut inside the header or inside the pixels.
        for (k, keep) in [(0usize, 1000usize), (0, usize::MAX), (10, usize::MAX)] {
            let (dir, files) = copy_series(&series, &[]);
            let bytes = std::fs::read(&files[k]).unwrap();
            let keep = keep.min(bytes.len() / 2);
            std::fs::write(&files[k], &bytes[..keep]).unwrap();
            let e = fluoreg_io::read_dicom_series(dir.path(), None)
                .unwrap_err()
                .to_string();
            let name = files[k].file_name().unwrap().to_string_lossy().into_owned();
            assert!(e.contains(&name), "slice {k} cut at {keep}: {e}");
        }
        // Columns = 0 in every slice (once a panic inside the JPEG 2000 adapter).
        let (dir, files) = copy_series(&series, &[]);
        for f in &files {
            let mut obj = dicom_object::open_file(f).unwrap();
            obj.put(dicom_core::DataElement::new(
                dicom_dictionary_std::tags::COLUMNS,
                dicom_core::VR::US,
                dicom_core::PrimitiveValue::from(0u16),
            ));
            obj.write_to_file(f).unwrap();
        }
        let e = fluoreg_io::read_dicom_series(dir.path(), None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("Columns"), "{e}");
        // The last slice without its pixels.
        let (dir, files) = copy_series(&series, &[]);
        let last = files.last().unwrap();
        let mut obj = dicom_object::open_file(last).unwrap();
        obj.remove_element(dicom_dictionary_std::tags::PIXEL_DATA);
        obj.write_to_file(last).unwrap();
        let e = fluoreg_io::read_dicom_series(dir.path(), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&*last.file_name().unwrap().to_string_lossy()) && e.contains("PixelData"),
            "{e}"
        );
    }

    #[test]
    #[ignore = "needs FLUOREG_DATA"]
    fn a_radiograph_with_impossible_bits_stored_is_refused() {
        use dicom_core::{DataElement, PrimitiveValue, VR};
        let dir = tempfile::tempdir().unwrap();
        for bits in [0u16, 40] {
            let path = dir.path().join(format!("bits{bits}.dcm"));
            let mut obj = dicom_object::open_file(data().join("chest_xray_cr.dcm")).unwrap();
            obj.put(DataElement::new(
                dicom_dictionary_std::tags::BITS_STORED,
                VR::US,
                PrimitiveValue::from(bits),
            ));
            obj.write_to_file(&path).unwrap();
            let e = fluoreg_io::read_dicom_image(&path, 0)
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("BitsStored") && e.contains(&format!("bits{bits}")),
                "{e}"
            );
        }
        // Native pixel data far shorter than Rows x Columns say: refused before the decoder
        // allocates the whole image.
        let path = dir.path().join("short.dcm");
        let mut obj = dicom_object::open_file(data().join("chest_xray_cr.dcm")).unwrap();
        obj.put(DataElement::new(
            dicom_dictionary_std::tags::PIXEL_DATA,
            VR::OW,
            PrimitiveValue::U16(vec![7u16; 50].into()),
        ));
        obj.write_to_file(&path).unwrap();
        let e = fluoreg_io::read_dicom_image(&path, 0)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("short.dcm") && e.contains("PixelData: 100 bytes"),
            "{e}"
        );
    }
}
