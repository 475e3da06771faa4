//! `fluoreg info FILE`: what a volume, an image, a DICOM folder or a case file holds.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use fluoreg::Volume;

use fluoreg_io::case::load_case;

/// Arguments of `fluoreg info`.
#[derive(Args, Debug)]
pub struct InfoArgs {
    /// A volume (.nii, .nii.gz, .mha, .mhd, .nrrd, .nhdr), a DICOM folder, an image (.png,
    /// .tif, .dcm, .mha) or a case file (.toml).
    pub file: PathBuf,
    /// DICOM folder: which series.
    #[arg(long)]
    pub series_uid: Option<String>,
}

fn range(data: &[f32]) -> (f32, f32) {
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
    say!(
        "case file: {} (every file it names was read)",
        path.display()
    );
    print_volume(&case.volume);
    say!("  (values above are attenuation, 1/mm, after the case's HU conversion)");
    for v in &case.views {
        let (lo, hi) = range(&v.image.data);
        let s = v.camera.source_in_world();
        say!(
            "view {}: {} x {} px of {:?} mm, values {lo} .. {hi}, source at ({:.1}, {:.1}, {:.1}) mm, weight {}{}",
            v.name,
            v.image.width,
            v.image.height,
            v.camera.pixel_spacing_mm(),
            s.x,
            s.y,
            s.z,
            v.weight,
            if v.mask.is_some() { ", masked" } else { "" }
        );
    }
    say!(
        "start: {:?} (case convention); method: {} with {} levels, metric {}",
        case.user_params(&case.start),
        case.options.optimizer.name(),
        case.options.levels,
        case.options.metric
    );
    if let Some(t) = &case.truth {
        say!("truth: {:?}", case.user_params(t));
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

/// A 2D image (DICOM, PNG, TIFF, MetaImage).
fn image_info(path: &Path, name: &str) -> Result<()> {
    // A DICOM file is decoded once, keeping what the file says about it.
    let dicom = if name.ends_with(".dcm") || name.ends_with(".dicom") {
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
    }
    Ok(())
}

/// Run `fluoreg info`.
pub fn run(args: &InfoArgs) -> Result<()> {
    let path = &args.file;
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
    image_info(path, &name)
}
