//! What users bring and do (issue 38): images that do not say what they hold, a wrong stated
//! model, the couch correction, and work stopped by a signal.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::{fluoreg, read_json, stderr};

/// `fluoreg simulate` of the phantom into `out` with `flags` (128 px of 2 mm and the true
/// pose 6,-4,5,3,-2,2 unless they say otherwise); the case file's text.
fn simulate(out: &Path, flags: &[&str]) -> String {
    let mut args = vec!["simulate", "--out", out.to_str().unwrap()];
    for (flag, value) in [
        ("--detector-px", "128"),
        ("--pixel-mm", "2"),
        ("--pose", "6,-4,5,3,-2,2"),
    ] {
        if !flags.contains(&flag) {
            args.extend([flag, value]);
        }
    }
    args.extend(flags);
    let o = fluoreg(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read_to_string(out.join("case.toml")).unwrap()
}

/// Rewrite `image` (a PNG fluoreg wrote, which states its model) as a PNG that states
/// nothing, its pixels the same: what another tool saves.
fn strip_statement(image: &Path) {
    let stated = fluoreg_io::read_image(image, 0).unwrap();
    assert!(
        stated.stated_intensity.is_some(),
        "fluoreg's PNG states its model"
    );
    fluoreg_io::write_png16(image, &stated.image, (0.0, 65535.0), None).unwrap();
    let plain = fluoreg_io::read_image(image, 0).unwrap();
    assert_eq!(plain.stated_intensity, None);
    assert_eq!(plain.image, stated.image);
}

/// The case text without `intensity` keys or masks: what a user writes for their PNGs.
fn without_keys(text: &str) -> String {
    text.lines()
        .filter(|l| !l.starts_with("intensity = ") && !l.starts_with("mask = "))
        .collect::<Vec<_>>()
        .join("\n")
}

/// `fluoreg register CASE --out OUT`, which must succeed.
fn register(case: &Path, out: &Path) -> std::process::Output {
    let o = fluoreg(&[
        "register",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

fn info(case: &Path) -> String {
    let o = fluoreg(&["info", case.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

#[test]
fn pngs_that_state_nothing_get_their_model_from_the_image_and_register() {
    let dir = tempfile::tempdir().unwrap();
    for (kind, flags, model) in [
        ("processed", &[][..], "processed"),
        ("raw", &["--xray-output", "raw"][..], "raw"),
    ] {
        let out = dir.path().join(kind);
        let text = simulate(&out, flags);
        for view in ["ap", "lateral"] {
            strip_statement(&out.join(format!("{view}.png")));
        }
        let case = out.join("plain.toml");
        std::fs::write(&case, without_keys(&text)).unwrap();
        let shown = info(&case);
        assert_eq!(
            shown
                .matches(&format!("intensity model {model}: no intensity key"))
                .count(),
            2,
            "{kind}: {shown}"
        );
        let result = out.join("result");
        register(&case, &result);
        let json = read_json(&result.join("result.json"));
        let tre = json["result"]["final_tre_mm"].as_f64().unwrap();
        assert!(tre < 1.0, "{kind}: final mTRE {tre} mm");
        assert_eq!(
            json["result"]["confidence"]["verdict"], "ok",
            "{kind}: {json}"
        );
        assert_eq!(json["views"][0]["intensity"], model);
        let reason = json["views"][0]["intensity_reason"].as_str().unwrap();
        assert!(reason.contains("detected from the image"), "{reason}");
    }
}

#[test]
fn a_key_wins_over_the_file_and_the_file_over_the_detection() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("li");
    // Line integrals as a PNG from `drr`: the PNG states the model; the key overrides it.
    let text = simulate(&out, &["--drr-noise", "0"]);
    assert!(
        text.contains("ap.tif"),
        "--drr-noise writes line integrals: {text}"
    );
    let png = out.join("ap.png");
    let o = fluoreg(&[
        "drr",
        "--volume",
        out.join("phantom.nii").to_str().unwrap(),
        "--values",
        "mu",
        "--detector-px",
        "128",
        "--pixel-mm",
        "2",
        "--out",
        png.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let stated = fluoreg_io::read_image(&png, 0)
        .unwrap()
        .stated_intensity
        .unwrap();
    assert_eq!(stated.model, fluoreg::IntensityModel::LineIntegral);
    let case = out.join("png.toml");
    std::fs::write(&case, without_keys(&text).replacen("ap.tif", "ap.png", 1)).unwrap();
    let shown = info(&case);
    assert!(
        shown.contains("intensity model line-integral: the file states it"),
        "{shown}"
    );
    let keyed = out.join("keyed.toml");
    std::fs::write(
        &keyed,
        text.replacen("ap.tif", "ap.png", 1).replacen(
            "intensity = \"line-integral\"",
            "intensity = \"processed\"",
            1,
        ),
    )
    .unwrap();
    assert!(info(&keyed).contains("intensity model processed: the case file says so"));
    // `drr --intensity-i0` into DICOM says LIN, the model of an intensity image.
    let dcm = out.join("counts.dcm");
    let o = fluoreg(&[
        "drr",
        "--volume",
        out.join("phantom.nii").to_str().unwrap(),
        "--values",
        "mu",
        "--intensity-i0",
        "1000",
        "--out",
        dcm.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let header = fluoreg_io::xray_header::read_xray_header(&dcm).unwrap();
    assert_eq!(header.intensity_model().0, fluoreg::IntensityModel::Raw);
    // A statement that names no model is an error naming the file and the field.
    let bad = out.join("bad.png");
    let image = fluoreg::Image2::filled(4, 4, 1.0f32);
    fluoreg_io::write_png16(&bad, &image, (0.0, 2.0), None).unwrap();
    let mut bytes = std::fs::read(&bad).unwrap();
    // A tEXt chunk after IHDR (8-byte signature + 25-byte IHDR chunk).
    let mut chunk = Vec::new();
    let data = b"fluoreg intensity\0log";
    chunk.extend((data.len() as u32).to_be_bytes());
    chunk.extend(b"tEXt");
    chunk.extend(data);
    let crc = crc32(&chunk[4..]);
    chunk.extend(crc.to_be_bytes());
    bytes.splice(33..33, chunk);
    std::fs::write(&bad, bytes).unwrap();
    let e = fluoreg_io::read_image(&bad, 0).unwrap_err().to_string();
    assert!(
        e.contains("bad.png") && e.contains("fluoreg intensity") && e.contains("\"log\""),
        "{e}"
    );
}

/// CRC-32 (ISO 3309, as PNG's chunks use), bit by bit.
fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xFFFF_FFFFu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 == 1 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    !crc
}

#[test]
fn a_radiograph_stated_as_line_integrals_gets_a_verdict_that_names_the_model() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("processed");
    let text = simulate(&out, &[]);
    let case = out.join("wrong.toml");
    let wrong =
        without_keys(&text).replace("\nimage = ", "\nintensity = \"line-integral\"\nimage = ");
    std::fs::write(&case, wrong).unwrap();
    let result = out.join("result");
    register(&case, &result);
    let json = read_json(&result.join("result.json"));
    let confidence = &json["result"]["confidence"];
    assert_eq!(confidence["verdict"], "failed");
    let reasons = confidence["reasons"].to_string();
    assert!(
        reasons.contains("the model, not the pose, is wrong")
            && reasons.contains("set intensity = \\\"processed\\\""),
        "{reasons}"
    );
}

#[test]
fn the_couch_correction_is_the_found_shift_on_the_table_axes_or_says_why_not() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("couch");
    // The truth: the CT 5 mm towards the patient's left (world +x) of the plan, whose
    // isocentre is the CT's grid centre (the placement's zero).
    let text = simulate(
        &out,
        &[
            "--drr-noise",
            "0",
            "--pose",
            "5,0,0,0,0,0",
            "--start",
            "2,1,1,0,0,0",
        ],
    );
    let result = out.join("none");
    let o = register(&out.join("case.toml"), &result);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("couch correction: none (the case has no [treatment]"),
        "{stdout}"
    );
    let json = read_json(&result.join("result.json"));
    assert!(json.get("couch_correction").is_none());
    assert!(json["couch_correction_unavailable"]
        .as_str()
        .unwrap()
        .contains("[treatment]"));
    // The phantom's grid centre in its own frame: the isocentre of the plan.
    let centre = json["rotation_centre_in_ct_mm"].clone();
    for (position, lateral) in [("HFS", -5.0), ("HFP", 5.0), ("FFS", 5.0), ("FFP", -5.0)] {
        let case = out.join(format!("{position}.toml"));
        std::fs::write(
            &case,
            format!(
                "{text}\n[treatment]\nisocentre_in_ct_mm = {centre}\npatient_position = \
                 \"{position}\"\nworld_is_room = true\n"
            ),
        )
        .unwrap();
        let result = out.join(position);
        register(&case, &result);
        let c = &read_json(&result.join("result.json"))["couch_correction"];
        let get = |k: &str| c[k].as_f64().unwrap();
        assert!((get("lateral_mm") - lateral).abs() < 0.2, "{position}: {c}");
        for k in ["longitudinal_mm", "vertical_mm"] {
            assert!(get(k).abs() < 0.2, "{position}: {c}");
        }
        for k in ["pitch_deg", "roll_deg", "yaw_deg"] {
            assert!(get(k).abs() < 0.2, "{position}: {c}");
        }
        assert_eq!(c["patient_position"], position);
    }
}

/// Start `fluoreg ARGS`, send `signal` after `after`, and wait: its output, exit code and the
/// seconds from the signal to its exit.
fn signalled(args: &[&str], signal: &str, after: Duration) -> (String, Option<i32>, f64) {
    let child = Command::new(env!("CARGO_BIN_EXE_fluoreg"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(after);
    let sent = Instant::now();
    let kill = Command::new("kill")
        .args([&format!("-{signal}"), &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let o = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&o.stdout).into_owned() + &stderr(&o);
    (text, o.status.code(), sent.elapsed().as_secs_f64())
}

#[test]
fn a_signal_stops_work_with_the_shells_code_and_says_what_was_kept() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("case");
    simulate(&out, &["--seed", "3"]);
    // A registration stopped part-way: 130, nothing written.
    let result = dir.path().join("result");
    let (text, code, _) = signalled(
        &[
            "register",
            out.join("case.toml").to_str().unwrap(),
            "--out",
            result.to_str().unwrap(),
        ],
        "INT",
        Duration::from_millis(700),
    );
    assert_eq!(code, Some(130), "{text}");
    assert!(
        text.contains("stopped by SIGINT: nothing in") && text.contains("was changed"),
        "{text}"
    );
    // The folder the stopped run made is removed again, with the staged files.
    assert!(!result.exists());
    assert!(!std::fs::read_dir(dir.path())
        .unwrap()
        .flatten()
        .any(|e| e.file_name().to_string_lossy().contains("staging")));
    // An experiment stopped by SIGTERM: 143; what it kept is its finished runs, whole lines
    // that --resume continues from.
    let exp = dir.path().join("exp");
    let args = [
        "experiment",
        "two-view",
        "--runs",
        "40",
        "--phantom-dims",
        "48",
        "--detector-px",
        "64",
        "--optimizers",
        "simplex",
        "--out",
        exp.to_str().unwrap(),
    ];
    let (text, code, _) = signalled(&args, "TERM", Duration::from_millis(2500));
    assert_eq!(code, Some(143), "{text}");
    assert!(
        text.contains("stopped by SIGTERM") && text.contains("runs.jsonl"),
        "{text}"
    );
    let runs = std::fs::read_to_string(exp.join("runs.jsonl")).unwrap();
    assert!(runs.ends_with('\n') && runs.lines().count() < 40, "{runs}");
    for line in runs.lines() {
        serde_json::from_str::<serde_json::Value>(line).unwrap();
    }
    let leftovers: Vec<_> = std::fs::read_dir(&exp)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp") || n.contains(".part"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
