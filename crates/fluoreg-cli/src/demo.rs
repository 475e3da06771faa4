//! `fluoreg demo`: the paper's 2-view experiment in miniature, on the built-in phantom.

use std::path::{Path, PathBuf};
use std::str::FromStr;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::Args;
use fluoreg::eval::{default_target_points, random_offset, score, simulate_views};
use fluoreg::{
    head_phantom, CArm, DrrValue, OptimizerChoice, PhantomOptions, Pose, RayMarcher,
    RegistrationOptions, RegistrationResult, View,
};
use rand::SeedableRng;
use serde::Serialize;

use crate::method::{parse_text, usage, MethodArgs, StartArgs};
use crate::report::{
    matrix4, Conventions, Matrix4Rows, PictureFormat, RunRecord, TruthScore, ViewRecord,
    CONVENTIONS,
};
use crate::reporter::Reporter;
use fluoreg::{SearchRegion, Start, StartSearch};

/// Which optimisers the demo runs: one of the library's, `both` (the paper's MRF-versus-simplex
/// comparison) or `all`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct OptimizerSet(pub Vec<OptimizerChoice>);

impl FromStr for OptimizerSet {
    type Err = String;

    fn from_str(text: &str) -> Result<Self, String> {
        match text.trim() {
            "both" => Ok(Self(vec![OptimizerChoice::Mrf, OptimizerChoice::Simplex])),
            "all" => Ok(Self(vec![
                OptimizerChoice::Mrf,
                OptimizerChoice::Simplex,
                OptimizerChoice::Powell,
                OptimizerChoice::Cmaes,
            ])),
            one => parse_text::<OptimizerChoice>(one)
                .map(|o| Self(vec![o]))
                .map_err(|e| format!("{e}, both or all")),
        }
    }
}

/// Arguments of `fluoreg demo`.
#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Seed of the unknown pose offset and of the noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Output folder, created if missing [default: ./fluoreg-demo].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// X-ray views: 1 (AP) or 2 (AP and lateral).
    #[arg(long, default_value_t = 2, value_parser = clap::value_parser!(u8).range(1..=2))]
    pub views: u8,
    /// Which optimiser(s) to run: mrf, mrf-paper, simplex, powell, cmaes, both (mrf and
    /// simplex) or all (mrf, simplex, powell, cmaes).
    #[arg(long, default_value = "both", value_parser = parse_text::<OptimizerSet>)]
    pub optimizer: OptimizerSet,
    /// Seed of the phantom's vessel trees and shape variations.
    #[arg(long, default_value_t = 0)]
    pub phantom_seed: u64,
    /// Uniform noise added to the targets, as a fraction of each image's range.
    #[arg(long, default_value_t = 0.2)]
    pub noise: f64,
    /// How to write the targets, DRRs and overlays: png (to look at), nrrd (placed on the
    /// detector in the world frame, for 3D Slicer with phantom.nrrd and result_*.tfm) or mha
    /// (2D with spacing).
    #[arg(long, default_value_t = PictureFormat::Png, value_parser = parse_text::<PictureFormat>)]
    pub pictures: PictureFormat,
    /// Print every iteration of every level (cost, search scale, evaluations), not only a
    /// line per level.
    #[arg(long)]
    pub verbose: bool,
    /// The method settings.
    #[command(flatten)]
    pub method: MethodArgs,
    /// `--start global` (or `multistart`): the unknown pose is drawn from the region and the
    /// registration starts from nowhere; otherwise it is a small offset from the identity.
    #[command(flatten)]
    pub start: StartArgs,
}

/// The demo's C-arm: the reference geometry of docs/reference-geometry.md (`CArm::reference`),
/// 128 x 128 pixels of 2 mm.
const DETECTOR_PX: usize = 128;
const PIXEL_MM: f64 = 2.0;
/// The unknown offset: up to 20 mm and 10 degrees.
const MAX_TRANSLATION_MM: f64 = 20.0;
const MAX_ROTATION_DEG: f64 = 10.0;
/// Edge colours of the overlays.
const INITIAL_COLOUR: [u8; 3] = [255, 70, 70];
const MRF_COLOUR: [u8; 3] = [60, 230, 60];
const MRF_PAPER_COLOUR: [u8; 3] = [20, 140, 90];
const SIMPLEX_COLOUR: [u8; 3] = [70, 170, 255];
const POWELL_COLOUR: [u8; 3] = [255, 200, 40];
const CMAES_COLOUR: [u8; 3] = [230, 90, 230];

