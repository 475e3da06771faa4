//! `fluoreg case new`: a complete case file from a CT and DICOM X-rays, the geometry and the
//! masks read from the headers (and, for the masks, the pixels).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use fluoreg::{HuToMu, Image2, PatientOrientation, Placement, RegistrationOptions, View};
use fluoreg_io::xray_header::{read_xray_header, GeometryOverrides, XrayHeader};

use crate::method::usage;

/// `fluoreg case ...`.
#[derive(Subcommand, Debug)]
pub enum CaseCommand {
    /// Write a case file from a CT and DICOM X-rays (XA, RF, DX, CR): each view's C-arm
    /// geometry from its header, its mask from the shutters, the collimator and what the
    /// pixels show (collimated borders, burned-in markers), the start pose given or the
    /// identity. `fluoreg register` runs the file unchanged.
    New(CaseNewArgs),
}

/// Arguments of `fluoreg case new`.
#[derive(Args, Debug)]
pub struct CaseNewArgs {
    /// The CT: NIfTI, MetaImage, NRRD or a DICOM folder (its values Hounsfield units).
    #[arg(long)]
    pub volume: PathBuf,
    /// DICOM folder: which series.
    #[arg(long)]
    pub series_uid: Option<String>,
    /// An X-ray, one view each (repeatable): a DICOM XA, RF, DX or CR file.
    #[arg(long = "xray", required = true)]
    pub xrays: Vec<PathBuf>,
    /// Multi-frame X-rays: which frame (0-based), its own angles where the file has them.
    #[arg(long, default_value_t = 0)]
    pub frame: u32,
    /// Write each X-ray as its view's `sequence` (every frame of a cine, for `fluoreg track`;
    /// docs/tracking.md) instead of one frame: the geometry and the mask are frame --frame's,
    /// and `[sequence] fps` comes from FrameTime (0018,1063) when every file states one.
    #[arg(long)]
    pub sequence: bool,
    /// The start pose tx,ty,tz (mm),rx,ry,rz (degrees) in the case convention (the CT's grid
    /// centre on the isocentre at zero), or `global` (no start pose: the case's `[start]` says
    /// `search = "global"` over the default region; edit `[start.region]` to narrow it).
    #[arg(long, allow_hyphen_values = true, default_value = "0,0,0,0,0,0")]
    pub start: String,
    /// DistanceSourceToPatient (source to isocentre), mm, for every X-ray (replaces the file's).
    #[arg(long)]
    pub source_to_patient_mm: Option<f64>,
    /// DistanceSourceToDetector, mm, for every X-ray (replaces the file's).
    #[arg(long)]
    pub source_to_detector_mm: Option<f64>,
    /// PositionerPrimaryAngle, degrees, LAO positive (the detector's side), for every X-ray.
    #[arg(long, allow_hyphen_values = true)]
    pub primary_deg: Option<f64>,
    /// PositionerSecondaryAngle, degrees, cranial positive, for every X-ray.
    #[arg(long, allow_hyphen_values = true)]
    pub secondary_deg: Option<f64>,
    /// Pixel spacing at the detector, mm: S or S_COLUMNS,S_ROWS, for every X-ray.
    #[arg(long, value_delimiter = ',')]
    pub pixel_mm: Vec<f64>,
    /// PatientOrientation ROW,COLUMN (letters L R A P H F, e.g. L,F), for every X-ray.
    #[arg(long)]
    pub patient_orientation: Option<String>,
    /// A mask per X-ray in --xray order (non-zero pixels used) instead of the header's and
    /// the pixels' (repeatable).
    #[arg(long = "mask")]
    pub masks: Vec<PathBuf>,
    /// Mask only the shutters and the collimator, not the borders and markers found in the
    /// pixels.
    #[arg(long)]
    pub no_auto_mask: bool,
    /// The case file to write (.toml); masks go beside it as CASE_VIEW_mask.png.
    #[arg(long)]
    pub out: PathBuf,
}

/// Run `fluoreg case ...`.
pub fn run(command: &CaseCommand) -> Result<()> {
    match command {
        CaseCommand::New(args) => new_case(args),
    }
}

