//! `fluoreg drr`: one DRR of a volume at a pose, written as float TIFF, MHA, NRRD, a 16-bit
//! PNG or a DICOM X-ray with its geometry.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use fluoreg::{
    render, CArm, Camera, DrrValue, HuToMu, Image2, Placement, RendererChoice, VolumeValues,
};
use nalgebra::Matrix3x4;

use crate::method::{parse_text, usage};

/// Arguments of `fluoreg drr`.
#[derive(Args, Debug)]
pub struct DrrArgs {
    /// The volume: NIfTI, MetaImage, NRRD or a DICOM folder.
    #[arg(long)]
    pub volume: PathBuf,
    /// DICOM: which series of the folder.
    #[arg(long)]
    pub series_uid: Option<String>,
    /// The volume's values: hu (converted with --mu-water, --min-hu) or mu (1/mm).
    #[arg(long, default_value_t = VolumeValues::Hu, value_parser = parse_text::<VolumeValues>)]
    pub values: VolumeValues,
    /// Attenuation of water, 1/mm.
    #[arg(long, default_value_t = 0.02)]
    pub mu_water: f64,
    /// HU at or below this are air (plastimatch: -800).
    #[arg(long, allow_hyphen_values = true)]
    pub min_hu: Option<f64>,
    /// C-arm: source to isocentre, mm (ignored with --projection).
    #[arg(long, default_value_t = fluoreg::REFERENCE_SID_MM)]
    pub sid_mm: f64,
    /// C-arm: source to detector, mm.
    #[arg(long, default_value_t = fluoreg::REFERENCE_SDD_MM)]
    pub sdd_mm: f64,
    /// C-arm: primary angle, degrees (0 = AP, 90 = source at the patient's left).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub primary_deg: f64,
    /// C-arm: secondary angle, degrees (toward the head).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub secondary_deg: f64,
    /// A 3x4 projection matrix (world mm to homogeneous pixels), 12 numbers row by row in a
    /// text file, instead of the C-arm.
    #[arg(long)]
    pub projection: Option<PathBuf>,
    /// DICOM's C-arm geometry instead of fluoreg's: SOD,SID,PRIMARY,SECONDARY
    /// (DistanceSourceToPatient and DistanceSourceToDetector in mm; the detector's angles in
    /// degrees, LAO and cranial positive; the image heads-up as a radiograph is viewed; see
    /// docs/carm-geometry.md).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        conflicts_with = "projection"
    )]
    pub positioner: Vec<f64>,
    /// Detector size: W or W,H pixels.
    #[arg(long, value_delimiter = ',', default_value = "256")]
    pub detector_px: Vec<usize>,
    /// Pixel spacing, mm.
    #[arg(long, default_value_t = 1.5)]
    pub pixel_mm: f64,
    /// Pose tx,ty,tz (mm),rx,ry,rz (degrees), R = Rx Ry Rz about the grid centre; the
    /// translation is where the grid centre goes relative to the isocentre (see --ct-frame).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "0,0,0,0,0,0"
    )]
    pub pose: Vec<f64>,
    /// The pose's translation is added to the CT file's own coordinates instead of placing the
    /// grid centre on the isocentre.
    #[arg(long)]
    pub ct_frame: bool,
    /// Renderer: siddon (exact) or trilinear (one sample per voxel slab along each ray).
    #[arg(long, default_value_t = RendererChoice::Siddon, value_parser = parse_text::<RendererChoice>)]
    pub renderer: RendererChoice,
    /// Write detected intensity I0 exp(-L) instead of the line integral L.
    #[arg(long)]
    pub intensity_i0: Option<f32>,
    /// Output: .tif/.tiff (32-bit float), .mha (2D float, with spacing), .nrrd (float, a
    /// one-slice volume placed on the detector in the world frame, for 3D Slicer), .png
    /// (16-bit, windowed to the DRR's range) or .dcm (a DICOM X-ray with the geometry tags;
    /// see --dicom-modality).
    #[arg(long)]
    pub out: PathBuf,
    /// A .dcm output's object: xa (X-Ray Angiographic) or dx (Digital X-Ray).
    #[arg(long, default_value_t = fluoreg_io::XrayModality::Xa, value_parser = parse_text::<fluoreg_io::XrayModality>)]
    pub dicom_modality: fluoreg_io::XrayModality,
    /// A .dcm output's rectangular display shutter LEFT,RIGHT,UPPER,LOWER: the visible
    /// columns and rows, 1-based as DICOM counts them.
    #[arg(long, value_delimiter = ',')]
    pub shutter: Vec<f64>,
    /// Also write an 8-bit windowed preview PNG here.
    #[arg(long)]
    pub preview: Option<PathBuf>,
}

