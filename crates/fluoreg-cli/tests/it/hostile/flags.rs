//! Flags and messages: negative numbers read as values, bad values refused as flags (exit 2)
//! with the flag named, each OS error said once.

use super::*;

#[test]
fn messages_are_clear_and_outputs_are_not_clobbered() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // The OS's words once, not twice.
    let missing = d.join("missing.mha");
    let (code, e) = run(&["info", s(&missing)]);
    assert_eq!(code, Some(1), "{e}");
    assert_eq!(e.matches("No such file").count(), 1, "{e}");
    // A named file's error once, after the naming file's context.
    let c = case(d, |t| {
        t.replace("image = \"ap.tif\"", "image = \"gone.tif\"")
    });
    let (_, e) = run(&["info", s(&c)]);
    assert_eq!(e.matches("gone.tif").count(), 1, "{e}");
    // --preview onto --out is refused before anything is rendered.
    let vol = volume(d);
    let out = d.join("o.png");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--out",
        s(&out),
        "--preview",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(!out.exists());
    // A folder given as an image says so.
    let c = case(d, |t| t.replace("image = \"ap.tif\"", "image = \"sub\""));
    std::fs::create_dir(d.join("sub")).unwrap();
    let (_, e) = run(&["info", s(&c)]);
    assert!(e.contains("found a folder"), "{e}");
}

#[test]
fn flags_and_case_values_of_the_first_probes_are_refused_or_read_right() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A negative number is a value, not a flag (once "unexpected argument '-8'").
    let out = d.join("kvp");
    let (code, e) = run(&["simulate", "--kvp", "-80", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(
        e.contains("--kvp") && !e.contains("unexpected argument"),
        "{e}"
    );
    assert!(!out.exists());
    // Two views of one name would write one over the other.
    let out = d.join("dup");
    let (code, e) = run(&[
        "simulate",
        "--views",
        "ap:0:0,ap:90:0",
        "--detector-px",
        "32",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--views") && e.contains("ap"), "{e}");
    assert!(!out.exists());
    // A DICOM of intensities (a DRR through --intensity-i0) says so: not a line integral.
    let vol = volume(d);
    let dcm = d.join("i0.dcm");
    let (code, e) = drr_mu(
        &vol,
        &[
            "--detector-px",
            "32",
            "--pixel-mm",
            "4",
            "--intensity-i0",
            "1000",
        ],
        &dcm,
    );
    assert_eq!(code, Some(0), "{e}");
    let obj = dicom_object::open_file(&dcm).unwrap();
    let relationship = obj
        .element(dicom_dictionary_std::tags::PIXEL_INTENSITY_RELATIONSHIP)
        .unwrap()
        .to_str()
        .unwrap()
        .trim()
        .to_string();
    assert_eq!(relationship, "LIN");
    // Case values that could never register: a bound below the stop tolerance, a
    // projection matrix that is only scaled (homogeneous: as good as unscaled).
    let c = case(d, |t| {
        t.replace("[method]", "[method]\nsearch_bound = 1e-9")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("search_bound"), "{e}");
}

#[test]
fn an_empty_detector_is_a_usage_error_and_a_file_is_no_output_folder() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let drr = d.join("d.png");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--detector-px",
        "0",
        "--out",
        s(&drr),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--detector-px"), "{e}");
    assert!(!drr.exists());
    let out = d.join("sim");
    let (code, e) = run(&["simulate", "--detector-px", "0", "--out", s(&out)]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--detector-px"), "{e}");
    assert!(!out.exists());
    // An output folder named like a file that exists: the file is kept, the reason given.
    let file = d.join("notes.txt");
    std::fs::write(&file, "mine").unwrap();
    let (code, e) = run(&["simulate", "--detector-px", "32", "--out", s(&file)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("notes.txt") && e.contains("expected a folder"),
        "{e}"
    );
    assert_eq!(std::fs::read_to_string(&file).unwrap(), "mine");
    assert_no_staging(d);
}
