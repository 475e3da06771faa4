//! Tests of case files: parsing, checks, loading, sequences.

use super::*;

const EXAMPLE: &str = include_str!("../../../../examples/case.toml");

#[test]
fn old_method_keys_are_read_with_a_warning_each() {
    let old = EXAMPLE
        .replace("mrf_labels = 7", "labels = 7")
        .replace("slab_voxels = 1.0", "step_fraction = 1.0");
    assert_ne!(old, EXAMPLE, "the example names both keys");
    let file = parse_case(Path::new("case.toml"), &old).unwrap();
    assert_eq!(file.method, RegistrationOptions::default());
    let warnings = method_key_warnings(&old);
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings[0].contains("`mrf_labels`") && warnings[1].contains("`slab_voxels`"));
    assert!(method_key_warnings(EXAMPLE).is_empty());
}

#[test]
fn the_example_case_parses_and_a_typo_is_named() {
    let file = parse_case(Path::new("case.toml"), EXAMPLE).unwrap();
    assert_eq!(file.views.len(), 2);
    // The example shows every method default.
    assert_eq!(file.method, RegistrationOptions::default());
    let typo = EXAMPLE.replace("sid_mm", "sid_nm");
    let e = parse_case(Path::new("case.toml"), &typo)
        .unwrap_err()
        .to_string();
    assert!(e.contains("sid_nm") && e.starts_with("case.toml"), "{e}");
    let bad = EXAMPLE.replace("optimizer = \"mrf\"", "optimizer = \"lbfgs\"");
    assert_ne!(bad, EXAMPLE, "the example names its optimiser");
    let e = parse_case(Path::new("case.toml"), &bad)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("invalid optimizer") && e.contains("simplex"),
        "{e}"
    );
}

#[test]
fn a_global_start_takes_a_region_and_no_pose() {
    let pose = "translation_mm = [0.0, 0.0, 0.0]\nrotation_deg = [0.0, 0.0, 0.0]\n";
    assert!(EXAMPLE.contains(pose));
    let global = EXAMPLE.replace(
        pose,
        "search = \"global\"\n[start.region]\norientation = \"feet-first\"\nroll_deg = [-90.0, 90.0]\n",
    );
    let file = parse_case(Path::new("case.toml"), &global).unwrap();
    match check_start(&file.start) {
        Ok(CheckedStart::Search(Start::Global(region))) => {
            assert_eq!(region.orientation, fluoreg::Orientation::FeetFirst);
            assert_eq!(region.roll_deg, [-90.0, 90.0]);
            assert_eq!(region.tilt_deg, 45.0, "a default kept");
        }
        _ => panic!("a global start"),
    }
    for (text, expected) in [
        (
            EXAMPLE.replace(pose, &format!("{pose}search = \"global\"\n")),
            "takes no pose",
        ),
        (
            EXAMPLE.replace(pose, "[start.region]\ntilt_deg = 30.0\n"),
            "needs search",
        ),
        (
            EXAMPLE.replace(
                pose,
                "search = \"global\"\n[start.region]\ntilt_deg = 120.0\n",
            ),
            "tilt_deg",
        ),
    ] {
        let file = parse_case(Path::new("case.toml"), &text).unwrap();
        let e = check_start(&file.start).err().expect("refused");
        assert!(e.contains(expected), "{expected}: {e}");
    }
    let typo = EXAMPLE.replace(pose, "search = \"globl\"\n");
    assert!(parse_case(Path::new("case.toml"), &typo).is_err());
}

#[test]
fn values_are_checked_before_any_file_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("case.toml");
    // The volume and images do not exist; each bad value is named first.
    for (from, to, expected) in [
        (
            "mrf_labels = 7",
            "mrf_labels = 4",
            "[method]: invalid mrf_labels",
        ),
        (
            "sdd_mm = 1020.0, primary_deg = 0.0",
            "sdd_mm = nan, primary_deg = 0.0",
            "[[view]] 1: carm",
        ),
        (
            "rotation_deg = [0.0, 0.0, 0.0]",
            "rotation_deg = [0.0, inf, 0.0]",
            "[start]",
        ),
        (
            "rotation_deg = [0.0, 0.0, 0.0]",
            "rotation_deg = [0.0, 0.0, 1e308]",
            "one turn",
        ),
    ] {
        let text = EXAMPLE.replacen(from, to, 1);
        assert_ne!(text, EXAMPLE, "{from}");
        std::fs::write(&path, text).unwrap();
        let e = load_case(&path).err().expect("refused").to_string();
        assert!(e.contains(expected), "{expected}: {e}");
    }
    std::fs::write(&path, EXAMPLE).unwrap();
    let e = load_case(&path).err().expect("no volume").to_string();
    assert!(
        e.contains("[volume] path") && e.contains("ct.nii.gz"),
        "{e}"
    );
}

