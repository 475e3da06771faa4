//! `fluoreg info FILE`: what a volume, an image, a DICOM folder or a case file holds.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use fluoreg::{Image2, Volume};

use fluoreg_io::case::load_case;
use fluoreg_io::xray_header::XrayHeader;

/// Arguments of `fluoreg info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// A volume (.nii, .nii.gz, .mha, .mhd, .nrrd, .nhdr), a DICOM folder, an image (.png,
    /// .tif, .dcm, .mha) or a case file (.toml).
    pub file: PathBuf,
    /// DICOM folder: which series.
    #[arg(long)]
    pub series_uid: Option<String>,
    /// A DICOM X-ray: also write its mask over the image here (PNG; masked pixels red).
    #[arg(long)]
    pub overlay: Option<PathBuf>,
}

/// The smallest and largest of `data` (the CLI's one min-max of pixel or voxel values).
pub(crate) fn range(data: &[f32]) -> (f32, f32) {
    data.iter()
        .fold((f32::INFINITY, f32::NEG_INFINITY), |(a, b), &v| {
            (a.min(v), b.max(v))
        })
}

fn print_volume(v: &Volume<f32>) {
    let g = &v.grid;
    let (lo, hi) = range(&v.data);
    say!(
        "size:      {} x {} x {} voxels",
        g.dims[0],
        g.dims[1],
        g.dims[2]
    );
    say!(
        "spacing:   {:.4} x {:.4} x {:.4} mm",
        g.spacing_mm[0],
        g.spacing_mm[1],
        g.spacing_mm[2]
    );
    say!(
        "origin:    ({:.3}, {:.3}, {:.3}) mm, LPS (voxel 0's centre)",
        g.origin_mm[0],
        g.origin_mm[1],
        g.origin_mm[2]
    );
    for (axis, name) in ["i", "j", "k"].iter().enumerate() {
        let d = g.direction.column(axis);
        say!("direction {name}: ({:.5}, {:.5}, {:.5})", d[0], d[1], d[2]);
    }
    let c = g.centre_in_ct();
    say!("centre:    ({:.3}, {:.3}, {:.3}) mm", c.x, c.y, c.z);
    say!("values:    {lo} .. {hi}");
    say!(
        "memory:    {:.1} MB as f32",
        v.data.len() as f64 * 4.0 / 1e6
    );
}

fn is_volume_name(path: &Path) -> bool {
    let n = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    [".nii", ".nii.gz", ".nrrd", ".nhdr"]
        .iter()
        .any(|e| n.ends_with(e))
}

/// A case file: everything it names read and checked.
fn case_info(path: &Path) -> Result<()> {
    let case = load_case(path)?;
    for warning in &case.warnings {
        tell!("warning: {}: {warning}", path.display());
    }
    say!(
        "case file: {} (every file it names was read)",
        path.display()
    );
    print_volume(&case.volume);
    say!("  (values above are attenuation, 1/mm, after the case's HU conversion)");
    for (v, choice) in case.views.iter().zip(&case.intensity) {
        let (lo, hi) = range(&v.image.data);
        let s = v.camera.source_in_world();
        say!(
            "view {}: {} x {} px of {:?} mm, {} values {lo} .. {hi}, source at ({:.1}, {:.1}, {:.1}) mm, weight {}{}",
            v.name,
            v.image.width,
            v.image.height,
            v.camera.pixel_spacing_mm(),
            v.intensity,
            s.x,
            s.y,
            s.z,
            v.weight,
            if v.mask.is_some() { ", masked" } else { "" }
        );
        say!("  intensity model {}: {}", choice.model, choice.reason);
    }
    let start = match (case.start.pose(), case.start.region()) {
        (Some(pose), _) => format!("{:?} (case convention)", case.user_params(pose)),
        (None, region) => format!(
            "{} search, no start pose; region {}",
            case.start.search(),
            region.map_or_else(String::new, crate::register_cmd::describe_region)
        ),
    };
    say!(
        "start: {start}; method: {} with {} levels, metric {}",
        case.options.optimizer.name(),
        case.options.levels,
        case.options.metric
    );
    if let Some(t) = &case.truth {
        say!("truth: {:?}", case.user_params(t));
    }
    if let Some(seq) = &case.sequence {
        say!(
            "sequence: {} frames per view ({}), {}, {}; `fluoreg track` follows it",
            seq.frames(),
            seq.views
                .iter()
                .map(|v| v.path.display().to_string())
                .collect::<Vec<_>>()
                .join(", "),
            seq.fps.map_or_else(
                || "no frame rate (frame k at k s)".into(),
                |f| format!("{f} frames per second")
            ),
            if seq.truth.is_some() {
                "a true pose per frame"
            } else {
                "no truth"
            }
        );
    }
    say!("case OK");
    Ok(())
}