/// One optimiser's run, evaluated.
struct Run {
    optimizer: OptimizerChoice,
    result: RegistrationResult,
    score: TruthScore,
}

/// The demo's `result.json`.
#[derive(Serialize)]
struct DemoReport<'a> {
    fluoreg_version: &'static str,
    command: &'static str,
    conventions: Conventions,
    seed: u64,
    phantom_seed: u64,
    noise_fraction: f64,
    rotation_centre_in_ct_mm: [f64; 3],
    true_params: fluoreg::PoseParams,
    true_world_from_ct: Matrix4Rows,
    initial_params: fluoreg::PoseParams,
    initial_world_from_ct: Matrix4Rows,
    /// `local` (from `initial_params`), `global` or `multistart` (no start; `initial_params`
    /// is then only where the initial error is measured from).
    start_search: StartSearch,
    #[serde(skip_serializing_if = "Option::is_none")]
    region: Option<&'a SearchRegion>,
    views: Vec<ViewRecord>,
    settings: DemoSettings<'a>,
    runs: Vec<RunRecord<'a>>,
}

/// The method settings (the MRF's when several optimisers ran) and the demo's offsets.
#[derive(Serialize)]
struct DemoSettings<'a> {
    #[serde(flatten)]
    method: &'a RegistrationOptions,
    max_offset_translation_mm: f64,
    max_offset_rotation_deg: f64,
}

/// The demo's views: AP, then lateral, of the demo's C-arm.
fn demo_carms(views: usize) -> Vec<(String, CArm)> {
    [("ap", 0.0), ("lateral", 90.0)]
        .into_iter()
        .take(views)
        .map(|(name, primary)| {
            let carm =
                CArm::reference(DETECTOR_PX, DETECTOR_PX, PIXEL_MM).with_angles(primary, 0.0);
            (name.to_string(), carm)
        })
        .collect()
}

/// The demo's problem: the phantom, its renderer, the unknown pose and the targets.
struct Problem {
    volume: fluoreg::Volume<f32>,
    renderer: RayMarcher,
    carms: Vec<(String, CArm)>,
    views: Vec<View>,
    truth: Pose,
    /// The identity: the initial error is measured from it.
    initial: Pose,
    /// Where the registrations start (the identity, or a search over a region).
    start: Start,
}

/// Make the phantom and its targets at the seed's unknown pose.
fn make_problem(args: &DemoArgs, region: Option<&SearchRegion>) -> Result<Problem> {
    let started = Instant::now();
    let phantom = PhantomOptions {
        seed: args.phantom_seed,
        ..PhantomOptions::default()
    };
    let volume = head_phantom(&phantom)?;
    let renderer = RayMarcher::new(&volume, None)?;
    tell!(
        "phantom: {}^3 voxels of {} mm (seed {}), made in {:.1} s",
        phantom.dims[0],
        phantom.voxel_mm,
        phantom.seed,
        started.elapsed().as_secs_f64()
    );
    let centre = volume.grid.centre_in_ct();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let carms = demo_carms(args.views as usize);
    let cameras = carms
        .iter()
        .map(|(name, carm)| Ok((name.clone(), carm.camera()?)))
        .collect::<Result<Vec<_>, fluoreg::Error>>()?;
    let truth = match region {
        None => Pose::new(
            random_offset(&mut rng, MAX_TRANSLATION_MM, MAX_ROTATION_DEG),
            centre,
        ),
        Some(region) => {
            let all: Vec<_> = cameras.iter().map(|(_, c)| c).collect();
            region
                .sample(&mut rng, centre, &all)
                .context("no pose of the region puts the CT's centre inside every view")?
        }
    };
    let views = simulate_views(
        &renderer,
        &cameras,
        &truth,
        args.noise,
        DrrValue::LineIntegral,
        &mut rng,
    );
    let t = truth.params;
    tell!(
        "unknown pose (seed {}): t = [{:.2}, {:.2}, {:.2}] mm, r = [{:.2}, {:.2}, {:.2}] deg; \
         {} view(s), {:.0} % noise",
        args.seed,
        t[0],
        t[1],
        t[2],
        t[3],
        t[4],
        t[5],
        views.len(),
        args.noise * 100.0
    );
    Ok(Problem {
        volume,
        renderer,
        carms,
        views,
        truth,
        initial: Pose::new([0.0; 6], centre),
        start: match region {
            None => Start::Pose(Pose::new([0.0; 6], centre)),
            Some(region) => Start::search_over(
                args.start.search.unwrap_or(StartSearch::Global),
                region.clone(),
            )
            .expect("a search without a start"),
        },
    })
}

