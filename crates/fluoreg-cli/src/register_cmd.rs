//! `fluoreg register CASE.toml`: one registration from a case file, with progress, a result
//! file and overlays.

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Args;
use fluoreg::eval::{default_target_points, score};
use fluoreg::{
    PoseParams, RayMarcher, RegistrationOptions, RegistrationResult, SearchRegion, StartSearch,
};
use serde::Serialize;

use crate::method::{parse_text, usage, StartArgs};
use crate::report::{
    matrix4, Conventions, Matrix4Rows, PictureFormat, PoseRecord, RunRecord, TruthScore,
    ViewRecord, CONVENTIONS,
};
use crate::reporter::Reporter;
use fluoreg_io::case::{load_case, Case, Start};

/// Arguments of `fluoreg register`.
#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// The case file (TOML; see examples/case.toml).
    pub case: PathBuf,
    /// Output folder, created if missing [default: ./fluoreg-register].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// How to write the targets, DRRs and overlays: png (to look at), nrrd (placed on the
    /// detector in the world frame, for 3D Slicer with result.tfm) or mha (2D with spacing).
    #[arg(long, default_value_t = PictureFormat::Png, value_parser = parse_text::<PictureFormat>)]
    pub pictures: PictureFormat,
    /// Print every iteration of every level (cost, search scale, evaluations), not only a
    /// line per level.
    #[arg(long)]
    pub verbose: bool,
    /// Where to start (overrides the case's `[start]`) and the region of a search without a
    /// start.
    #[command(flatten)]
    pub start: StartArgs,
}

/// `register`'s `result.json`.
#[derive(Serialize)]
struct RegisterReport<'a> {
    fluoreg_version: &'static str,
    command: &'static str,
    case: String,
    conventions: Conventions,
    rotation_centre_in_ct_mm: [f64; 3],
    isocentre_placement_mm: [f64; 3],
    method: &'a RegistrationOptions,
    /// `local` (from the start pose), `global` or `multistart`.
    start_search: StartSearch,
    /// The region of a search without a start.
    #[serde(skip_serializing_if = "Option::is_none")]
    region: Option<&'a SearchRegion>,
    #[serde(skip_serializing_if = "Option::is_none")]
    initial_params_user: Option<PoseParams>,
    #[serde(skip_serializing_if = "Option::is_none")]
    initial_world_from_ct: Option<Matrix4Rows>,
    result: RunRecord<'a>,
    truth: Option<PoseRecord>,
    views: Vec<ViewRecord>,
    /// The result as an IEC 61217 couch correction (docs/couch-correction.md), when the case's
    /// `[treatment]` gives what it needs.
    #[serde(skip_serializing_if = "Option::is_none")]
    couch_correction: Option<fluoreg::CouchCorrection>,
    /// Why there is no couch correction, when there is none.
    #[serde(skip_serializing_if = "Option::is_none")]
    couch_correction_unavailable: Option<String>,
}

/// Per view, how its intensity model was chosen, and for a detected one what the found pose
/// showed: the assessment's residual over the image's own noise (after histogram matching) is
/// near 1 for a line integral, 10 to 30 for a processed radiograph (docs/intensity.md).
fn intensity_reasons(case: &Case, result: &RegistrationResult) -> Vec<String> {
    case.intensity
        .iter()
        .enumerate()
        .map(|(k, choice)| {
            let residual = result
                .confidence
                .residual_to_noise
                .get(k)
                .copied()
                .flatten();
            match (choice.cues, residual) {
                (Some(_), Some(r)) if choice.model == fluoreg::IntensityModel::Processed => {
                    let like = if r <= LINE_INTEGRAL_RESIDUAL {
                        "it behaves like a line integral"
                    } else {
                        "it behaves like a processed radiograph"
                    };
                    format!(
                        "{}; at the found pose the DRR explains it to {r:.1} x its noise: {like}",
                        choice.reason
                    )
                }
                _ => choice.reason.clone(),
            }
        })
        .collect()
}

/// The start's and the result's errors against the case's truth, when it has one.
fn truth_score(case: &Case, result: &RegistrationResult) -> Option<TruthScore> {
    let points = default_target_points(&case.volume.grid);
    let cameras = || case.views.iter().map(|v| &v.camera);
    case.truth.map(|truth| {
        // Without a start pose, the initial error is the identity's (user zero).
        let initial = case
            .start
            .pose()
            .copied()
            .unwrap_or_else(|| case.placement.pose([0.0; 6]));
        TruthScore::new(
            &score(&truth, &initial, cameras(), &points),
            &score(&truth, &result.pose, cameras(), &points),
        )
    })
}