/// A DICOM series folder.
fn dicom_folder_info(path: &Path, series_uid: Option<&str>) -> Result<()> {
    let (volume, info) = fluoreg_io::read_dicom_series(path, series_uid)?;
    say!("DICOM folder: {}", path.display());
    for (uid, n) in &info.series_found {
        let mark = if *uid == info.series_uid {
            " (read)"
        } else {
            ""
        };
        say!("series {uid}: {n} slices{mark}");
    }
    for s in &info.skipped {
        say!("skipped (not a DICOM image): {}", s.display());
    }
    say!("transfer syntax: {}", info.transfer_syntax);
    if let Some(t) = info.slice_thickness_mm {
        say!(
            "SliceThickness {t} mm; spacing from ImagePositionPatient {:.4} mm",
            volume.grid.spacing_mm[2]
        );
    }
    print_volume(&volume);
    Ok(())
}

/// A value with its unit, unless it is "missing" or "implausible: ...".
fn with_unit(text: String, unit: &str) -> String {
    if text.starts_with("missing") || text.starts_with("implausible") {
        text
    } else {
        format!("{text} {unit}")
    }
}

/// The geometry attributes of a DICOM X-ray header, found and missing.
fn print_geometry_attributes(h: &XrayHeader) {
    use fluoreg_io::xray_header::describe;
    say!("geometry attributes:");
    for (name, value) in [
        (
            "DistanceSourceToDetector (0018,1110)",
            with_unit(describe(&h.source_to_detector_mm), "mm"),
        ),
        (
            "DistanceSourceToPatient (0018,1111)",
            with_unit(describe(&h.source_to_patient_mm), "mm"),
        ),
        (
            "EstimatedRadiographicMagnificationFactor (0018,1114)",
            describe(&h.magnification),
        ),
        (
            "PositionerPrimaryAngle (0018,1510)",
            describe(&h.primary_deg),
        ),
        (
            "PositionerSecondaryAngle (0018,1511)",
            describe(&h.secondary_deg),
        ),
        (
            "ImagerPixelSpacing (0018,1164)",
            describe(&h.imager_pixel_spacing_mm),
        ),
        ("PixelSpacing (0028,0030)", describe(&h.pixel_spacing_mm)),
        (
            "PatientOrientation (0020,0020)",
            describe(&h.patient_orientation),
        ),
        (
            "PatientPosition (0018,5100)",
            format!("{:?}", h.patient_position),
        ),
        ("ViewPosition (0018,5101)", format!("{:?}", h.view_position)),
    ] {
        say!("  {name}: {value}");
    }
    say!("  ShutterShape (0018,1600): {:?}", h.shutters);
    say!(
        "  CollimatorShape (0018,1700): {:?} (1-based columns and rows)",
        h.collimator
    );
}

/// The positioner a header's geometry makes, or why it cannot be made.
fn print_positioner(h: &XrayHeader) {
    match h.positioner(0, &Default::default()) {
        Ok((p, notes)) => {
            say!(
                "positioner: primary {} deg, secondary {} deg, source to isocentre {} mm, to \
                 detector {} mm, {:?} mm pixels, orientation {:?}",
                p.primary_deg,
                p.secondary_deg,
                p.source_to_isocentre_mm,
                p.source_to_detector_mm,
                p.pixel_spacing_mm,
                p.orientation
                    .as_ref()
                    .map(|o| format!("{}\\{}", o.row, o.column))
            );
            for n in notes {
                say!("  note: {n}");
            }
        }
        Err(e) => say!("positioner: cannot be made: {e}"),
    }
}

/// An overlay of the image in grey with its masked pixels red.
fn write_mask_overlay(out: &Path, image: &Image2<f32>, mask: &fluoreg::Mask) -> Result<()> {
    let (lo, hi) = fluoreg::quantile_window(image, 0.01, 0.99);
    let grey = fluoreg::window_to_u8(image, lo, hi);
    let data = grey
        .data
        .iter()
        .zip(&mask.data)
        .map(|(&g, &used)| {
            if used {
                [g, g, g]
            } else {
                [g / 2 + 127, g / 3, g / 3]
            }
        })
        .collect();
    fluoreg_io::write_png_rgb(out, &Image2::new(image.width, image.height, data)?)?;
    say!("wrote {} (masked pixels red)", out.display());
    Ok(())
}