/// The overrides from the flags, checked.
fn overrides(args: &CaseNewArgs) -> Result<GeometryOverrides> {
    let pixel_spacing_mm = match args.pixel_mm[..] {
        [] => None,
        [s] => Some([s, s]),
        [a, b] => Some([a, b]),
        _ => return Err(usage("--pixel-mm: expected S or S_COLUMNS,S_ROWS")),
    };
    if let Some(s) = pixel_spacing_mm {
        for v in s {
            fluoreg::check_spacing("--pixel-mm", v).map_err(|e| usage(e.to_string()))?;
        }
    }
    let patient_orientation = match &args.patient_orientation {
        None => None,
        Some(text) => {
            let (r, c) = text
                .split_once(',')
                .ok_or_else(|| usage("--patient-orientation: expected ROW,COLUMN, e.g. L,F"))?;
            Some(
                PatientOrientation::new(r, c)
                    .map_err(|e| usage(format!("--patient-orientation: {e}")))?,
            )
        }
    };
    for (flag, v) in [
        ("--source-to-patient-mm", args.source_to_patient_mm),
        ("--source-to-detector-mm", args.source_to_detector_mm),
        ("--primary-deg", args.primary_deg),
        ("--secondary-deg", args.secondary_deg),
    ] {
        if v.is_some_and(|v| !v.is_finite()) {
            return Err(usage(format!("{flag}: expected a finite number")));
        }
    }
    check_geometry_flags(args)?;
    Ok(GeometryOverrides {
        source_to_patient_mm: args.source_to_patient_mm,
        source_to_detector_mm: args.source_to_detector_mm,
        primary_deg: args.primary_deg,
        secondary_deg: args.secondary_deg,
        pixel_spacing_mm,
        patient_orientation,
    })
}

/// The geometry flags against the ranges a positioner takes ([`fluoreg::Positioner::validate`]),
/// so that a value the user typed is refused as a flag, not as the file's.
fn check_geometry_flags(args: &CaseNewArgs) -> Result<()> {
    use fluoreg::Positioner;
    let out_of = |flag: &str, expected: String, v: f64| {
        Err(usage(format!("{flag}: expected {expected}, got {v:?}")))
    };
    for (flag, v) in [
        ("--source-to-patient-mm", args.source_to_patient_mm),
        ("--source-to-detector-mm", args.source_to_detector_mm),
    ] {
        if let Some(v) = v.filter(|&v| v <= 0.0) {
            return out_of(flag, "a distance > 0 mm".into(), v);
        }
    }
    if let (Some(sod), Some(sid)) = (args.source_to_patient_mm, args.source_to_detector_mm) {
        if sid <= sod {
            return out_of(
                "--source-to-detector-mm",
                format!("more than --source-to-patient-mm ({sod} mm)"),
                sid,
            );
        }
    }
    for (flag, v, range) in [
        (
            "--primary-deg",
            args.primary_deg,
            Positioner::PRIMARY_RANGE_DEG,
        ),
        (
            "--secondary-deg",
            args.secondary_deg,
            Positioner::SECONDARY_RANGE_DEG,
        ),
    ] {
        if let Some(v) = v.filter(|v| !range.contains(v)) {
            let expected = format!("an angle in {}..={} degrees", range.start(), range.end());
            return out_of(flag, expected, v);
        }
    }
    Ok(())
}

/// One view as `case new` will write it.
struct NewView {
    name: String,
    image: PathBuf,
    header: XrayHeader,
    positioner: fluoreg::Positioner,
    notes: Vec<String>,
    view: View,
    /// The mask to write, when some pixel is masked and no user mask was given.
    mask_to_write: Option<Image2<bool>>,
    user_mask: Option<PathBuf>,
}

/// A name for a view from its file: the stem's plain characters, unique among the others.
fn view_name(path: &Path, taken: &[String]) -> String {
    let stem = path
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut base: String = stem
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .take(48)
        .collect();
    if base.is_empty() {
        base = "view".into();
    }
    let mut name = base.clone();
    let mut k = 2;
    while taken.contains(&name) {
        name = format!("{base}_{k}");
        k += 1;
    }
    name
}

