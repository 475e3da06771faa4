//! `fluoreg simulate`: realistic radiographs of a CT (`fluoreg::simulate`), written as images
//! with a case file that holds the true pose; and the simulator's flags, shared with
//! `fluoreg experiment --targets realistic`.

use std::path::{Path, PathBuf};

use anyhow::{bail, Result};
use clap::Args;
use fluoreg::find_exclusions;
use fluoreg::IntensityModel;
use fluoreg::{CArm, HuToMu, Image2, Placement};
use fluoreg::{DisplayLut, XraySettings};
use rand::SeedableRng;

use crate::method::{parse_text, pose_flag, usage};

fn defaults() -> XraySettings {
    XraySettings::default()
}

/// The simulator's settings as flags (defaults: `fluoreg::XraySettings`).
#[derive(Args, Debug, Clone)]
pub struct XrayArgs {
    /// Tube peak voltage, kV (40..150).
    #[arg(long, default_value_t = defaults().kvp)]
    pub kvp: f64,
    /// Aluminium filtration, mm.
    #[arg(long, default_value_t = defaults().filtration_mm_al)]
    pub filtration_mm_al: f64,
    /// Scatter-to-primary ratio over the patient.
    #[arg(long, default_value_t = defaults().scatter_to_primary)]
    pub scatter_to_primary: f64,
    /// Width (sigma) of the scatter kernel at the detector, mm.
    #[arg(long, default_value_t = defaults().scatter_sigma_mm)]
    pub scatter_sigma_mm: f64,
    /// Open-beam photons per pixel (the dose; quantum noise follows).
    #[arg(long, default_value_t = defaults().photons_per_pixel)]
    pub photons_per_pixel: f64,
    /// Detector blur (sigma), pixels.
    #[arg(long, default_value_t = defaults().blur_sigma_px)]
    pub detector_blur_px: f64,
    /// Unsharp-mask strength of the vendor's processing (0: none).
    #[arg(long, default_value_t = defaults().unsharp_strength)]
    pub unsharp_strength: f64,
    /// Unsharp-mask width (sigma), mm at the detector.
    #[arg(long, default_value_t = defaults().unsharp_sigma_mm)]
    pub unsharp_sigma_mm: f64,
    /// Display LUT: linear, sigmoid or gamma.
    #[arg(long, default_value_t = defaults().lut, value_parser = parse_text::<DisplayLut>)]
    pub display_lut: DisplayLut,
    /// Collimated border, fraction of each side (0..0.4).
    #[arg(long, default_value_t = defaults().collimation)]
    pub collimation: f64,
    /// No burned-in marker.
    #[arg(long)]
    pub no_marker: bool,
    /// What the images hold: processed (display-ready), raw (detector counts) or
    /// line-integral (the log).
    #[arg(long, default_value_t = defaults().output, value_parser = parse_text::<IntensityModel>)]
    pub xray_output: IntensityModel,
}

impl XrayArgs {
    /// The settings, checked (a bad value is a usage error naming its field).
    pub fn settings(&self) -> Result<XraySettings> {
        let s = self.unchecked();
        s.validate().map_err(|e| match &e {
            // The library names the setting; the user typed its flag.
            fluoreg::Error::InvalidValue { field, .. } => {
                let flag = match field.as_str() {
                    "blur_sigma_px" => "detector-blur-px".to_string(),
                    other => other.replace('_', "-"),
                };
                usage(format!("--{flag}: {e}"))
            }
            _ => usage(e.to_string()),
        })?;
        Ok(s)
    }

    /// The settings as given.
    pub fn unchecked(&self) -> XraySettings {
        XraySettings {
            kvp: self.kvp,
            filtration_mm_al: self.filtration_mm_al,
            scatter_to_primary: self.scatter_to_primary,
            scatter_sigma_mm: self.scatter_sigma_mm,
            photons_per_pixel: self.photons_per_pixel,
            blur_sigma_px: self.detector_blur_px,
            unsharp_strength: self.unsharp_strength,
            unsharp_sigma_mm: self.unsharp_sigma_mm,
            lut: self.display_lut,
            collimation: self.collimation,
            marker: !self.no_marker,
            output: self.xray_output,
            ..XraySettings::default()
        }
    }
}

