//! Sizes, memory and counts: overflowing sizes, volumes larger than the memory, FIFOs, the
//! named limits, overflowing values, the runs limit.

use super::*;

#[test]
fn overflowing_sizes_are_refused_by_every_command() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let nrrd = d.join("big.nrrd");
    std::fs::write(
        &nrrd,
        "NRRD0004\ntype: short\ndimension: 3\nsizes: 2305843009213693952 4 4\nencoding: raw\nendian: little\n\n",
    )
    .unwrap();
    let mha = d.join("big.mha");
    std::fs::write(
        &mha,
        "ObjectType = Image\nNDims = 3\nDimSize = 2305843009213693952 4 4\nElementType = MET_SHORT\nElementDataFile = LOCAL\n",
    )
    .unwrap();
    for (file, field) in [(&nrrd, "sizes"), (&mha, "DimSize")] {
        for args in [
            vec!["info", s(file)],
            vec!["drr", "--volume", s(file), "--out", s(&d.join("o.tif"))],
        ] {
            let (code, e) = run(&args);
            assert_eq!(code, Some(1), "{e}");
            assert!(
                e.contains(s(file)) && e.contains(field) && e.contains("voxels"),
                "{e}"
            );
        }
    }
    assert!(!d.join("o.tif").exists());
}

#[cfg(target_os = "linux")]
#[test]
fn a_volume_larger_than_the_memory_is_an_error_not_an_abort() {
    // 1024^3 int16 in a sparse file: within the voxel limit, but its 4 GiB of floats do not
    // fit under a 3 GiB address-space limit (before the check: exit 134, "memory allocation failed").
    let dir = tempfile::tempdir().unwrap();
    let raw = dir.path().join("v.raw");
    std::fs::File::create(&raw)
        .unwrap()
        .set_len(2 << 30)
        .unwrap();
    let mhd = dir.path().join("v.mhd");
    std::fs::write(
        &mhd,
        "ObjectType = Image\nNDims = 3\nDimSize = 1024 1024 1024\nElementType = MET_SHORT\nElementDataFile = v.raw\n",
    )
    .unwrap();
    let (code, e) = run_limited(3, &["info", s(&mhd)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(
        e.contains("v.raw") && e.contains("not enough memory"),
        "{e}"
    );
}

#[cfg(unix)]
#[test]
fn a_fifo_named_like_a_volume_is_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    // Each reader would block on a FIFO with no writer (before the check `.mha` hung; so did
    // `.nii`): refused at once, whatever the name says.
    for name in [
        "v.mha", "v.nii", "v.nii.gz", "v.nrrd", "x.png", "x.tif", "x.dcm", "c.toml",
    ] {
        let fifo = dir.path().join(name);
        assert!(Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap()
            .success());
        let (code, e) = run(&["info", s(&fifo)]);
        assert_eq!(code, Some(1), "{name}: {e}");
        assert!(e.contains(name) && e.contains("FIFO"), "{name}: {e}");
    }
}

#[test]
fn sizes_past_the_limits_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let vol = volume(d);
    let out = d.join("o.tif");
    let (code, e) = run(&[
        "drr",
        "--volume",
        s(&vol),
        "--detector-px",
        "100000",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("detector size") && e.contains("pixels"), "{e}");
    let (code, e) = run(&[
        "experiment",
        "two-view",
        "--phantom-dims",
        "3000",
        "--out",
        s(&d.join("x")),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("voxels") && !d.join("x").exists(), "{e}");
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 1\nmrf_labels = 10001")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("labels") && e.contains("31"), "{e}");
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 1\nmetric = \"grad-ncc:1e9\"")
    });
    let (code, e) = run(&["info", s(&c)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("metric") && e.contains("SIGMA"), "{e}");
    // The limits can be raised or lowered by name; a bad name is a usage error.
    let (code, e) = run(&["--limit", "voxels=100", "info", s(&vol)]);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("the limit `voxels`"), "{e}");
    let (code, e) = run(&["info", s(&vol), "--limit", "voxel=100"]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("voxels, pixels, bytes, labels"), "{e}");
}

#[test]
fn overflowing_values_are_errors_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let huge = d.join("huge.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 3\nDimSize = 8 8 8\nElementSpacing = 4 4 4\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n".to_vec();
    bytes.extend((0..512).flat_map(|_| 3e38f32.to_le_bytes()));
    std::fs::write(&huge, bytes).unwrap();
    let out = d.join("o.tif");
    let (code, e) = drr_mu(&huge, &[], &out);
    assert_eq!(code, Some(1), "{e}");
    assert!(e.contains("huge.mha") && e.contains("too large"), "{e}");
    assert!(!out.exists());
    // Targets near f32's largest value under ssd (once reported as `"cost": null`): either a
    // finite cost in result.json or an error naming the cost, and then no result.
    let c = case(d, |t| {
        t.replace("levels = 1", "levels = 2\nmetric = \"ssd\"")
    });
    let big = d.join("big.mha");
    let mut bytes = b"ObjectType = Image\nNDims = 2\nDimSize = 32 32\nElementType = MET_FLOAT\nElementDataFile = LOCAL\n".to_vec();
    bytes.extend((0..1024).flat_map(|i| ((3.4e38 * (i % 7) as f64 / 6.0) as f32).to_le_bytes()));
    std::fs::write(&big, bytes).unwrap();
    // Stated as line integrals: an image stating nothing would be detected, and this one's
    // seven plateaus left nothing for `processed` once its clipped values are dropped.
    let text = std::fs::read_to_string(&c)
        .unwrap()
        .replace("\"ap.tif\"", "\"big.mha\"\nintensity = \"line-integral\"");
    std::fs::write(&c, text).unwrap();
    let r = d.join("r");
    let (code, e) = run(&["register", s(&c), "--out", s(&r)]);
    if code == Some(0) {
        let result = crate::common::read_json(&r.join("result.json"));
        let cost = &result["result"]["final_cost"];
        assert!(cost.as_f64().is_some_and(f64::is_finite), "{cost}");
    } else {
        assert_eq!(code, Some(1), "{e}");
        assert!(e.contains("cost"), "{e}");
        assert!(!r.join("result.json").exists());
    }
}

#[test]
fn an_experiment_of_more_runs_than_the_limit_is_refused_before_it_writes() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("exp");
    let (code, e) = run(&[
        "experiment",
        "two-view",
        "--runs",
        "99999999999999",
        "--out",
        s(&out),
    ]);
    assert_eq!(code, Some(2), "{e}");
    assert!(e.contains("--runs") && e.contains("--limit runs="), "{e}");
    assert!(!out.exists(), "nothing written");
    // The limit is a named one: raised, the same count passes this check (and is refused by
    // the next, --phantom-dims 4, so that nothing runs).
    let (code, e) = run(&[
        "--limit",
        "runs=1e15",
        "experiment",
        "two-view",
        "--runs",
        "99999999999999",
        "--phantom-dims",
        "4",
        "--out",
        s(&out),
    ]);
    assert_ne!(code, Some(0), "{e}");
    assert!(!e.contains("--runs"), "{e}");
    assert!(!out.exists(), "nothing written");
}