/// Register with every chosen optimiser and score each against the truth.
fn register_all(
    args: &DemoArgs,
    options: &RegistrationOptions,
    problem: &Problem,
) -> Result<Vec<Run>> {
    let points = default_target_points(&problem.volume.grid);
    let cameras = || problem.views.iter().map(|v| &v.camera);
    let initial_score = score(&problem.truth, &problem.initial, cameras(), &points);
    let mut runs = Vec::new();
    for &optimizer in &args.optimizer.0 {
        let reporter = Reporter::new(optimizer.name(), args.verbose);
        let options = options.clone().with_optimizer(optimizer);
        let progress: &mut dyn FnMut(fluoreg::Progress<'_>) = &mut |e| reporter.event(e);
        let (volume, views) = (&problem.volume, &problem.views);
        let result = fluoreg::register_from(volume, views, &problem.start, &options, progress);
        reporter.finish();
        let result = result?;
        let found = score(&problem.truth, &result.pose, cameras(), &points);
        runs.push(Run {
            optimizer,
            score: TruthScore::new(&initial_score, &found),
            result,
        });
    }
    Ok(runs)
}

/// The demo's result file.
fn report<'a>(
    args: &DemoArgs,
    options: &'a RegistrationOptions,
    problem: &'a Problem,
    runs: &'a [Run],
) -> DemoReport<'a> {
    let (truth, initial) = (&problem.truth, &problem.initial);
    DemoReport {
        fluoreg_version: env!("CARGO_PKG_VERSION"),
        command: "demo",
        conventions: CONVENTIONS,
        seed: args.seed,
        phantom_seed: args.phantom_seed,
        noise_fraction: args.noise,
        rotation_centre_in_ct_mm: truth.centre_in_ct.coords.into(),
        true_params: truth.params,
        true_world_from_ct: matrix4(&truth.world_from_ct_matrix()),
        initial_params: initial.params,
        initial_world_from_ct: matrix4(&initial.world_from_ct_matrix()),
        start_search: problem.start.search(),
        region: problem.start.region(),
        views: problem
            .carms
            .iter()
            .zip(&problem.views)
            .map(|((_, carm), view)| ViewRecord::new(view, Some(carm)))
            .collect(),
        settings: DemoSettings {
            method: options,
            max_offset_translation_mm: MAX_TRANSLATION_MM,
            max_offset_rotation_deg: MAX_ROTATION_DEG,
        },
        runs: runs
            .iter()
            .map(|r| RunRecord::new(r.optimizer, &r.result, None, Some(r.score.clone())))
            .collect(),
    }
}

