//! `fluoreg demo`: the paper's 2-view experiment in miniature, on the built-in phantom.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use fluoreg::eval::{
    mean_projection_error, mean_tre, random_offset, simulate_views, target_points,
};
use fluoreg::{
    head_phantom, register, CArm, DrrValue, MetricChoice, OptimizerChoice, PhantomOptions, Pose,
    RayMarcher, RegistrationOptions, RegistrationResult, View,
};
use rand::SeedableRng;
use serde_json::{json, Value};

use crate::progress::Reporter;
use crate::report::{matrix3x4, matrix4, registration_json, write_view_pictures};
use crate::study::RuleArg;
use fluoreg::optim::mrf::SolverChoice;

/// Which optimisers the demo runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum OptimizerArg {
    /// The MRF method of Zikic et al. (2010).
    Mrf,
    /// The Nelder-Mead simplex.
    Simplex,
    /// Powell's direction set with Brent line searches.
    Powell,
    /// CMA-ES.
    Cmaes,
    /// The MRF and the simplex, on the same targets (the paper's comparison).
    Both,
    /// Every optimiser, on the same targets.
    All,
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
    /// Which optimiser(s) to run.
    #[arg(long, value_enum, default_value_t = OptimizerArg::Both)]
    pub optimizer: OptimizerArg,
    /// Seed of the phantom's vessel trees and shape variations.
    #[arg(long, default_value_t = 0)]
    pub phantom_seed: u64,
    /// Uniform noise added to the targets, as a fraction of each image's range.
    #[arg(long, default_value_t = 0.2)]
    pub noise: f64,
    /// The similarity measure and the MRF's settings.
    #[command(flatten)]
    pub method: MethodArgs,
}

/// The similarity measure and the MRF's settings, shared by the commands that register.
#[derive(Args, Debug, Clone)]
pub struct MethodArgs {
    /// Similarity measure: ncc, local-ncc[:PATCH], multiscale-ncc, grad-ncc[:SIGMA],
    /// grad-diff, mi[:BINS[:linear|parzen]], nmi[:BINS], ssd, pattern-intensity[:R[:SIGMA]].
    #[arg(long, default_value = "local-ncc:11", value_parser = parse_metric)]
    pub metric: MetricChoice,
    /// MRF labels per parameter (odd, >= 3).
    #[arg(long, default_value_t = 7)]
    pub labels: usize,
    /// MRF range shrink factor per iteration, in (0, 1).
    #[arg(long, default_value_t = 0.66)]
    pub alpha: f64,
    /// MRF inference method.
    #[arg(long, value_enum, default_value_t = SolverArg::Exact)]
    pub mrf_solver: SolverArg,
    /// MRF update rule.
    #[arg(long, value_enum, default_value_t = RuleArg::Paper)]
    pub mrf_rule: RuleArg,
}

impl MethodArgs {
    /// The MRF optimiser these settings describe.
    pub fn mrf(&self) -> OptimizerChoice {
        OptimizerChoice::Mrf {
            labels: self.labels,
            alpha: self.alpha,
            solver: self.mrf_solver.choice(),
            rule: self.mrf_rule.rule(),
        }
    }
}

/// The MRF solver, as an argument.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    /// Branch and bound: the global minimum.
    Exact,
    /// Expansion moves, each solved exactly.
    Expansion,
    /// Tree-reweighted message passing.
    TrwS,
    /// Loopy min-sum belief propagation.
    Bp,
    /// Iterated conditional modes.
    Icm,
}

impl SolverArg {
    pub fn choice(self) -> SolverChoice {
        match self {
            SolverArg::Exact => SolverChoice::Exact,
            SolverArg::Expansion => SolverChoice::Expansion,
            SolverArg::TrwS => SolverChoice::TrwS,
            SolverArg::Bp => SolverChoice::Bp,
            SolverArg::Icm => SolverChoice::Icm,
        }
    }
}

/// clap's parser for `--metric`: the library's text form, with its error message.
pub fn parse_metric(text: &str) -> Result<MetricChoice, String> {
    text.parse::<MetricChoice>().map_err(|e| e.to_string())
}

/// The demo's C-arm: the reference geometry of PEERS.md (source 850 mm from the isocentre,
/// detector 1020 mm from the source), 128 x 128 pixels of 2 mm.
const SID_MM: f64 = 850.0;
const SDD_MM: f64 = 1020.0;
const DETECTOR_PX: usize = 128;
const PIXEL_MM: f64 = 2.0;
/// The unknown offset: up to 20 mm and 10 degrees.
const MAX_TRANSLATION_MM: f64 = 20.0;
const MAX_ROTATION_DEG: f64 = 10.0;
/// Edge colours of the overlays.
const INITIAL_COLOUR: [u8; 3] = [255, 70, 70];
const MRF_COLOUR: [u8; 3] = [60, 230, 60];
const SIMPLEX_COLOUR: [u8; 3] = [70, 170, 255];
const POWELL_COLOUR: [u8; 3] = [255, 200, 40];
const CMAES_COLOUR: [u8; 3] = [230, 90, 230];