/// Arguments of `fluoreg simulate`.
#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// The CT (NIfTI, MetaImage, NRRD or a DICOM folder; HU) [default: the built-in phantom].
    #[arg(long)]
    pub volume: Option<PathBuf>,
    /// Attenuation of water at the CT's effective energy, 1/mm.
    #[arg(long, default_value_t = 0.02)]
    pub mu_water: f64,
    /// The views, NAME:PRIMARY:SECONDARY (C-arm angles in degrees, as the case file's
    /// `carm`: primary 0 = AP, 90 = source at the patient's left; secondary toward the head).
    #[arg(long, value_delimiter = ',', default_value = "ap:0:0,lateral:90:0")]
    pub views: Vec<String>,
    /// Source to isocentre, mm.
    #[arg(long, default_value_t = fluoreg::REFERENCE_SID_MM)]
    pub sid_mm: f64,
    /// Source to detector, mm.
    #[arg(long, default_value_t = fluoreg::REFERENCE_SDD_MM)]
    pub sdd_mm: f64,
    /// Detector pixels per side.
    #[arg(long, default_value_t = 256)]
    pub detector_px: usize,
    /// Detector pixel size, mm.
    #[arg(long, default_value_t = 1.5)]
    pub pixel_mm: f64,
    /// The true pose TX,TY,TZ,RX,RY,RZ (mm, degrees; the grid centre at the isocentre plus
    /// the translation), written as the case's [truth].
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "0,0,0,0,0,0"
    )]
    pub pose: Vec<f64>,
    /// Where the case's registration starts, TX,TY,TZ,RX,RY,RZ.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        default_value = "0,0,0,0,0,0"
    )]
    pub start: Vec<f64>,
    /// Seed of the quantum noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder: VIEW.png (16-bit; a float VIEW.tif for line integrals), VIEW_mask.png
    /// (what the pixels show to exclude) and case.toml.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write each view as a DICOM XA file (VIEW.dcm) with its geometry, its intensity
    /// model (PixelIntensityRelationship) and its collimation as a shutter.
    #[arg(long)]
    pub dicom: bool,
    /// A known motion: writes a sequence per view (OUT/VIEW/frame_NNNN.png, a float .tif
    /// for line integrals) with each frame's true pose in OUT/truth.jsonl, instead of single
    /// images. Parts, comma-separated, each added to `--pose` (world mm):
    /// `breathing:PP_MM:PERIOD_S[:IRREGULARITY[:DX:DY:DZ]]` (along the world direction
    /// DX,DY,DZ, by default its z, the CT's superior axis at rotation 0; cycle lengths and
    /// depths vary by up to IRREGULARITY, a fraction, seeded by --seed), `drift:VX:VY:VZ` (mm/s), `jump:T_S:DX:DY:DZ` (a sudden shift at T_S
    /// seconds). E.g. `breathing:15:4:0.25,drift:1.5:0:0`.
    #[arg(long, allow_hyphen_values = true)]
    pub motion: Option<String>,
    /// Frames of a `--motion` sequence.
    #[arg(long, default_value_t = 45)]
    pub frames: usize,
    /// Frame rate of a `--motion` sequence, frames per second.
    #[arg(long, default_value_t = 15.0)]
    pub fps: f64,
    /// Write DRRs (line integrals, trilinear) with uniform noise of this fraction of each
    /// DRR's range instead of simulated radiographs (the simulator's flags then do nothing).
    #[arg(long)]
    pub drr_noise: Option<f64>,
    /// The simulator.
    #[command(flatten)]
    pub xray: XrayArgs,
}