/// Run the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    args.method.warn_deprecated();
    if !(args.noise.is_finite() && (0.0..=1.0).contains(&args.noise)) {
        return Err(usage(format!(
            "--noise: expected a fraction in [0, 1], got {}",
            args.noise
        )));
    }
    let options = args.method.options()?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("fluoreg-demo"));
    let region = match args.start.search {
        None | Some(StartSearch::Local) if args.start.has_region_flags() => {
            return Err(usage(
                "--region-* flags apply to a search without a start: add --start global",
            ))
        }
        None | Some(StartSearch::Local) => None,
        Some(_) => Some(args.start.region(&SearchRegion::default())?),
    };
    if let Some(r) = &region {
        tell!(
            "start: none ({} search); the unknown pose is drawn from the region {}",
            args.start.search.unwrap_or(StartSearch::Global),
            crate::register_cmd::describe_region(r)
        );
    }
    let problem = make_problem(args, region.as_ref())?;
    let set = crate::outputs::begin(&out, "demo")?;
    let written = register_all(args, &options, &problem).and_then(|runs| {
        let mut written = write_pictures(&out, args.pictures, &problem, &runs)?;
        written.extend(write_slicer_files(&out, &problem, &runs)?);
        let report = report(args, &options, &problem, &runs);
        written.push(out.join("result.json"));
        fluoreg_io::write_json(&written[written.len() - 1], &report)?;
        Ok((written, runs))
    });
    let (written, runs) = crate::outputs::finish(set, written)?;
    crate::report::report_stale_outputs(&out, &written);
    print_table(&runs);
    say!(
        "wrote {} (targets, DRRs, overlays, result.json, phantom.nrrd and result_OPTIMIZER.tfm \
         for ITK and 3D Slicer)",
        out.display()
    );
    Ok(())
}

/// The summary table, from the same values as result.json.
fn print_table(runs: &[Run]) {
    say!(
        "{:<9} {:>12} {:>10} {:>9} {:>7} {:>8}  {}",
        "optimizer",
        "initial TRE",
        "final TRE",
        "final PE",
        "DRRs",
        "time",
        "confidence"
    );
    for r in runs {
        say!(
            "{:<9} {:>9.2} mm {:>7.3} mm {:>6.3} px {:>7} {:>6.1} s  {}",
            r.optimizer.name(),
            r.score.initial_tre_mm,
            r.score.final_tre_mm,
            r.score.final_pe_px,
            r.result.drr_count,
            r.result.wall_s,
            r.result.confidence.verdict
        );
    }
    for r in runs {
        crate::report::say_confidence(&format!("{}: ", r.optimizer.name()), &r.result.confidence);
        crate::report::say_search(&format!("{}: ", r.optimizer.name()), &r.result.search);
    }
}

/// Targets, DRRs at the start and at each result, and overlays of their edges on the target.
fn write_pictures(
    out: &Path,
    format: PictureFormat,
    problem: &Problem,
    runs: &[Run],
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for view in &problem.views {
        let mut poses = vec![("initial", problem.initial, INITIAL_COLOUR)];
        for r in runs {
            let colour = match r.optimizer {
                OptimizerChoice::Mrf => MRF_COLOUR,
                OptimizerChoice::MrfPaper => MRF_PAPER_COLOUR,
                OptimizerChoice::Simplex => SIMPLEX_COLOUR,
                OptimizerChoice::Powell => POWELL_COLOUR,
                OptimizerChoice::Cmaes => CMAES_COLOUR,
                // An optimiser added to the library after this colour table: white.
                _ => [255, 255, 255],
            };
            poses.push((r.optimizer.name(), r.result.pose, colour));
        }
        written.extend(crate::report::write_view_pictures(
            out,
            &problem.renderer,
            view,
            &poses,
            format,
        )?);
    }
    Ok(written)
}

/// The phantom (mu, 1/mm, in its CT frame) as `phantom.nrrd` and each run's pose as
/// `result_OPTIMIZER.tfm` (`ct_from_world`): what 3D Slicer opens (docs/slicer.md).
fn write_slicer_files(out: &Path, problem: &Problem, runs: &[Run]) -> Result<Vec<PathBuf>> {
    let phantom = out.join("phantom.nrrd");
    fluoreg_io::write_nrrd_volume(&phantom, &problem.volume)?;
    let mut written = vec![phantom];
    for r in runs {
        written.push(crate::report::write_transform(
            out.join(format!("result_{}.tfm", r.optimizer.name())),
            &r.result.pose,
        )?);
    }
    Ok(written)
}