/// One optimiser's run, evaluated.
struct Run {
    optimizer: OptimizerChoice,
    result: RegistrationResult,
    initial_tre_mm: f64,
    final_tre_mm: f64,
    final_pe_px: Vec<f64>,
}

/// Run the demo.
pub fn run(args: &DemoArgs) -> Result<()> {
    if !(args.noise.is_finite() && (0.0..=1.0).contains(&args.noise)) {
        bail!("--noise: expected a fraction in [0, 1], got {}", args.noise);
    }
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("fluoreg-demo"));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let mrf = args.method.mrf();
    let optimizers: Vec<OptimizerChoice> = match args.optimizer {
        OptimizerArg::Mrf => vec![mrf],
        OptimizerArg::Simplex => vec![OptimizerChoice::NelderMead],
        OptimizerArg::Powell => vec![OptimizerChoice::Powell],
        OptimizerArg::Cmaes => vec![OptimizerChoice::cmaes()],
        OptimizerArg::Both => vec![mrf, OptimizerChoice::NelderMead],
        OptimizerArg::All => vec![
            mrf,
            OptimizerChoice::NelderMead,
            OptimizerChoice::Powell,
            OptimizerChoice::cmaes(),
        ],
    };

    let options = RegistrationOptions::default()
        .with_metric(args.method.metric.clone())
        .with_optimizer(mrf);
    options.validate()?;

    let started = Instant::now();
    let phantom = PhantomOptions {
        seed: args.phantom_seed,
        ..PhantomOptions::default()
    };
    let volume = head_phantom(&phantom)?;
    let renderer = RayMarcher::new(&volume, None)?;
    eprintln!(
        "phantom: {}^3 voxels of {} mm (seed {}), made in {:.1} s",
        phantom.dims[0],
        phantom.voxel_mm,
        phantom.seed,
        started.elapsed().as_secs_f64()
    );

    let centre = volume.grid.centre_in_ct();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let truth = Pose::new(
        random_offset(&mut rng, MAX_TRANSLATION_MM, MAX_ROTATION_DEG),
        centre,
    );
    let initial = Pose::new([0.0; 6], centre);
    let carms: Vec<(String, CArm)> = [("ap", 0.0), ("lateral", 90.0)]
        .into_iter()
        .take(args.views as usize)
        .map(|(name, primary)| {
            let carm = CArm::new(SID_MM, SDD_MM, DETECTOR_PX, DETECTOR_PX, PIXEL_MM)
                .with_angles(primary, 0.0);
            (name.to_string(), carm)
        })
        .collect();
    let cameras = carms
        .iter()
        .map(|(name, carm)| Ok((name.clone(), carm.camera()?)))
        .collect::<Result<Vec<_>, fluoreg::Error>>()?;
    let views = simulate_views(
        &renderer,
        &cameras,
        &truth,
        args.noise,
        DrrValue::LineIntegral,
        &mut rng,
    );
    eprintln!(
        "unknown pose (seed {}): t = [{:.2}, {:.2}, {:.2}] mm, r = [{:.2}, {:.2}, {:.2}] deg; \
         {} view(s), {:.0} % noise",
        args.seed,
        truth.params[0],
        truth.params[1],
        truth.params[2],
        truth.params[3],
        truth.params[4],
        truth.params[5],
        views.len(),
        args.noise * 100.0
    );

    let points = target_points(&centre, 200.0, 10.0);
    let mut runs = Vec::new();
    for optimizer in optimizers {
        let reporter = Reporter::new(optimizer.name());
        let result = register(
            &volume,
            &views,
            &initial,
            &options.clone().with_optimizer(optimizer),
            &mut |e| reporter.event(e),
        );
        reporter.finish();
        let result = result?;
        let found = result.pose.world_from_ct();
        let final_pe_px = views
            .iter()
            .map(|v| mean_projection_error(&v.camera, &truth.world_from_ct(), &found, &points))
            .collect();
        runs.push(Run {
            optimizer,
            initial_tre_mm: mean_tre(&truth.world_from_ct(), &initial.world_from_ct(), &points),
            final_tre_mm: mean_tre(&truth.world_from_ct(), &found, &points),
            final_pe_px,
            result,
        });
    }

    write_pictures(&out, &renderer, &views, &initial, &runs)?;
    let report = result_json(args, &options, &carms, &views, &truth, &initial, &runs);
    fluoreg_io::write_json(&out.join("result.json"), &report)?;

    println!(
        "{:<9} {:>12} {:>10} {:>9} {:>7} {:>8}",
        "optimizer", "initial TRE", "final TRE", "final PE", "DRRs", "time"
    );
    for r in &runs {
        println!(
            "{:<9} {:>9.2} mm {:>7.3} mm {:>6.3} px {:>7} {:>6.1} s",
            r.optimizer.name(),
            r.initial_tre_mm,
            r.final_tre_mm,
            mean(&r.final_pe_px),
            r.result.drr_count,
            r.result.wall_s
        );
    }
    println!(
        "wrote {} (targets, DRRs, overlays, result.json)",
        out.display()
    );
    Ok(())
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