/// Read, derive and check one X-ray's view.
fn prepare_view(
    args: &CaseNewArgs,
    k: usize,
    overrides: &GeometryOverrides,
    taken: &[String],
) -> Result<NewView> {
    let path = &args.xrays[k];
    let header = read_xray_header(path)?;
    let (positioner, notes) = header.positioner(args.frame, overrides).map_err(|e| {
        let e = anyhow::Error::from(e);
        if e.to_string().contains("(supply ") {
            // The values are named as the case file's keys; say which flag gives each.
            e.context(
                "a value the header lacks (or states implausibly) is given by its flag: \
                 source_to_patient_mm --source-to-patient-mm, source_to_detector_mm \
                 --source-to-detector-mm, primary_deg --primary-deg, secondary_deg \
                 --secondary-deg, pixel_spacing_mm --pixel-mm, patient_orientation \
                 --patient-orientation",
            )
        } else {
            e
        }
    })?;
    let camera = positioner
        .camera()
        .with_context(|| format!("{}: geometry", path.display()))?;
    let image = fluoreg_io::read_image(path, args.frame)?.image;
    let name = view_name(path, taken);
    let user_mask = args.masks.get(k).cloned();
    let (mask, mask_to_write) = match &user_mask {
        Some(m) => {
            let mask = fluoreg_io::read_image(m, 0)?.image;
            if (mask.width, mask.height) != (image.width, image.height) {
                bail!(
                    "{}: mask size {} x {}: expected its X-ray's {} x {}",
                    m.display(),
                    mask.width,
                    mask.height,
                    image.width,
                    image.height
                );
            }
            let data = mask.data.iter().map(|v| *v != 0.0).collect();
            (Some(Image2::new(mask.width, mask.height, data)?), None)
        }
        None => {
            let found = header.mask(&image, !args.no_auto_mask)?;
            for w in &found.warnings {
                tell!("warning: {}: {w}", path.display());
            }
            report_mask(path, &found);
            let any = found.masked() > 0;
            (any.then(|| found.mask.clone()), any.then_some(found.mask))
        }
    };
    let (intensity, why) = header.intensity_model();
    say!("view {name}: intensity model {intensity} ({why})");
    let mut view = View::new(name.clone(), camera, image).with_intensity(intensity);
    if let Some(m) = mask {
        view = view.with_mask(m);
    }
    Ok(NewView {
        name,
        image: path.clone(),
        header,
        positioner,
        notes,
        view,
        mask_to_write,
        user_mask,
    })
}

fn report_mask(path: &Path, m: &fluoreg_io::xray_header::HeaderMask) {
    let total = m.mask.data.len();
    let pct = |n: usize| 100.0 * n as f64 / total as f64;
    let mut parts = vec![format!(
        "{:.1} % outside the shutters/collimator",
        pct(m.outside_shutters)
    )];
    if let Some(e) = &m.exclusions {
        let [t, b, l, r] = e.border_lines;
        parts.push(format!(
            "borders top {t}, bottom {b}, left {l}, right {r} lines; {} marker(s) of {} px",
            e.markers, e.marker_pixels
        ));
    }
    say!(
        "  mask of {}: {:.1} % masked ({})",
        path.display(),
        pct(m.masked()),
        parts.join("; ")
    );
}

/// `path` as the case file should name it: relative to the case's folder when inside it.
fn case_path(case_dir: &Path, path: &Path) -> String {
    let abs = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    let dir = case_dir
        .canonicalize()
        .unwrap_or_else(|_| case_dir.to_path_buf());
    let shown = abs
        .strip_prefix(&dir)
        .map_or(abs.clone(), Path::to_path_buf);
    toml_string(&shown.to_string_lossy())
}

/// A TOML basic string: JSON's string escapes are a subset of TOML's.
fn toml_string(s: &str) -> String {
    serde_json::to_string(s).expect("a string serialises")
}