/// A DICOM X-ray's geometry attributes, found and missing, the positioner they make, and
/// what its mask leaves out (shutters, collimator, collimated borders, burned-in markers).
fn xray_header_info(path: &Path, image: &Image2<f32>, overlay: Option<&Path>) -> Result<()> {
    let h = fluoreg_io::xray_header::read_xray_header(path)?;
    print_geometry_attributes(&h);
    for p in &h.problems {
        tell!("warning: {}: {p}", path.display());
    }
    print_positioner(&h);
    let (intensity, why) = h.intensity_model();
    say!("intensity model: {intensity} ({why})");
    if h.modality_lut_sequence {
        say!("Modality LUT Sequence: present, NOT applied (only RescaleSlope/Intercept are)");
    }
    if h.voi_lut {
        say!("VOI LUT / window: present, not applied (registration uses the stored values)");
    }
    let m = h.mask(image, true)?;
    for w in &m.warnings {
        tell!("warning: {}: {w}", path.display());
    }
    let total = m.mask.data.len() as f64;
    let e = m.exclusions.as_ref().expect("looked for");
    let [top, bottom, left, right] = e.border_lines;
    say!(
        "mask: {:.1} % masked: {:.1} % outside the shutters/collimator; collimated borders: \
         top {top}, bottom {bottom}, left {left}, right {right} lines; {} burned-in marker(s) \
         of {} px",
        100.0 * m.masked() as f64 / total,
        100.0 * m.outside_shutters as f64 / total,
        e.markers,
        e.marker_pixels
    );
    if let Some(out) = overlay {
        write_mask_overlay(out, image, &m.mask)?;
    }
    Ok(())
}

/// A 2D image (DICOM, PNG, TIFF, MetaImage).
fn image_info(path: &Path, name: &str, overlay: Option<&Path>) -> Result<()> {
    // A DICOM file is decoded once, keeping what the file says about it.
    let dicom =
        if name.ends_with(".dcm") || name.ends_with(".dicom") || fluoreg_io::has_dicom_marker(path)
        {
            Some(fluoreg_io::read_dicom_image(path, 0)?)
        } else {
            None
        };
    let (image, spacing) = match &dicom {
        Some(d) => (d.image.clone(), d.pixel_spacing_mm),
        None => {
            let x = fluoreg_io::read_image(path, 0)?;
            (x.image, x.pixel_spacing_mm)
        }
    };
    let (lo, hi) = range(&image.data);
    say!("image: {}", path.display());
    say!("size:    {} x {} px", image.width, image.height);
    match spacing {
        Some(s) => say!("spacing: {} x {} mm (columns, rows)", s[0], s[1]),
        None => say!("spacing: not recorded in the file"),
    }
    say!("values:  {lo} .. {hi}");
    if let Some(d) = &dicom {
        say!(
            "DICOM:   modality {}, {}{}, {} frame(s)",
            d.modality,
            d.photometric,
            if d.photometric == "MONOCHROME1" {
                " (inverted on reading: larger = more attenuation)"
            } else {
                ""
            },
            d.frames
        );
        // Cross-sectional images have no projection geometry to report.
        if !matches!(d.modality.as_str(), "CT" | "MR" | "PT" | "NM" | "US") {
            xray_header_info(path, &d.image, overlay)?;
        } else if overlay.is_some() {
            anyhow::bail!(
                "--overlay: only for an X-ray (this is a {} image)",
                d.modality
            );
        }
    } else if overlay.is_some() {
        anyhow::bail!("--overlay: only for a DICOM X-ray (its mask comes from the header)");
    }
    Ok(())
}

/// Run `fluoreg info`.
pub fn run(args: &InfoArgs) -> Result<()> {
    let path = &args.file;
    if let Some(o) = &args.overlay {
        crate::method::png_name("--overlay", o)?;
    }
    if args
        .overlay
        .as_ref()
        .is_some_and(|o| fluoreg_io::same_file(o, path))
    {
        return Err(crate::method::usage(format!(
            "--overlay {}: expected another file than the one described (it would replace it)",
            path.display()
        )));
    }
    let name = path.to_string_lossy().to_ascii_lowercase();
    if name.ends_with(".toml") {
        return case_info(path);
    }
    if path.is_dir() {
        return dicom_folder_info(path, args.series_uid.as_deref());
    }
    let meta = name.ends_with(".mha") || name.ends_with(".mhd");
    let volume = if is_volume_name(path) {
        Some(fluoreg_io::read_volume(path, None)?)
    } else if meta {
        // A MetaImage may hold an image or a volume: NDims decides.
        match fluoreg_io::read_mha_volume(path) {
            Ok(v) => Some(v),
            Err(e) if e.to_string().contains("expected 3 for a volume") => None,
            Err(e) => return Err(e.into()),
        }
    } else {
        None
    };
    if let Some(volume) = volume {
        say!(
            "volume: {} ({:?})",
            path.display(),
            fluoreg_io::volume_format(path)?
        );
        print_volume(&volume);
        return Ok(());
    }
    image_info(path, &name, args.overlay.as_deref())
}