/// Targets, DRRs at the start and at each result, and overlays of their edges on the target.
fn write_pictures(
    out: &Path,
    renderer: &RayMarcher,
    views: &[View],
    initial: &Pose,
    runs: &[Run],
) -> Result<()> {
    for view in views {
        let mut poses = vec![("initial", *initial, INITIAL_COLOUR)];
        for r in runs {
            let colour = match r.optimizer {
                OptimizerChoice::Mrf { .. } => MRF_COLOUR,
                OptimizerChoice::NelderMead => SIMPLEX_COLOUR,
                OptimizerChoice::Powell => POWELL_COLOUR,
                OptimizerChoice::CmaEs { .. } => CMAES_COLOUR,
            };
            poses.push((r.optimizer.name(), r.result.pose, colour));
        }
        write_view_pictures(out, renderer, view, &poses)?;
    }
    Ok(())
}

/// The machine-readable record of the demo.
fn result_json(
    args: &DemoArgs,
    options: &RegistrationOptions,
    carms: &[(String, CArm)],
    views: &[View],
    truth: &Pose,
    initial: &Pose,
    runs: &[Run],
) -> Value {
    let views_json: Vec<Value> = carms
        .iter()
        .zip(views)
        .map(|((name, carm), view)| {
            json!({
                "name": name,
                "width_px": view.camera.width(),
                "height_px": view.camera.height(),
                "pixel_spacing_mm": view.camera.pixel_spacing_mm(),
                "sid_mm": carm.sid_mm,
                "sdd_mm": carm.sdd_mm,
                "primary_deg": carm.primary_deg,
                "secondary_deg": carm.secondary_deg,
                "projection_matrix": matrix3x4(&view.camera.projection_matrix()),
            })
        })
        .collect();
    let runs_json: Vec<Value> = runs
        .iter()
        .map(|r| {
            let mut v = registration_json(&r.result);
            let o = v.as_object_mut().expect("an object");
            o.insert("optimizer".into(), json!(r.optimizer.name()));
            o.insert("initial_tre_mm".into(), json!(r.initial_tre_mm));
            o.insert("final_tre_mm".into(), json!(r.final_tre_mm));
            o.insert("final_pe_px".into(), json!(mean(&r.final_pe_px)));
            o.insert("final_pe_px_per_view".into(), json!(r.final_pe_px));
            v
        })
        .collect();

    json!({
        "fluoreg_version": env!("CARGO_PKG_VERSION"),
        "command": "demo",
        "conventions": {
            "world": "imaging system frame = patient LPS, mm; C-arm isocentre at the origin",
            "ct": "the phantom's CT frame (LPS, mm), grid centre at the origin",
            "params": "[tx, ty, tz] mm, [rx, ry, rz] deg; world_from_ct(x) = R (x - c) + c + t, R = Rx Ry Rz",
            "matrices": "row-major nested arrays",
        },
        "seed": args.seed,
        "phantom_seed": args.phantom_seed,
        "noise_fraction": args.noise,
        "rotation_centre_in_ct_mm": [truth.centre_in_ct.x, truth.centre_in_ct.y, truth.centre_in_ct.z],
        "true_params": truth.params,
        "true_world_from_ct": matrix4(&truth.world_from_ct_matrix()),
        "initial_params": initial.params,
        "initial_world_from_ct": matrix4(&initial.world_from_ct_matrix()),
        "views": views_json,
        "settings": {
            "levels": options.levels,
            "metric": options.metric.to_string(),
            "ranges": options.ranges,
            "tolerance": options.tolerance,
            "coarse_tolerance_factor": options.coarse_tolerance_factor,
            "max_iterations_per_level": options.max_iterations_per_level,
            "max_iterations_per_level_default": {
                "mrf": OptimizerChoice::mrf().default_max_iterations_per_level(),
                "simplex": OptimizerChoice::NelderMead.default_max_iterations_per_level(),
                "powell": OptimizerChoice::Powell.default_max_iterations_per_level(),
                "cmaes": OptimizerChoice::cmaes().default_max_iterations_per_level(),
            },
            "step_fraction": options.step_fraction,
            "mrf_labels": args.method.labels,
            "mrf_alpha": args.method.alpha,
            "mrf_solver": format!("{:?}", args.method.mrf_solver.choice()),
            "mrf_rule": format!("{:?}", args.method.mrf_rule.rule()),
            "max_offset_translation_mm": MAX_TRANSLATION_MM,
            "max_offset_rotation_deg": MAX_ROTATION_DEG,
        },
        "runs": runs_json,
    })
}