/// The case file's text.
fn case_text(
    args: &CaseNewArgs,
    case_dir: &Path,
    views: &[NewView],
    masks: &[Option<PathBuf>],
    start: CaseStart,
) -> String {
    let mut t = String::new();
    t.push_str(
        "# Written by `fluoreg case new` from the X-ray headers (see docs/carm-geometry.md).\n\
         # `fluoreg register` runs it unchanged; edit any value (examples/case.toml explains\n\
         # every key). Units: mm and degrees; world = the patient's LPS frame at the X-ray,\n\
         # the isocentre at the origin.\n\n[volume]\n",
    );
    t.push_str(&format!("path = {}\n", case_path(case_dir, &args.volume)));
    if let Some(uid) = &args.series_uid {
        t.push_str(&format!("series_uid = {}\n", toml_string(uid)));
    }
    t.push_str("values = \"hu\"\ncentre_at_isocentre = true\n");
    for (v, mask) in views.iter().zip(masks) {
        let p = &v.positioner;
        let h = &v.header;
        t.push_str(&format!(
            "\n# {} ({} {} x {} px, frame {} of {}){}\n",
            v.image.display(),
            h.modality,
            h.columns,
            h.rows,
            args.frame,
            h.frames,
            h.view_position
                .as_ref()
                .map(|s| format!(", ViewPosition {s}"))
                .unwrap_or_default()
        ));
        for note in &v.notes {
            t.push_str(&format!("# note: {note}\n"));
        }
        t.push_str(&format!(
            "[[view]]\nname = {}\n{} = {}\n",
            toml_string(&v.name),
            if args.sequence { "sequence" } else { "image" },
            case_path(case_dir, &v.image)
        ));
        if args.frame != 0 {
            t.push_str(&format!("frame = {}\n", args.frame));
        }
        if let Some(m) = mask {
            t.push_str(&format!("mask = {}\n", case_path(case_dir, m)));
        }
        let (intensity, why) = h.intensity_model();
        t.push_str(&format!("intensity = \"{intensity}\"   # {why}\n"));
        t.push_str(&format!(
            "pixel_spacing_mm = [{:?}, {:?}]\ndetector_px = [{}, {}]\n",
            p.pixel_spacing_mm[0], p.pixel_spacing_mm[1], p.width, p.height
        ));
        let orientation = p
            .orientation
            .as_ref()
            .map(|o| {
                format!(
                    ", patient_orientation = [{}, {}]",
                    toml_string(&o.row),
                    toml_string(&o.column)
                )
            })
            .unwrap_or_default();
        t.push_str(&format!(
            "positioner = {{ source_to_patient_mm = {:?}, source_to_detector_mm = {:?}, \
             primary_deg = {:?}, secondary_deg = {:?}{orientation} }}\n",
            p.source_to_isocentre_mm, p.source_to_detector_mm, p.primary_deg, p.secondary_deg
        ));
    }
    t.push_str(&start_text(start));
    t.push_str("\n# [method]: the defaults (fluoreg register --help); add keys to change them.\n");
    if args.sequence {
        t.push_str(&sequence_text(views));
    }
    t
}

/// `[sequence]` for `case new --sequence`: the frame rate from FrameTime when every file
/// states one, and of one value.
fn sequence_text(views: &[NewView]) -> String {
    let times: Vec<Option<f64>> = views
        .iter()
        .map(|v| v.header.frame_time_ms.value())
        .collect();
    let note =
        "\n# The views are sequences (`fluoreg track`): frame k of each is taken together.\n";
    match times.first().copied().flatten() {
        Some(ms) if times.iter().all(|t| t.is_some_and(|t| (t - ms).abs() < 1e-6)) => format!(
            "{note}[sequence]\nfps = {:?}   # FrameTime (0018,1063): {ms} ms\n",
            1000.0 / ms
        ),
        _ => format!(
            "{note}# The files do not all state one FrameTime (0018,1063): frame k is taken at k s\n\
             # unless you set the rate:\n# [sequence]\n# fps = 15.0\n"
        ),
    }
}

/// The case file's `[start]` table for `case new --start`.
fn start_text(start: CaseStart) -> String {
    match start {
        CaseStart::Pose(s) => format!(
            "\n[start]\ntranslation_mm = [{:?}, {:?}, {:?}]\nrotation_deg = [{:?}, {:?}, {:?}]\n",
            s[0], s[1], s[2], s[3], s[4], s[5]
        ),
        CaseStart::Search(search) => {
            let r = fluoreg::SearchRegion::default();
            format!(
                "\n[start]\nsearch = \"{search}\"  # no start pose: a search over the region\n\
                 \n[start.region]  # the default region; narrow it where you know more\n\
                 orientation = \"{}\"\ntilt_deg = {:?}\nroll_deg = {:?}\ntranslation_mm = {:?}\n",
                r.orientation, r.tilt_deg, r.roll_deg, r.translation_mm
            )
        }
    }
}

/// `case new --start`: a pose, or a search without one.
#[derive(Clone, Copy)]
enum CaseStart {
    Pose([f64; 6]),
    Search(fluoreg::StartSearch),
}