/// Twelve numbers of a text file as a 3x4 matrix.
pub fn read_projection(path: &Path) -> Result<Matrix3x4<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let numbers: Vec<f64> = text
        .split(|c: char| c.is_whitespace() || c == ',' || c == '[' || c == ']' || c == ';')
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| {
            anyhow!(
                "{}: expected 12 numbers (a 3x4 matrix): {e}",
                path.display()
            )
        })?;
    if numbers.len() != 12 {
        bail!(
            "{}: expected 12 numbers (a 3x4 matrix, row by row), got {}",
            path.display(),
            numbers.len()
        );
    }
    Ok(Matrix3x4::from_fn(|r, c| numbers[4 * r + c]))
}

fn camera(args: &DrrArgs) -> Result<Camera> {
    let (w, h) = match args.detector_px[..] {
        [w] => (w, w),
        [w, h] => (w, h),
        _ => return Err(usage("--detector-px: expected W or W,H")),
    };
    if w == 0 || h == 0 {
        return Err(usage(format!(
            "--detector-px: expected at least 1 x 1 pixels, got {w} x {h}"
        )));
    }
    if !args.positioner.is_empty() {
        let [sod, sid, primary, secondary] = args.positioner[..] else {
            return Err(usage(
                "--positioner: expected 4 numbers SOD,SID,PRIMARY,SECONDARY",
            ));
        };
        let positioner = fluoreg::Positioner {
            source_to_isocentre_mm: sod,
            source_to_detector_mm: sid,
            primary_deg: primary,
            secondary_deg: secondary,
            width: w,
            height: h,
            pixel_spacing_mm: [args.pixel_mm, args.pixel_mm],
            orientation: None,
        };
        return positioner
            .camera()
            .map_err(|e| usage(format!("--positioner: {e}")));
    }
    Ok(match &args.projection {
        Some(path) => Camera::from_projection_matrix(
            &read_projection(path)?,
            w,
            h,
            [args.pixel_mm, args.pixel_mm],
        )
        .with_context(|| format!("{}: projection matrix", path.display()))?,
        None => CArm::new(args.sid_mm, args.sdd_mm, w, h, args.pixel_mm)
            .with_angles(args.primary_deg, args.secondary_deg)
            .camera()?,
    })
}

/// A DRR whose pixels see the CT on less than this share gets a warning; `simulate` refuses
/// such a view.
pub(crate) const MIN_COVERAGE: f64 = 0.01;

/// `--intensity-i0` as what the DRR's pixels hold.
fn drr_value(args: &DrrArgs) -> Result<DrrValue> {
    match args.intensity_i0 {
        Some(i0) if i0.is_finite() && i0 > 0.0 => Ok(DrrValue::Intensity { i0 }),
        Some(i0) => Err(usage(format!(
            "--intensity-i0: expected a finite intensity > 0, got {i0}"
        ))),
        None => Ok(DrrValue::LineIntegral),
    }
}

/// The output's format: its extension, lower case, one of those `drr` writes.
fn output_extension(args: &DrrArgs) -> Result<String> {
    let ext = args
        .out
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(
        ext.as_str(),
        "tif" | "tiff" | "mha" | "nrrd" | "png" | "dcm"
    ) {
        return Err(usage(format!(
            "--out {}: expected a .tif, .tiff, .mha, .nrrd, .png or .dcm file name",
            args.out.display()
        )));
    }
    Ok(ext)
}