/// `--motion`'s text as the library's motion (seeded by `seed`).
pub fn parse_motion(text: &str, seed: u64) -> Result<fluoreg::SequenceMotion> {
    let mut motion = fluoreg::SequenceMotion {
        seed,
        ..fluoreg::SequenceMotion::default()
    };
    for part in text.split(',').filter(|p| !p.trim().is_empty()) {
        let fields: Vec<&str> = part.trim().split(':').collect();
        let numbers: Vec<f64> = fields[1..]
            .iter()
            .map(|f| f.trim().parse::<f64>())
            .collect::<std::result::Result<_, _>>()
            .map_err(|_| {
                usage(format!(
                    "--motion {part:?}: expected numbers after the kind"
                ))
            })?;
        match (fields[0], numbers.as_slice()) {
            ("breathing", &[pp, period])
            | ("breathing", &[pp, period, _])
            | ("breathing", &[pp, period, _, _, _, _]) => {
                let direction = match numbers.get(3..6) {
                    Some(&[x, y, z]) => [x, y, z],
                    _ => [0.0, 0.0, 1.0],
                };
                motion.breathing = Some(fluoreg::BreathingMotion {
                    peak_to_peak_mm: pp,
                    period_s: period,
                    irregularity: numbers.get(2).copied().unwrap_or(0.0),
                    direction,
                });
            }
            ("drift", &[x, y, z]) => motion.drift_mm_per_s = [x, y, z],
            ("jump", &[t, x, y, z]) => motion.jumps.push((t, [x, y, z])),
            _ => {
                return Err(usage(format!(
                "--motion {part:?}: expected breathing:PP_MM:PERIOD_S[:IRREGULARITY[:DX:DY:DZ]], \
                     drift:VX:VY:VZ or jump:T_S:DX:DY:DZ"
            )))
            }
        }
    }
    motion
        .validate()
        .map_err(|e| usage(format!("--motion: {e}")))?;
    Ok(motion)
}

/// One view of `--views`: its name and the C-arm's angles, degrees.
pub struct ViewAngles {
    pub name: String,
    pub primary_deg: f64,
    pub secondary_deg: f64,
}

/// A view written: its angles and the files of its image and mask.
pub struct WrittenView {
    /// The view's name and angles.
    pub angles: ViewAngles,
    /// Its image, or its sequence's folder.
    pub image: PathBuf,
    /// The mask of what its pixels show to exclude (a sequence's: its first frame's).
    pub mask: Option<PathBuf>,
}

/// One `NAME:PRIMARY:SECONDARY`.
fn parse_view(text: &str) -> Result<ViewAngles> {
    let parts: Vec<&str> = text.split(':').collect();
    let bad = || usage(format!("--views {text:?}: expected NAME:PRIMARY:SECONDARY"));
    let [name, p, s] = parts.as_slice() else {
        return Err(bad());
    };
    let (p, s): (f64, f64) = (p.parse().map_err(|_| bad())?, s.parse().map_err(|_| bad())?);
    let plain = !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !plain || !p.is_finite() || !s.is_finite() {
        return Err(bad());
    }
    Ok(ViewAngles {
        name: name.to_string(),
        primary_deg: p,
        secondary_deg: s,
    })
}

/// The CT to simulate: `--volume` (HU, converted with `--mu-water`), else the built-in
/// phantom, which is also written into the output folder for the case file to name.
/// The camera of a view (the flags' C-arm at its angles).
fn view_camera(args: &SimulateArgs, angles: &ViewAngles) -> Result<fluoreg::Camera> {
    Ok(CArm::new(
        args.sid_mm,
        args.sdd_mm,
        args.detector_px,
        args.detector_px,
        args.pixel_mm,
    )
    .with_angles(angles.primary_deg, angles.secondary_deg)
    .camera()?)
}

/// Every view at the true pose has its source outside the CT and sees the CT on at least
/// [`crate::drr::MIN_COVERAGE`] of its pixels: a case simulated elsewhere could not register.
/// Checked before anything is written.
fn check_views_see_ct(
    args: &SimulateArgs,
    volume: &fluoreg::Volume<f32>,
    views: &[ViewAngles],
    truth: [f64; 6],
) -> Result<()> {
    let world_from_ct = Placement::new(&volume.grid, true)
        .pose(truth)
        .world_from_ct();
    for view in views {
        let camera = view_camera(args, view)?;
        fluoreg::check_source_outside_ct(&volume.grid, &camera, &world_from_ct, "--pose")
            .map_err(|e| usage(e.to_string()))?;
        let coverage = fluoreg::ct_coverage(&volume.grid, &camera, &world_from_ct);
        if coverage < crate::drr::MIN_COVERAGE {
            return Err(usage(format!(
                "--pose: view {} sees the CT on {:.1} % of its pixels at this pose: a case \
                 simulated there could not register (check the pose's units, mm, and frame); \
                 nothing written",
                view.name,
                100.0 * coverage
            )));
        }
    }
    Ok(())
}