/// For each detected view, what the found pose showed of its intensity.
fn print_found_intensity(case: &Case, reasons: &[String]) {
    for ((view, choice), reason) in case.views.iter().zip(&case.intensity).zip(reasons) {
        if let Some(found) = reason.strip_prefix(choice.reason.as_str()) {
            if !found.is_empty() {
                tell!("view {}: {}", view.name, found.trim_start_matches("; "));
            }
        }
    }
}

/// A detected view whose residual at the found pose is at most this many times its noise
/// behaves like a line integral (the confidence assessment's `residual_failed`).
const LINE_INTEGRAL_RESIDUAL: f64 = 4.0;

/// The case's summary line.
fn describe(case: &Case) {
    let g = &case.volume.grid;
    tell!(
        "case {}: volume {} x {} x {} voxels of {:.3} x {:.3} x {:.3} mm, {} view(s), {} with {} levels, {}, {}",
        case.path.display(),
        g.dims[0],
        g.dims[1],
        g.dims[2],
        g.spacing_mm[0],
        g.spacing_mm[1],
        g.spacing_mm[2],
        case.views.len(),
        case.options.optimizer,
        case.options.levels,
        case.options.metric,
        case.options.renderer,
    );
    for (view, choice) in case.views.iter().zip(&case.intensity) {
        tell!(
            "view {}: intensity model {}: {}",
            view.name,
            choice.model,
            choice.reason
        );
    }
}

/// Targets, DRRs and overlays of the start and of the result, per view.
fn write_pictures(
    out: &Path,
    case: &Case,
    result: &RegistrationResult,
    format: PictureFormat,
) -> Result<Vec<PathBuf>> {
    let renderer = RayMarcher::new(&case.volume, None)?;
    let mut written = Vec::new();
    let mut poses = Vec::new();
    if let Some(start) = case.start.pose() {
        poses.push(("initial", *start, [255, 70, 70]));
    }
    poses.push(("found", result.pose, [60, 230, 60]));
    for view in &case.views {
        written.extend(crate::report::write_view_pictures(
            out, &renderer, view, &poses, format,
        )?);
    }
    Ok(written)
}

/// Run `fluoreg register`.
pub fn run(args: &RegisterArgs) -> Result<()> {
    let case = load_case(&args.case)?;
    for warning in &case.warnings {
        tell!("warning: {}: {warning}", args.case.display());
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("fluoreg-register"));
    let set = crate::outputs::begin(&out, "register")?;
    describe(&case);
    let written = crate::outputs::finish(set, register_and_write(case, args, &out))?;
    crate::signals::keep(format!("the results in {} are complete", out.display()));
    crate::report::report_stale_outputs(&out, &written);
    Ok(())
}

/// The registration and its outputs (staged in the output set): the files written.
fn register_and_write(case: Case, args: &RegisterArgs, out: &Path) -> Result<Vec<PathBuf>> {
    let mut case = case;
    case.start = chosen_start(&case.start, &args.start)?;
    if let Some(region) = case.start.region() {
        tell!(
            "start: {} search, no start pose; region {}",
            case.start.search(),
            describe_region(region)
        );
    }
    let result = registration(&case, args.verbose)?;
    // A signal during the registration stopped it (nothing written); one after it lets the
    // outputs be written whole, each atomically.
    crate::signals::check()?;
    let truth_score = truth_score(&case, &result);
    let reasons = intensity_reasons(&case, &result);
    let couch = case.treatment.correction(&result.pose.world_from_ct());
    print_found_intensity(&case, &reasons);
    let mut written = write_pictures(out, &case, &result, args.pictures)?;
    written.push(crate::report::write_transform(
        out.join("result.tfm"),
        &result.pose,
    )?);
    let report = RegisterReport {
        fluoreg_version: env!("CARGO_PKG_VERSION"),
        command: "register",
        case: case.path.display().to_string(),
        conventions: CONVENTIONS,
        rotation_centre_in_ct_mm: case.placement.centre_in_ct.coords.into(),
        isocentre_placement_mm: case.placement.translation_mm,
        method: &case.options,
        start_search: case.start.search(),
        region: case.start.region(),
        initial_params_user: case.start.pose().map(|s| case.user_params(s)),
        initial_world_from_ct: case
            .start
            .pose()
            .map(|s| matrix4(&s.world_from_ct_matrix())),
        result: RunRecord::new(
            case.options.optimizer,
            &result,
            Some(case.user_params(&result.pose)),
            truth_score.clone(),
        ),
        truth: case
            .truth
            .map(|t| PoseRecord::new(case.user_params(&t), &t)),
        views: case
            .views
            .iter()
            .zip(&reasons)
            .map(|(v, reason)| ViewRecord::new(v, None).with_intensity_reason(reason.clone()))
            .collect(),
        couch_correction: couch.clone().ok(),
        couch_correction_unavailable: couch.clone().err(),
    };
    written.push(out.join("result.json"));
    fluoreg_io::write_json(&written[written.len() - 1], &report)?;
    print_summary(&case, &result, truth_score.as_ref(), out);
    print_couch(&case, &couch);
    Ok(written)
}