/// `--shutter`, for a DICOM output only.
fn shutter(args: &DrrArgs, ext: &str) -> Result<Option<fluoreg::Shutter>> {
    match args.shutter[..] {
        [] => Ok(None),
        [left, right, upper, lower] if ext == "dcm" => {
            let s = fluoreg::Shutter::Rectangle {
                left,
                right,
                upper,
                lower,
            };
            s.validate().map_err(|e| usage(format!("--shutter: {e}")))?;
            Ok(Some(s))
        }
        [_, _, _, _] => Err(usage("--shutter: only for a .dcm output")),
        _ => Err(usage("--shutter: expected LEFT,RIGHT,UPPER,LOWER")),
    }
}

/// A rectangular shutter's edges (1-based pixel columns and rows, as DICOM writes them: IS
/// values) inside the image: `1 <= left <= right <= width`, `1 <= upper <= lower <= height`.
fn check_shutter_in_image(
    shutter: Option<&fluoreg::Shutter>,
    width: usize,
    height: usize,
) -> Result<()> {
    if let Some(fluoreg::Shutter::Rectangle {
        left,
        right,
        upper,
        lower,
    }) = shutter
    {
        let inside = |lo: f64, hi: f64, n: usize| lo >= 1.0 && hi <= n as f64;
        if !inside(*left, *right, width) || !inside(*upper, *lower, height) {
            return Err(usage(format!(
                "--shutter {left},{right},{upper},{lower}: expected edges inside the {width} x \
                 {height} px image (1-based: 1 <= LEFT <= RIGHT <= {width}, 1 <= UPPER <= LOWER \
                 <= {height})"
            )));
        }
    }
    Ok(())
}

/// Everything `drr` writes besides the image: made and checked before the volume is read.
struct OutputPlan {
    ext: String,
    camera: Camera,
    /// The geometry as a DICOM positioner, for a .dcm output.
    positioner: Option<fluoreg::Positioner>,
    shutter: Option<fluoreg::Shutter>,
}

/// Check every output setting and make the camera, before anything is read.
fn output_plan(args: &DrrArgs) -> Result<OutputPlan> {
    let ext = output_extension(args)?;
    let shutter = shutter(args, &ext)?;
    if args
        .preview
        .as_ref()
        .is_some_and(|p| fluoreg_io::same_file(p, &args.out))
    {
        return Err(usage(format!(
            "--preview {}: expected another file than --out",
            args.out.display()
        )));
    }
    // An output onto the CT would replace the input it is made from.
    for (flag, out) in [
        ("--out", Some(&args.out)),
        ("--preview", args.preview.as_ref()),
    ] {
        if out.is_some_and(|o| fluoreg_io::same_file(o, &args.volume)) {
            return Err(usage(format!(
                "{flag} {}: expected another file than --volume (it would replace the CT)",
                args.volume.display()
            )));
        }
    }
    if let Some(p) = &args.preview {
        crate::method::png_name("--preview", p)?;
    }
    fluoreg::check_spacing("--pixel-mm", args.pixel_mm).map_err(|e| usage(e.to_string()))?;
    let camera = camera(args)?;
    check_shutter_in_image(shutter.as_ref(), camera.width(), camera.height())?;
    // A DICOM output states the geometry as a positioner: checked before any rendering.
    let positioner = if ext == "dcm" {
        Some(fluoreg::Positioner::from_camera(&camera).map_err(|e| {
            usage(format!(
                "--out {}: this geometry cannot be written as a DICOM X-ray: {e}",
                args.out.display()
            ))
        })?)
    } else {
        None
    };
    Ok(OutputPlan {
        ext,
        camera,
        positioner,
        shutter,
    })
}

/// What a DRR's pixels are, as a target's intensity model: line integrals, or with
/// `--intensity-i0` the transmitted intensity (linear in the beam that arrives: `raw`).
fn intensity_model(value: DrrValue) -> fluoreg::IntensityModel {
    match value {
        DrrValue::LineIntegral => fluoreg::IntensityModel::LineIntegral,
        _ => fluoreg::IntensityModel::Raw,
    }
}