/// The CT (or the phantom) in attenuation, checked against the views at the true pose.
pub fn simulated_volume(
    args: &SimulateArgs,
    views: &[ViewAngles],
    truth: [f64; 6],
) -> Result<fluoreg::Volume<f32>> {
    let volume = match &args.volume {
        None => fluoreg::head_phantom(&fluoreg::PhantomOptions {
            seed: 0,
            dims: [128; 3],
            voxel_mm: 1.5,
        })?,
        Some(path) => {
            let hu = fluoreg_io::read_volume(path, None)?;
            HuToMu::new(args.mu_water, None)?.apply(&hu)
        }
    };
    check_views_see_ct(args, &volume, views, truth)?;
    Ok(volume)
}

/// The built-in phantom into the output folder, when it is the CT (a case needs its file).
fn write_phantom(args: &SimulateArgs, volume: &fluoreg::Volume<f32>) -> Result<()> {
    if args.volume.is_none() {
        let path = args.out.join("phantom.nii");
        fluoreg_io::write_nifti(&path, volume)?;
        say!("wrote the built-in phantom as {}", path.display());
    }
    Ok(())
}

/// Simulate one view and write its image (and DICOM file, with `--dicom`) and the mask of
/// what its pixels show to exclude.
fn simulate_view(
    args: &SimulateArgs,
    (imager, model): (&crate::simulate_sequence::Imager, IntensityModel),
    world_from_ct: &nalgebra::Isometry3<f64>,
    angles: ViewAngles,
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Result<WrittenView> {
    crate::signals::check()?;
    let name = &angles.name;
    let camera = view_camera(args, &angles)?;
    let started = std::time::Instant::now();
    let (x, field) = imager.image_and_field(&camera, world_from_ct, rng);
    let simulated_s = started.elapsed().as_secs_f64();
    let image = write_image(&args.out, name, &x, model)?;
    if args.dicom {
        let dcm = args.out.join(format!("{name}.dcm"));
        let positioner = fluoreg::Positioner::from_camera(&camera)?;
        fluoreg_io::write_xray_dicom(
            &dcm,
            &x,
            &positioner,
            fluoreg_io::XrayModality::Xa,
            field.as_ref().and_then(collimation_shutter).as_ref(),
            model,
        )?;
        say!("view {name}: {}", dcm.display());
    }
    if field.is_none() {
        say!(
            "view {name}: {} ({model}, rendered in {simulated_s:.2} s)",
            image.display()
        );
        return Ok(WrittenView {
            angles,
            image,
            mask: None,
        });
    }
    let found = find_exclusions(&x);
    let mask = args.out.join(format!("{name}_mask.png"));
    let pixels = found
        .mask
        .data
        .iter()
        .map(|&b| if b { 255 } else { 0 })
        .collect();
    fluoreg_io::write_png_gray(
        &mask,
        &Image2::new(found.mask.width, found.mask.height, pixels)?,
    )?;
    say!(
        "view {name}: {} ({}, simulated in {simulated_s:.2} s), mask {} ({} border lines, \
         {} marker(s) found)",
        image.display(),
        model,
        mask.display(),
        found.border_lines.iter().sum::<usize>(),
        found.markers
    );
    Ok(WrittenView {
        angles,
        image,
        mask: Some(mask),
    })
}

/// Run `fluoreg simulate`.
pub fn run(args: &SimulateArgs) -> Result<()> {
    let settings = args.xray.settings()?;
    let truth = pose_flag("--pose", &args.pose)?;
    let start = pose_flag("--start", &args.start)?;
    let views: Vec<ViewAngles> = args
        .views
        .iter()
        .map(|v| parse_view(v))
        .collect::<Result<_>>()?;
    if views.is_empty() {
        return Err(usage("--views: expected at least one"));
    }
    // The names name the files: two views of one name would write one over the other.
    fluoreg::check_view_names(views.iter().map(|v| v.name.as_str()))
        .map_err(|e| usage(format!("--views: {e}")))?;
    fluoreg::check_spacing("--pixel-mm", args.pixel_mm).map_err(|e| usage(e.to_string()))?;
    if args.detector_px == 0 {
        return Err(usage(
            "--detector-px: expected at least 1 pixel per side, got 0",
        ));
    }
    fluoreg::Limits::current()
        .image("--detector-px", &[args.detector_px; 2], 4)
        .map_err(|e| usage(e.to_string()))?;
    if let Some(noise) = args.drr_noise {
        if !(noise.is_finite() && (0.0..=1.0).contains(&noise)) {
            return Err(usage(format!(
                "--drr-noise: expected a fraction in [0, 1], got {noise}"
            )));
        }
    }
    if let Some(text) = &args.motion {
        let motion = parse_motion(text, args.seed)?;
        if args.frames == 0 || args.frames > 100_000 {
            return Err(usage(format!(
                "--frames: expected 1 to 100000, got {}",
                args.frames
            )));
        }
        if !(args.fps.is_finite() && args.fps > 0.0 && args.fps <= 1000.0) {
            return Err(usage(format!(
                "--fps: expected (0, 1000] frames per second, got {}",
                args.fps
            )));
        }
        let volume = simulated_volume(args, &views, truth)?;
        let set = crate::outputs::begin(&args.out, "simulate")?;
        let written = write_phantom(args, &volume).and_then(|()| {
            crate::simulate_sequence::run(args, &settings, &volume, &views, &motion, truth, start)
        });
        return crate::outputs::finish(set, written);
    }
    let volume = simulated_volume(args, &views, truth)?;
    let set = crate::outputs::begin(&args.out, "simulate")?;
    let written = write_phantom(args, &volume)
        .and_then(|()| simulate_views(args, &settings, &volume, views, (truth, start)));
    crate::outputs::finish(set, written)
}

/// The single-image views and their case file (staged in the output set).
fn simulate_views(
    args: &SimulateArgs,
    settings: &XraySettings,
    volume: &fluoreg::Volume<f32>,
    views: Vec<ViewAngles>,
    (truth, start): ([f64; 6], [f64; 6]),
) -> Result<()> {
    let (imager, model) = crate::simulate_sequence::Imager::new(args, settings, volume)?;
    let pose = Placement::new(&volume.grid, true).pose(truth);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let written = views
        .into_iter()
        .map(|angles| {
            let world_from_ct = pose.world_from_ct();
            simulate_view(args, (&imager, model), &world_from_ct, angles, &mut rng)
        })
        .collect::<Result<Vec<_>>>()?;
    let case = args.out.join("case.toml");
    let text = case_text(args, settings, &written, truth, start, model, None);
    fluoreg_io::atomic_write(&case, |w| std::io::Write::write_all(w, text.as_bytes()))?;
    say!(
        "wrote {}; register it with `fluoreg register {}`",
        case.display(),
        case.display()
    );
    Ok(())
}

/// The rectangle of pixels a field mask keeps, as a DICOM shutter (1-based), when it keeps
/// any.
fn collimation_shutter(field: &Image2<bool>) -> Option<fluoreg::Shutter> {
    let (w, h) = (field.width, field.height);
    let kept: Vec<(usize, usize)> = (0..w * h)
        .filter(|&n| field.data[n])
        .map(|n| (n % w, n / w))
        .collect();
    let (x0, x1) = (
        kept.iter().map(|p| p.0).min()?,
        kept.iter().map(|p| p.0).max()?,
    );
    let (y0, y1) = (
        kept.iter().map(|p| p.1).min()?,
        kept.iter().map(|p| p.1).max()?,
    );
    Some(fluoreg::Shutter::Rectangle {
        left: (x0 + 1) as f64,
        right: (x1 + 1) as f64,
        upper: (y0 + 1) as f64,
        lower: (y1 + 1) as f64,
    })
}

/// Write one image: 16-bit PNG of the values themselves (processed: 0..65535; raw: counts,
/// refused above 65535), a float TIFF for line integrals.
pub fn write_image(
    dir: &Path,
    name: &str,
    image: &Image2<f32>,
    model: IntensityModel,
) -> Result<PathBuf> {
    if model == IntensityModel::LineIntegral {
        let path = dir.join(format!("{name}.tif"));
        fluoreg_io::write_tiff_f32(&path, image, Some(model))?;
        return Ok(path);
    }
    let max = image.data.iter().copied().fold(0.0f32, f32::max);
    if max > 65535.0 {
        bail!(
            "view {name}: {max:.0} counts do not fit a 16-bit PNG; lower --photons-per-pixel \
             (at most 65535 counts per pixel) or write --xray-output line-integral"
        );
    }
    let path = dir.join(format!("{name}.png"));
    fluoreg_io::write_png16(&path, image, (0.0, 65535.0), Some(model))?;
    Ok(path)
}

/// The case file: the views (C-arm geometry, image or sequence, mask, intensity model), the
/// truth, the start and the simulator's settings as a comment; with `sequence` (the frame
/// rate) the views are sequences, timed and with their truth in `[sequence]`.
pub fn case_text(
    args: &SimulateArgs,
    settings: &XraySettings,
    views: &[WrittenView],
    truth: [f64; 6],
    start: [f64; 6],
    intensity: IntensityModel,
    sequence: Option<f64>,
) -> String {
    let file = |p: &Path| {
        serde_json::to_string(
            &p.file_name()
                .map_or_else(String::new, |f| f.to_string_lossy().into_owned()),
        )
        .expect("a string serialises")
    };
    let mut t = String::from(
        "# Written by `fluoreg simulate`: realistic radiographs of the CT at [truth].\n",
    );
    if args.drr_noise.is_none() {
        t.push_str(&format!(
            "# simulator: {}\n",
            serde_json::to_string(settings).unwrap_or_default()
        ));
    } else {
        t.push_str(&format!(
            "# DRRs (trilinear line integrals) with uniform noise of {} of their range\n",
            args.drr_noise.unwrap_or_default()
        ));
    }
    t.push_str("\n[volume]\n");
    match &args.volume {
        Some(p) => {
            let abs = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
            t.push_str(&format!(
                "path = {}\nvalues = \"hu\"\nmu_water = {:?}\n",
                serde_json::to_string(&abs.to_string_lossy()).expect("a string serialises"),
                args.mu_water
            ));
        }
        None => t.push_str(
            "path = \"phantom.nii\"          # the built-in phantom, mu in 1/mm\nvalues = \"mu\"\n",
        ),
    }
    let key = if sequence.is_some() {
        "sequence"
    } else {
        "image"
    };
    for view in views {
        let (name, image) = (&view.angles.name, &view.image);
        let (primary, secondary) = (view.angles.primary_deg, view.angles.secondary_deg);
        let mask = view
            .mask
            .as_ref()
            .map_or_else(String::new, |m| format!("mask = {}\n", file(m)));
        t.push_str(&format!(
            "\n[[view]]\nname = {}\n{key} = {}\n{mask}intensity = \"{}\"\npixel_spacing_mm = [{:?}, {:?}]\n\
             carm = {{ sid_mm = {:?}, sdd_mm = {:?}, primary_deg = {:?}, secondary_deg = {:?} }}\n",
            serde_json::to_string(name).expect("a string serialises"),
            file(image),
            intensity,
            args.pixel_mm,
            args.pixel_mm,
            args.sid_mm,
            args.sdd_mm,
            primary,
            secondary
        ));
    }
    for (section, p) in [("start", start), ("truth", truth)] {
        t.push_str(&format!(
            "\n[{section}]\ntranslation_mm = [{:?}, {:?}, {:?}]\nrotation_deg = [{:?}, {:?}, {:?}]\n",
            p[0], p[1], p[2], p[3], p[4], p[5]
        ));
    }
    if let Some(fps) = sequence {
        t.push_str(&format!(
            "\n# Frame k of every view is taken at k / fps s; truth.jsonl holds each frame's pose.\n\
             [sequence]\nfps = {fps:?}\ntruth = \"truth.jsonl\"\n"
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn motion_text_reads_every_part_and_refuses_the_rest() {
        let m = parse_motion("breathing:15:4:0.25:1:0:0,drift:1.5:0:0,jump:2:20:0:0", 3).unwrap();
        let b = m.breathing.unwrap();
        assert_eq!(
            (b.peak_to_peak_mm, b.period_s, b.irregularity),
            (15.0, 4.0, 0.25)
        );
        assert_eq!(b.direction, [1.0, 0.0, 0.0]);
        assert_eq!(m.drift_mm_per_s, [1.5, 0.0, 0.0]);
        assert_eq!(m.jumps, vec![(2.0, [20.0, 0.0, 0.0])]);
        assert_eq!(
            parse_motion("breathing:10:3", 1)
                .unwrap()
                .breathing
                .unwrap()
                .direction,
            [0.0, 0.0, 1.0]
        );
        for bad in [
            "breathing:10",
            "drift:1:2",
            "wobble:1:2:3",
            "breathing:10:0",
            "jump:x:1:2:3",
            "breathing:10:3:2",
        ] {
            assert!(parse_motion(bad, 1).is_err(), "{bad}");
        }
    }
}