/// The couch correction's line, or why there is none.
fn print_couch(case: &Case, couch: &std::result::Result<fluoreg::CouchCorrection, String>) {
    match (couch, &case.treatment) {
        (Ok(c), fluoreg_io::case::Treatment::Ready { position_from, .. }) => say!(
            "couch correction (IEC 61217 table top, {} from {position_from}; move the couch by \
             it to bring the patient to the plan): lateral {:+.2} mm, longitudinal {:+.2} mm, \
             vertical {:+.2} mm; pitch {:+.2}, roll {:+.2}, yaw {:+.2} deg (right-hand rule \
             about X_t, Y_t, Z_t; pitch first)",
            c.patient_position,
            c.lateral_mm,
            c.longitudinal_mm,
            c.vertical_mm,
            c.pitch_deg,
            c.roll_deg,
            c.yaw_deg
        ),
        (Err(why), _) => say!("couch correction: none ({why})"),
        (Ok(_), _) => {}
    }
}

/// The case's registration from its start (a pose or a search), with progress.
fn registration(case: &Case, verbose: bool) -> Result<RegistrationResult> {
    let reporter = Reporter::new(case.options.optimizer.name(), verbose);
    let result = fluoreg::register_from(
        &case.volume,
        &case.views,
        &case.start,
        &case.options,
        &mut |e| reporter.event(e),
    );
    reporter.finish();
    Ok(result?)
}

/// The case's start with the command line's `--start` and `--region-*` applied: `--start
/// global` or `multistart` searches the case's region (or the default one) and reads no
/// pose; `--start local` needs the case's start pose.
fn chosen_start(case_start: &Start, flags: &StartArgs) -> Result<Start> {
    let case_region = case_start.region().cloned().unwrap_or_default();
    let search = flags.search.unwrap_or(case_start.search());
    match (search, case_start.pose()) {
        (StartSearch::Local, Some(_)) if flags.has_region_flags() => Err(usage(
            "--region-* flags apply to a search without a start: add --start global",
        )),
        (StartSearch::Local, Some(pose)) => Ok(Start::Pose(*pose)),
        (StartSearch::Local, None) => Err(usage(
            "--start local needs a start pose, and the case's [start] has none (search = \"global\")",
        )),
        (search, _) => Ok(Start::search_over(search, flags.region(&case_region)?)
            .expect("a search without a start")),
    }
}

/// A region in one line.
pub fn describe_region(r: &SearchRegion) -> String {
    format!(
        "{}, superior axis within {} degrees of the table's, roll {} to {} degrees, CT centre \
         within {:?} mm of the isocentre",
        r.orientation, r.tilt_deg, r.roll_deg[0], r.roll_deg[1], r.translation_mm
    )
}

/// The found pose (case convention), cost, counts and, with a truth, the TRE.
fn print_summary(case: &Case, result: &RegistrationResult, truth: Option<&TruthScore>, out: &Path) {
    let p = case.user_params(&result.pose);
    say!(
        "found: t = [{:.3}, {:.3}, {:.3}] mm, r = [{:.3}, {:.3}, {:.3}] deg; cost {:.5}; {} DRRs in {:.1} s",
        p[0], p[1], p[2], p[3], p[4], p[5], result.final_cost, result.drr_count, result.wall_s
    );
    if let Some(t) = truth {
        say!(
            "TRE {:.3} mm -> {:.3} mm (truth given in the case)",
            t.initial_tre_mm,
            t.final_tre_mm
        );
    }
    crate::report::say_confidence("", &result.confidence);
    crate::report::say_search("", &result.search);
    say!(
        "wrote {} (result.json, result.tfm: ct_from_world for ITK and 3D Slicer, targets, DRRs, overlays)",
        out.display()
    );
}