/// Write the DRR in the format its extension names, and the preview if asked for.
fn write_drr(args: &DrrArgs, plan: &OutputPlan, drr: &Image2<f32>, value: DrrValue) -> Result<()> {
    let camera = &plan.camera;
    match plan.ext.as_str() {
        "mha" => fluoreg_io::write_mha_image(&args.out, drr, camera.pixel_spacing_mm())?,
        "nrrd" => fluoreg_io::write_nrrd_detector_image(
            &args.out,
            drr,
            &fluoreg_io::DetectorPlacement::of(camera),
        )?,
        "png" => {
            let (lo, hi) = crate::info::range(&drr.data);
            // Line integrals are windowed to their range (an affine map keeps the model);
            // intensities keep their zero, which the log of the `raw` model needs.
            let lo = match value {
                DrrValue::LineIntegral => lo,
                _ => 0.0,
            };
            fluoreg_io::write_png16(&args.out, drr, (lo, hi), Some(intensity_model(value)))?
        }
        "dcm" => fluoreg_io::write_xray_dicom(
            &args.out,
            drr,
            plan.positioner.as_ref().expect("made for .dcm"),
            args.dicom_modality,
            plan.shutter.as_ref(),
            intensity_model(value),
        )?,
        _ => fluoreg_io::write_tiff_f32(&args.out, drr, Some(intensity_model(value)))?,
    }
    if let Some(p) = &args.preview {
        fluoreg_io::write_preview_png(p, drr)?;
    }
    Ok(())
}

/// Run `fluoreg drr`.
pub fn run(args: &DrrArgs) -> Result<()> {
    let user_pose = crate::method::pose_flag("--pose", &args.pose)?;
    // Every value is checked before the volume is read.
    let hu_to_mu = HuToMu::new(args.mu_water, args.min_hu).map_err(|e| usage(e.to_string()))?;
    let value = drr_value(args)?;
    let plan = output_plan(args)?;
    let hu = fluoreg_io::read_volume(&args.volume, args.series_uid.as_deref())?;
    let mu = args.values.to_mu(hu, &hu_to_mu);
    let pose = Placement::new(&mu.grid, !args.ct_frame).pose(user_pose);
    fluoreg::check_source_outside_ct(&mu.grid, &plan.camera, &pose.world_from_ct(), "--pose")
        .map_err(|e| usage(e.to_string()))?;
    let coverage = fluoreg::ct_coverage(&mu.grid, &plan.camera, &pose.world_from_ct());
    if coverage < MIN_COVERAGE {
        tell!(
            "warning: at --pose {:?} (mm, degrees) the CT is in view of {:.1} % of the pixels: \
             the DRR shows {} of it (check the pose's units and frame)",
            user_pose,
            100.0 * coverage,
            if coverage == 0.0 { "nothing" } else { "little" }
        );
    }
    let renderer = args.renderer.build(&mu, None)?;
    drop(mu);
    let started = std::time::Instant::now();
    let drr = render(
        renderer.as_ref(),
        &plan.camera,
        &pose.world_from_ct(),
        value,
    );
    let ms = started.elapsed().as_secs_f64() * 1e3;
    if let Some(i) = drr.data.iter().position(|v| !v.is_finite()) {
        bail!(
            "{}: the DRR's pixel ({}, {}) is {}: the volume's values are too large for a line \
             integral in 32-bit floats (check --values and the file's scaling); nothing written",
            args.volume.display(),
            i % drr.width,
            i / drr.width,
            drr.data[i]
        );
    }
    write_drr(args, &plan, &drr, value)?;
    let (lo, hi) = crate::info::range(&drr.data);
    say!(
        "wrote {} ({} x {} px of {} mm, values {lo:.4} .. {hi:.4}, rendered in {ms:.1} ms)",
        args.out.display(),
        drr.width,
        drr.height,
        args.pixel_mm
    );
    Ok(())
}