/// `--start global` (or `multistart`), or six comma-separated numbers.
fn parse_start(text: &str) -> Result<CaseStart> {
    match text.trim().parse::<fluoreg::StartSearch>() {
        Ok(fluoreg::StartSearch::Local) | Err(_) => {
            let values = text
                .split(',')
                .map(|v| v.trim().parse::<f64>())
                .collect::<Result<Vec<f64>, _>>()
                .map_err(|_| {
                    usage(format!(
                        "--start {text}: expected six numbers tx,ty,tz,rx,ry,rz or global"
                    ))
                })?;
            Ok(CaseStart::Pose(crate::method::pose_flag(
                "--start", &values,
            )?))
        }
        Ok(search) => Ok(CaseStart::Search(search)),
    }
}

/// Run `fluoreg case new`.
fn new_case(args: &CaseNewArgs) -> Result<()> {
    let start = parse_start(&args.start)?;
    if args.out.extension().is_none_or(|e| e != "toml") {
        return Err(usage(format!(
            "--out {}: expected a .toml file name",
            args.out.display()
        )));
    }
    if args.masks.len() > args.xrays.len() {
        return Err(usage("--mask: at most one per --xray"));
    }
    let overrides = overrides(args)?;
    let case_dir = args
        .out
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), Path::to_path_buf);
    if !case_dir.is_dir() {
        bail!("{}: no such folder for the case file", case_dir.display());
    }
    let hu = fluoreg_io::read_volume(&args.volume, args.series_uid.as_deref())?;
    let mu = HuToMu::new(0.02, None)?.apply(&hu);
    drop(hu);
    let mut views: Vec<NewView> = Vec::new();
    for k in 0..args.xrays.len() {
        let taken: Vec<String> = views.iter().map(|v| v.name.clone()).collect();
        let v = prepare_view(args, k, &overrides, &taken)?;
        say!(
            "view {}: {} {} primary {:.2}, secondary {:.2} deg; source to isocentre {:.1} mm, to detector {:.1} mm",
            v.name,
            v.header.modality,
            v.image.display(),
            v.positioner.primary_deg,
            v.positioner.secondary_deg,
            v.positioner.source_to_isocentre_mm,
            v.positioner.source_to_detector_mm
        );
        for n in &v.notes {
            say!("  note: {n}");
        }
        views.push(v);
    }
    let library_views: Vec<View> = views.iter().map(|v| v.view.clone()).collect();
    let options = RegistrationOptions::default();
    match start {
        CaseStart::Pose(start) => {
            let pose = Placement::new(&mu.grid, true).pose(start);
            fluoreg::check_inputs(&mu, &library_views, &pose, &options)
        }
        CaseStart::Search(_) => fluoreg::check_global_inputs(
            &mu,
            &library_views,
            &fluoreg::SearchRegion::default(),
            &options,
        ),
    }
    .context("the case would not register")?;
    write_case(args, &case_dir, &views, start)
}

/// Write the masks and the case file as one set (staged, then moved in together): on a
/// failure the folder is left as it was.
fn write_case(
    args: &CaseNewArgs,
    case_dir: &Path,
    views: &[NewView],
    start: CaseStart,
) -> Result<()> {
    let stem = args
        .out
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "case".into());
    let mut written = Vec::new();
    let mut masks = Vec::new();
    let set = crate::outputs::begin_unlisted(case_dir, "case")?;
    let result = (|| -> Result<()> {
        for v in views {
            let path = match (&v.mask_to_write, &v.user_mask) {
                (Some(m), _) => {
                    let path = case_dir.join(format!("{stem}_{}_mask.png", v.name));
                    let pixels = m.data.iter().map(|&b| if b { 255 } else { 0 }).collect();
                    fluoreg_io::write_png_gray(&path, &Image2::new(m.width, m.height, pixels)?)?;
                    written.push(path.clone());
                    Some(path)
                }
                (None, Some(user)) => Some(user.clone()),
                (None, None) => None,
            };
            masks.push(path);
        }
        let text = case_text(args, case_dir, views, &masks, start);
        fluoreg_io::atomic_write(&args.out, |w| std::io::Write::write_all(w, text.as_bytes()))?;
        Ok(())
    })();
    crate::outputs::finish(set, result)?;
    for p in &written {
        say!("wrote {}", p.display());
    }
    say!(
        "wrote {} ({} view(s)); check it with `fluoreg info {}`",
        args.out.display(),
        views.len(),
        args.out.display()
    );
    Ok(())
}