#[test]
fn the_examples_commented_positioner_is_a_dicom_view_and_one_geometry_is_allowed() {
    let commented: String = EXAMPLE
        .lines()
        .skip_while(|l| !l.starts_with("# positioner = {"))
        .take(2)
        .map(|l| l.trim_start_matches('#').trim().to_string())
        .collect::<Vec<_>>()
        .join(" ");
    let spec: ViewSpec = toml::from_str(&format!("image = \"x.dcm\"\n{commented}")).unwrap();
    check_view_spec(&spec).unwrap();
    let cam = camera_of(&spec, 100, 80, [1.0, 1.0]).unwrap();
    // LAO 30 / CRA 20: the source right, posterior and caudal of the isocentre, 800 mm.
    let s = cam.source_in_world();
    assert!(s.x < 0.0 && s.y > 0.0 && s.z < 0.0 && (s.coords.norm() - 800.0).abs() < 1e-9);
    assert!(cam.is_mirrored(), "L\\F seen from the detector");
    let both: ViewSpec = toml::from_str(&format!(
        "image = \"x.dcm\"\ncarm = {{ sid_mm = 800.0, sdd_mm = 1200.0 }}\n{commented}"
    ))
    .unwrap();
    assert!(check_view_spec(&both).unwrap_err().contains("exactly one"));
    let bad: ViewSpec = toml::from_str(&format!(
        "image = \"x.dcm\"\n{}",
        commented.replace("secondary_deg = 20.0", "secondary_deg = 95.0")
    ))
    .unwrap();
    assert!(check_view_spec(&bad)
        .unwrap_err()
        .contains("PositionerSecondaryAngle"));
}

#[test]
fn the_examples_commented_projection_matrix_is_its_lateral_carm() {
    // The lateral view's C-arm (256 px of 1.5 mm, as the example's images) and the matrix
    // the example offers instead, uncommented: one camera (it was once singular).
    let lateral = EXAMPLE.split("name = \"lateral\"").nth(1).unwrap();
    let line = lateral
        .lines()
        .find(|l| l.starts_with("# projection_matrix"))
        .unwrap()
        .trim_start_matches("# ");
    let with_matrix = EXAMPLE.replace(
        "carm = { sid_mm = 850.0, sdd_mm = 1020.0, primary_deg = 90.0 }",
        line,
    );
    let file = parse_case(Path::new("case.toml"), &with_matrix).unwrap();
    let example = parse_case(Path::new("case.toml"), EXAMPLE).unwrap();
    let p = |spec: &ViewSpec| {
        camera_of(spec, 256, 256, [1.5, 1.5])
            .unwrap()
            .projection_matrix()
    };
    let (a, b) = (p(&file.views[1]), p(&example.views[1]));
    let (a, b) = (a / a[(2, 3)], b / b[(2, 3)]);
    assert!((a - b).abs().max() < 1e-6 * b.abs().max(), "{a} vs {b}");
}

#[test]
fn cines_at_their_own_rates_are_paired_by_frame_time() {
    let dir = tempfile::tempdir().unwrap();
    let volume = fluoreg::head_phantom(&fluoreg::PhantomOptions {
        seed: 0,
        dims: [16; 3],
        voxel_mm: 8.0,
    })
    .unwrap();
    crate::write_nifti(&dir.path().join("ct.nii"), &volume).unwrap();
    // AP at 15 frames per second (6 frames), lateral at 7.5 (3): each frame's value is its
    // index, so the pairing shows in the pixels.
    for (name, primary, count, ms) in [
        ("ap", 0.0, 6, 1000.0 / 15.0),
        ("lat", 90.0, 3, 1000.0 / 7.5),
    ] {
        let positioner = Positioner {
            source_to_isocentre_mm: 800.0,
            source_to_detector_mm: 1200.0,
            primary_deg: primary,
            secondary_deg: 0.0,
            width: 32,
            height: 32,
            pixel_spacing_mm: [4.0, 4.0],
            orientation: None,
        };
        let frames: Vec<Image2<f32>> = (0..count)
            .map(|k| {
                let mut image = Image2::filled(32, 32, k as f32);
                image.data[0] = 100.0;
                image
            })
            .collect();
        crate::write_xray_cine(
            &dir.path().join(format!("{name}.dcm")),
            &frames,
            Some(ms),
            &positioner,
            crate::XrayModality::Xa,
            None,
            fluoreg::IntensityModel::LineIntegral,
        )
        .unwrap();
    }
    let view = |name: &str, primary: f64| {
        format!(
            "[[view]]\nname = \"{name}\"\nsequence = \"{name}.dcm\"\n\
             positioner = {{ source_to_patient_mm = 800.0, source_to_detector_mm = 1200.0, primary_deg = {primary:?} }}\n"
        )
    };
    let text = format!(
        "[volume]\npath = \"ct.nii\"\nvalues = \"mu\"\n{}{}",
        view("ap", 0.0),
        view("lat", 90.0)
    );
    let path = dir.path().join("case.toml");
    std::fs::write(&path, text).unwrap();
    let case = load_case(&path).unwrap();
    let seq = case.sequence.unwrap();
    // The slower view sets the clock: 3 frames at 0, 2/15 and 4/15 s, with AP frames 0, 2, 4.
    assert_eq!(seq.frames(), 3);
    for (k, ap) in [(0usize, 0.0f32), (1, 2.0), (2, 4.0)] {
        assert!((seq.time_s(k) - k as f64 / 7.5).abs() < 1e-9);
        let a = seq.frame(0, k).unwrap().image.data[9];
        let l = seq.frame(1, k).unwrap().image.data[9];
        assert!(
            (a - ap).abs() < 0.01 && (l - k as f32).abs() < 0.01,
            "{k}: {a} {l}"
        );
    }
}
