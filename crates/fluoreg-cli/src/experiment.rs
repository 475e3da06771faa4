//! `fluoreg experiment`: the paper's evaluation protocols, every chosen optimiser on the same
//! seeded cases, one JSON line per finished run, resumable, shardable, with a summary table
//! and plots.
//!
//! An experiment folder holds `experiment.json` (the configuration: everything that decides
//! the cases and the methods, and the shard), `runs.jsonl` (one line per run and optimiser,
//! appended and flushed as each run ends), and, once every run of the shard is done,
//! `summary.md`, `summary.json` and the plots. `runs.jsonl` is the one file that is appended
//! rather than replaced: an interruption can leave at most a partial last line, which
//! `--resume` drops before it continues.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand, ValueEnum};
use fluoreg::eval::experiment::{
    experiment_case, experiment_points, success_by_bin, summarize, CasePlan, Protocol, RunOutcome,
    Summary,
};
use fluoreg::eval::protocol::{centred_on_origin, TwoViewSetup};
use fluoreg::eval::{mean_projection_error, mean_tre};
use fluoreg::pyramid::downsample_volume;
use fluoreg::{
    head_phantom, register, HuToMu, OptimizerChoice, PhantomOptions, RegistrationOptions,
};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::demo::MethodArgs;
use crate::plot::{save_plot, Plot, Series};

/// Experiments.
#[derive(Subcommand, Debug)]
pub enum ExperimentCommand {
    /// Orthogonal AP + lateral targets, offsets up to 30 mm and 18 degrees (paper, Fig. 4).
    TwoView(Box<ExperimentArgs>),
    /// One AP target, offsets up to 15 mm and 14 degrees; projection error beside TRE (Fig. 5).
    OneView(Box<ExperimentArgs>),
    /// AP + lateral targets, starts spread over initial mTRE bins from 0 to 40 mm; reports
    /// the capture range (95 % success per bin).
    CaptureRange(Box<ExperimentArgs>),
    /// Join the runs of several shard folders into one summary and one set of plots.
    Merge(MergeArgs),
}

/// An optimiser, as an argument and in the run records.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, ValueEnum, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MethodArg {
    /// The MRF method of Zikic et al. (2010).
    Mrf,
    /// The Nelder-Mead simplex.
    Simplex,
    /// Powell's direction set.
    Powell,
    /// CMA-ES.
    Cmaes,
}

impl MethodArg {
    fn name(self) -> &'static str {
        match self {
            MethodArg::Mrf => "mrf",
            MethodArg::Simplex => "simplex",
            MethodArg::Powell => "powell",
            MethodArg::Cmaes => "cmaes",
        }
    }
}

/// Arguments of the protocol subcommands.
#[derive(Args, Debug, Clone)]
pub struct ExperimentArgs {
    /// Cases (random starts); every optimiser registers every case.
    #[arg(long, default_value_t = 50)]
    pub runs: usize,
    /// Seed of the cases: run k draws its offset and noise from stream k of ChaCha8(seed).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Optimisers to compare.
    #[arg(long, value_enum, value_delimiter = ',', default_value = "mrf,simplex")]
    pub optimizers: Vec<MethodArg>,
    /// Output folder [default: ./fluoreg-experiment-PROTOCOL].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Continue the experiment in --out: keep its finished runs, do the rest.
    #[arg(long)]
    pub resume: bool,
    /// Do only shard I of N (runs k with k mod N = I - 1), e.g. `--shard 2/4`; join the
    /// shards' folders with `fluoreg experiment merge`.
    #[arg(long, value_parser = parse_shard)]
    pub shard: Option<(usize, usize)>,
    /// Threads each registration renders with [default: all cores].
    #[arg(long)]
    pub threads: Option<usize>,
    /// Cases registered at once. Each registration already renders on all --threads, so more
    /// jobs pay on many-core machines or for short registrations; wall times per registration
    /// grow when jobs share cores.
    #[arg(long, default_value_t = 1)]
    pub jobs: usize,
    /// A CT volume (NIfTI, MetaImage, NRRD or a DICOM folder) instead of the built-in
    /// phantom; its grid centre is put on the isocentre and HU become mu as in GUIDE.md.
    #[arg(long)]
    pub volume: Option<PathBuf>,
    /// Halve the volume's resolution this many times (Gaussian blur + 2x decimation) first.
    #[arg(long, default_value_t = 0)]
    pub volume_downsample: usize,
    /// Attenuation of water, 1/mm, for the HU conversion of --volume.
    #[arg(long, default_value_t = 0.02)]
    pub mu_water: f64,
    /// Phantom voxels per side (without --volume).
    #[arg(long, default_value_t = 128)]
    pub phantom_dims: usize,
    /// Phantom voxel size, mm (without --volume).
    #[arg(long, default_value_t = 1.5)]
    pub phantom_voxel_mm: f64,
    /// Detector pixels per side.
    #[arg(long, default_value_t = 128)]
    pub detector_px: usize,
    /// Detector pixel size, mm.
    #[arg(long, default_value_t = 2.0)]
    pub pixel_mm: f64,
    /// Source to isocentre, mm.
    #[arg(long, default_value_t = 850.0)]
    pub sid_mm: f64,
    /// Source to detector, mm.
    #[arg(long, default_value_t = 1020.0)]
    pub sdd_mm: f64,
    /// Uniform noise on the targets, fraction of each image's range.
    #[arg(long, default_value_t = 0.2)]
    pub noise: f64,
    /// Largest offset translation, mm [default: the protocol's, 30 or 15]. For the capture
    /// range it only sets the mix of translation and rotation.
    #[arg(long)]
    pub max_translation_mm: Option<f64>,
    /// Largest offset rotation, degrees [default: the protocol's, 18 or 14].
    #[arg(long)]
    pub max_rotation_deg: Option<f64>,
    /// Capture range: initial mTRE is spread over [0, this], mm.
    #[arg(long, default_value_t = 40.0)]
    pub capture_max_mm: f64,
    /// Width of the initial mTRE bins of the capture range, mm.
    #[arg(long, default_value_t = 2.0)]
    pub bin_mm: f64,
    /// Success: final mTRE below this, mm (van de Kraats et al.: 2 mm; below 1 mm is also
    /// reported).
    #[arg(long, default_value_t = 2.0)]
    pub success_mm: f64,
    /// Pyramid levels.
    #[arg(long, default_value_t = 3)]
    pub levels: usize,
    /// The similarity measure and the MRF's settings.
    #[command(flatten)]
    pub method: MethodArgs,
}

/// Arguments of `fluoreg experiment merge`.
#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The shard folders (each made by a protocol subcommand with --shard).
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// The merged experiment's folder.
    #[arg(long)]
    pub out: PathBuf,
}

fn parse_shard(text: &str) -> Result<(usize, usize), String> {
    let err = || format!("expected I/N with 1 <= I <= N (e.g. 2/4), got {text:?}");
    let (i, n) = text.split_once('/').ok_or_else(err)?;
    let (i, n): (usize, usize) = (
        i.trim().parse().map_err(|_| err())?,
        n.trim().parse().map_err(|_| err())?,
    );
    if i == 0 || i > n {
        return Err(err());
    }
    Ok((i, n))
}

/// Everything that decides an experiment's cases and methods: shards of one experiment and a
/// resumed experiment must agree on all of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Config {
    protocol: String,
    runs: usize,
    seed: u64,
    optimizers: Vec<MethodArg>,
    volume: String,
    volume_downsample: usize,
    mu_water: f64,
    phantom_dims: usize,
    phantom_voxel_mm: f64,
    detector_px: usize,
    pixel_mm: f64,
    sid_mm: f64,
    sdd_mm: f64,
    noise: f64,
    max_translation_mm: f64,
    max_rotation_deg: f64,
    capture_max_mm: f64,
    bin_mm: f64,
    success_mm: f64,
    levels: usize,
    metric: String,
    labels: usize,
    alpha: f64,
    mrf_solver: String,
    mrf_rule: String,
}

/// `experiment.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Manifest {
    fluoreg_version: String,
    config: Config,
    /// `[i, n]`, 1-based; absent for a whole (or merged) experiment.
    shard: Option<(usize, usize)>,
}

/// One line of `runs.jsonl`: one optimiser on one case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct RunRecord {
    run: usize,
    optimizer: MethodArg,
    /// The experiment seed; the case is stream `run` of ChaCha8(seed).
    seed: u64,
    /// The true pose's parameters (mm, degrees); registration starts at the identity.
    offset: [f64; 6],
    initial_tre_mm: f64,
    /// Per view (AP, then lateral), pixels.
    initial_pe_px: Vec<f64>,
    final_tre_mm: f64,
    final_pe_px: Vec<f64>,
    success: bool,
    found: [f64; 6],
    final_cost: f64,
    cost_evaluations: usize,
    drr_count: usize,
    wall_s: f64,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

impl RunRecord {
    fn outcome(&self) -> RunOutcome {
        RunOutcome {
            initial_tre_mm: self.initial_tre_mm,
            final_tre_mm: self.final_tre_mm,
            final_pe_px: mean(&self.final_pe_px),
            wall_s: self.wall_s,
        }
    }
}

fn config_from(protocol: Protocol, args: &ExperimentArgs) -> Config {
    let (t, r) = protocol.default_offsets();
    Config {
        protocol: protocol.name().into(),
        runs: args.runs,
        seed: args.seed,
        optimizers: args.optimizers.clone(),
        volume: args
            .volume
            .as_ref()
            .map_or_else(|| "phantom".into(), |p| p.display().to_string()),
        volume_downsample: args.volume_downsample,
        mu_water: args.mu_water,
        phantom_dims: args.phantom_dims,
        phantom_voxel_mm: args.phantom_voxel_mm,
        detector_px: args.detector_px,
        pixel_mm: args.pixel_mm,
        sid_mm: args.sid_mm,
        sdd_mm: args.sdd_mm,
        noise: args.noise,
        max_translation_mm: args.max_translation_mm.unwrap_or(t),
        max_rotation_deg: args.max_rotation_deg.unwrap_or(r),
        capture_max_mm: args.capture_max_mm,
        bin_mm: args.bin_mm,
        success_mm: args.success_mm,
        levels: args.levels,
        metric: args.method.metric.to_string(),
        labels: args.method.labels,
        alpha: args.method.alpha,
        mrf_solver: format!("{:?}", args.method.mrf_solver).to_lowercase(),
        mrf_rule: format!("{:?}", args.method.mrf_rule).to_lowercase(),
    }
}

fn plan_from(config: &Config) -> Result<CasePlan> {
    let protocol = Protocol::from_name(&config.protocol)
        .ok_or_else(|| anyhow!("protocol: unknown name {:?}", config.protocol))?;
    let plan = CasePlan {
        protocol,
        seed: config.seed,
        max_translation_mm: config.max_translation_mm,
        max_rotation_deg: config.max_rotation_deg,
        noise_fraction: config.noise,
        capture_max_mm: config.capture_max_mm,
        bin_mm: config.bin_mm,
    };
    plan.validate()?;
    Ok(plan)
}

fn optimizer_choice(method: MethodArg, args: &ExperimentArgs) -> OptimizerChoice {
    match method {
        MethodArg::Mrf => args.method.mrf(),
        MethodArg::Simplex => OptimizerChoice::NelderMead,
        MethodArg::Powell => OptimizerChoice::Powell,
        MethodArg::Cmaes => OptimizerChoice::cmaes(),
    }
}

/// Run a subcommand.
pub fn run(command: &ExperimentCommand) -> Result<()> {
    match command {
        ExperimentCommand::TwoView(args) => run_protocol(Protocol::TwoView, args),
        ExperimentCommand::OneView(args) => run_protocol(Protocol::OneView, args),
        ExperimentCommand::CaptureRange(args) => run_protocol(Protocol::CaptureRange, args),
        ExperimentCommand::Merge(args) => merge(args),
    }
}

fn check_args(args: &ExperimentArgs) -> Result<()> {
    if args.runs == 0 {
        bail!("--runs: expected at least 1");
    }
    if args.optimizers.is_empty() {
        bail!("--optimizers: expected at least one of mrf, simplex, powell, cmaes");
    }
    if !(args.noise.is_finite() && (0.0..=1.0).contains(&args.noise)) {
        bail!("--noise: expected a fraction in [0, 1], got {}", args.noise);
    }
    if !(args.success_mm.is_finite() && args.success_mm > 0.0) {
        bail!(
            "--success-mm: expected a distance > 0, got {}",
            args.success_mm
        );
    }
    if args.threads == Some(0) || args.jobs == 0 {
        bail!("--threads and --jobs: expected at least 1");
    }
    let positive = [
        ("--phantom-voxel-mm", args.phantom_voxel_mm),
        ("--pixel-mm", args.pixel_mm),
        ("--sid-mm", args.sid_mm),
        ("--sdd-mm", args.sdd_mm),
        ("--mu-water", args.mu_water),
    ];
    for (name, value) in positive {
        if !(value.is_finite() && value > 0.0) {
            bail!("{name}: expected a finite value > 0, got {value}");
        }
    }
    if args.sdd_mm <= args.sid_mm {
        bail!(
            "--sdd-mm: expected the detector beyond the isocentre (> --sid-mm = {}), got {}",
            args.sid_mm,
            args.sdd_mm
        );
    }
    if args.phantom_dims < 8 || args.detector_px < 8 {
        bail!("--phantom-dims and --detector-px: expected at least 8");
    }
    Ok(())
}

fn build_setup(args: &ExperimentArgs) -> Result<TwoViewSetup> {
    let volume = match &args.volume {
        None => head_phantom(&PhantomOptions {
            seed: 0,
            dims: [args.phantom_dims; 3],
            voxel_mm: args.phantom_voxel_mm,
        })?,
        Some(path) => {
            let hu = fluoreg_io::read_volume(path, None)?;
            let conversion = HuToMu {
                mu_water: args.mu_water as f32,
                ..HuToMu::default()
            };
            let mut mu = conversion.apply(&hu);
            drop(hu);
            for _ in 0..args.volume_downsample {
                mu = downsample_volume(&mu)?;
            }
            centred_on_origin(mu)
        }
    };
    let setup = TwoViewSetup::from_volume(
        volume,
        args.sid_mm,
        args.sdd_mm,
        args.detector_px,
        args.pixel_mm,
    )?;
    let g = &setup.volume.grid;
    eprintln!(
        "volume: {} ({} x {} x {} voxels of {:.2} x {:.2} x {:.2} mm); detector {} x {} px of {} mm",
        args.volume
            .as_ref()
            .map_or_else(|| "built-in phantom".into(), |p| p.display().to_string()),
        g.dims[0],
        g.dims[1],
        g.dims[2],
        g.spacing_mm[0],
        g.spacing_mm[1],
        g.spacing_mm[2],
        args.detector_px,
        args.detector_px,
        args.pixel_mm
    );
    Ok(setup)
}

const MANIFEST: &str = "experiment.json";
const RUNS: &str = "runs.jsonl";

fn read_manifest(dir: &Path) -> Result<Manifest> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path)
        .with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| {
        format!(
            "{}: expected an experiment manifest written by fluoreg",
            path.display()
        )
    })
}

fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<()> {
    let value = serde_json::to_value(manifest)?;
    fluoreg_io::write_json(&dir.join(MANIFEST), &value)?;
    Ok(())
}

/// The finished runs in `path`, and the byte length of its complete lines. A last line
/// without its newline, or one that does not parse, is what an interruption leaves: it is not
/// counted (`--resume` cuts it off). A bad line before the last is an error.
fn read_runs(path: &Path) -> Result<(Vec<RunRecord>, u64)> {
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let mut reader = BufReader::new(file);
    let (mut records, mut good_len, mut line_no) = (Vec::new(), 0u64, 0usize);
    let mut pending_error: Option<anyhow::Error> = None;
    loop {
        let mut line = String::new();
        let n = reader
            .read_line(&mut line)
            .with_context(|| format!("cannot read {}", path.display()))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        if let Some(e) = pending_error.take() {
            return Err(e);
        }
        let complete = line.ends_with('\n');
        match serde_json::from_str::<RunRecord>(line.trim_end()) {
            Ok(r) if complete => {
                records.push(r);
                good_len += n as u64;
            }
            Ok(_) => {}
            Err(e) => {
                pending_error = Some(anyhow!(
                    "{} line {line_no}: expected a run record: {e}",
                    path.display()
                ))
            }
        }
    }
    Ok((records, good_len))
}

fn run_protocol(protocol: Protocol, args: &ExperimentArgs) -> Result<()> {
    check_args(args)?;
    let config = config_from(protocol, args);
    let plan = plan_from(&config)?;
    let options: Vec<(MethodArg, RegistrationOptions)> = args
        .optimizers
        .iter()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .map(|&m| {
            let options = RegistrationOptions::default()
                .with_levels(args.levels)
                .with_metric(args.method.metric.clone())
                .with_optimizer(optimizer_choice(m, args));
            options.validate()?;
            Ok((m, options))
        })
        .collect::<Result<_>>()?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("fluoreg-experiment-{}", protocol.name())));
    let manifest = Manifest {
        fluoreg_version: env!("CARGO_PKG_VERSION").into(),
        config,
        shard: args.shard,
    };
    let runs_path = out.join(RUNS);
    let manifest_path = out.join(MANIFEST);
    let mut done = Vec::new();
    if manifest_path.exists() {
        if !args.resume {
            bail!(
                "{} already holds an experiment: pass --resume to continue it, or choose another --out",
                out.display()
            );
        }
        let old = read_manifest(&out)?;
        if old.config != manifest.config || old.shard != manifest.shard {
            bail!(
                "{}: the experiment there was made with other settings; --resume needs the same \
                 ones (stored: {}; given: {})",
                manifest_path.display(),
                serde_json::to_string(&(old.config, old.shard))?,
                serde_json::to_string(&(&manifest.config, manifest.shard))?
            );
        }
        let (records, good_len) = read_runs(&runs_path)?;
        let file = OpenOptions::new()
            .write(true)
            .open(&runs_path)
            .or_else(|_| File::create(&runs_path))
            .with_context(|| format!("cannot open {}", runs_path.display()))?;
        file.set_len(good_len)
            .with_context(|| format!("cannot cut the partial line of {}", runs_path.display()))?;
        done = records;
        eprintln!(
            "resuming {}: {} runs already done",
            out.display(),
            done.len()
        );
    } else {
        std::fs::create_dir_all(&out)
            .with_context(|| format!("cannot create the output folder {}", out.display()))?;
        if runs_path.exists() {
            bail!(
                "{} has runs but no {MANIFEST}: expected an empty folder or an experiment",
                out.display()
            );
        }
        write_manifest(&out, &manifest)?;
    }

    let (shard_i, shard_n) = args.shard.unwrap_or((1, 1));
    let finished: BTreeSet<(usize, MethodArg)> =
        done.iter().map(|r| (r.run, r.optimizer)).collect();
    let todo: Vec<(usize, Vec<MethodArg>)> = (0..args.runs)
        .filter(|k| k % shard_n == shard_i - 1)
        .map(|k| {
            let methods = options
                .iter()
                .map(|(m, _)| *m)
                .filter(|m| !finished.contains(&(k, *m)))
                .collect::<Vec<_>>();
            (k, methods)
        })
        .filter(|(_, m)| !m.is_empty())
        .collect();
    let total: usize = todo.iter().map(|(_, m)| m.len()).sum();

    let setup = build_setup(args)?;
    let points = experiment_points(&setup);
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let render_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let case_pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.jobs)
        .build()?;
    eprintln!(
        "{} experiment: runs {} of shard {shard_i}/{shard_n}, {} registrations to do, {} at \
         once on {threads} threads",
        protocol.name(),
        args.runs,
        total,
        args.jobs
    );

    let writer = Mutex::new(
        OpenOptions::new()
            .create(true)
            .append(true)
            .open(&runs_path)
            .with_context(|| format!("cannot open {}", runs_path.display()))?,
    );
    let bar = ProgressBar::new(total as u64);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} registrations [{elapsed} < {eta}] {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let started = Instant::now();
    let finished_count = std::sync::atomic::AtomicUsize::new(0);
    let work = |(k, methods): &(usize, Vec<MethodArg>)| -> Result<Vec<RunRecord>> {
        let case = render_pool.install(|| experiment_case(&setup, &plan, &points, *k));
        let truth = case.truth.world_from_ct();
        let start = case.start.world_from_ct();
        let initial_tre_mm = mean_tre(&truth, &start, &points);
        let pe = |found: &nalgebra::Isometry3<f64>| -> Vec<f64> {
            case.views
                .iter()
                .map(|v| mean_projection_error(&v.camera, &truth, found, &points))
                .collect()
        };
        let initial_pe_px = pe(&start);
        let mut records = Vec::new();
        for method in methods {
            let opts = &options.iter().find(|(m, _)| m == method).expect("listed").1;
            let result = render_pool
                .install(|| register(&setup.volume, &case.views, &case.start, opts, &mut |_| {}))?;
            let found = result.pose.world_from_ct();
            let final_tre_mm = mean_tre(&truth, &found, &points);
            let record = RunRecord {
                run: *k,
                optimizer: *method,
                seed: plan.seed,
                offset: case.truth.params,
                initial_tre_mm,
                initial_pe_px: initial_pe_px.clone(),
                final_tre_mm,
                final_pe_px: pe(&found),
                success: final_tre_mm < args.success_mm,
                found: result.pose.params,
                final_cost: result.final_cost,
                cost_evaluations: result.cost_evaluations,
                drr_count: result.drr_count,
                wall_s: result.wall_s,
            };
            {
                let mut file = writer.lock().map_err(|_| anyhow!("writer poisoned"))?;
                let mut line = serde_json::to_string(&record)?;
                line.push('\n');
                file.write_all(line.as_bytes())
                    .and_then(|_| file.sync_data())
                    .with_context(|| format!("cannot append to {}", runs_path.display()))?;
            }
            let n = finished_count.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
            let message = format!(
                "run {k} {}: {initial_tre_mm:.2} -> {final_tre_mm:.3} mm in {:.1} s",
                method.name(),
                result.wall_s
            );
            bar.inc(1);
            if bar.is_hidden() {
                let elapsed = started.elapsed().as_secs_f64();
                eprintln!(
                    "[{n}/{total}] {message} (ETA {:.0} s)",
                    elapsed / n as f64 * (total - n) as f64
                );
            } else {
                bar.set_message(message);
            }
            records.push(record);
        }
        Ok(records)
    };
    // One job at a time goes in run order; more go through their own pool.
    let per_case: Vec<Vec<RunRecord>> = if args.jobs == 1 {
        todo.iter().map(work).collect::<Result<_>>()?
    } else {
        case_pool.install(|| todo.par_iter().map(work).collect::<Result<_>>())?
    };
    let new_records: Vec<RunRecord> = per_case.into_iter().flatten().collect();
    bar.finish_and_clear();
    eprintln!(
        "{} registrations in {:.1} s",
        new_records.len(),
        started.elapsed().as_secs_f64()
    );
    let mut all = done;
    all.extend(new_records);
    report(&out, &manifest.config, &all)
}

fn merge(args: &MergeArgs) -> Result<()> {
    let mut config: Option<Config> = None;
    let mut records: BTreeMap<(usize, MethodArg), RunRecord> = BTreeMap::new();
    for dir in &args.shards {
        let manifest = read_manifest(dir)?;
        match &config {
            None => config = Some(manifest.config.clone()),
            Some(c) if *c != manifest.config => bail!(
                "{}: its settings differ from {}'s; only shards of one experiment merge",
                dir.join(MANIFEST).display(),
                args.shards[0].join(MANIFEST).display()
            ),
            Some(_) => {}
        }
        let (runs, _) = read_runs(&dir.join(RUNS))?;
        for r in runs {
            match records.get(&(r.run, r.optimizer)) {
                Some(old) if old.final_tre_mm != r.final_tre_mm || old.offset != r.offset => bail!(
                    "{}: run {} ({}) disagrees with the same run in another shard",
                    dir.join(RUNS).display(),
                    r.run,
                    r.optimizer.name()
                ),
                _ => {
                    records.insert((r.run, r.optimizer), r);
                }
            }
        }
    }
    let config = config.ok_or_else(|| anyhow!("no shard folders given"))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create the output folder {}", args.out.display()))?;
    let all: Vec<RunRecord> = records.into_values().collect();
    write_manifest(
        &args.out,
        &Manifest {
            fluoreg_version: env!("CARGO_PKG_VERSION").into(),
            config: config.clone(),
            shard: None,
        },
    )?;
    let mut text = String::new();
    for r in &all {
        text.push_str(&serde_json::to_string(r)?);
        text.push('\n');
    }
    fluoreg_io::atomic_write(&args.out.join(RUNS), |w| w.write_all(text.as_bytes()))?;
    report(&args.out, &config, &all)
}

/// Summary statistics, table and plots of a set of runs, written into `out`.
fn report(out: &Path, config: &Config, records: &[RunRecord]) -> Result<()> {
    // One order, whatever order the runs finished in, so that sums round the same way.
    let mut records = records.to_vec();
    records.sort_by_key(|r| (r.run, r.optimizer));
    let records = &records[..];
    let expected = config.runs * config.optimizers.iter().collect::<BTreeSet<_>>().len();
    if records.len() < expected {
        eprintln!(
            "note: {} of the experiment's {expected} registrations are here (a shard, or \
             runs still missing); the summary covers those",
            records.len()
        );
    }
    let mut by_method: BTreeMap<MethodArg, Vec<&RunRecord>> = BTreeMap::new();
    for r in records {
        by_method.entry(r.optimizer).or_default().push(r);
    }
    let summaries: Vec<(MethodArg, Summary, f64)> = by_method
        .iter()
        .map(|(m, rs)| {
            let outcomes: Vec<RunOutcome> = rs.iter().map(|r| r.outcome()).collect();
            let drrs: Vec<f64> = rs.iter().map(|r| r.drr_count as f64).collect();
            (
                *m,
                summarize(&outcomes, config.success_mm, config.bin_mm),
                fluoreg::eval::experiment::median(&drrs),
            )
        })
        .collect();
    let one_view = config.protocol == Protocol::OneView.name();
    let mut table = format!(
        "| optimiser | runs | success (< {s} mm) | < 1 mm | mean final TRE (successes) | \
         median final TRE (successes) |{pe} capture range | median time | median DRRs |\n\
         | --- | --- | --- | --- | --- | --- |{pe_sep} --- | --- | --- |\n",
        s = config.success_mm,
        pe = if one_view {
            " median PE (successes) |"
        } else {
            ""
        },
        pe_sep = if one_view { " --- |" } else { "" },
    );
    for (m, s, drrs) in &summaries {
        table.push_str(&format!(
            "| {} | {} | {} ({:.0} %) | {} | {:.3} mm | {:.3} mm |{} {:.0} mm | {:.1} s | {:.0} |\n",
            m.name(),
            s.runs,
            s.successes,
            100.0 * s.successes as f64 / s.runs.max(1) as f64,
            s.successes_below_1mm,
            s.mean_success_tre_mm,
            s.median_success_tre_mm,
            if one_view {
                format!(" {:.3} px |", s.median_success_pe_px)
            } else {
                String::new()
            },
            s.capture_range_mm,
            s.median_wall_s,
            drrs
        ));
    }
    let initial: Vec<f64> = records.iter().map(|r| r.initial_tre_mm).collect();
    let heading = format!(
        "{} experiment, volume {}, seed {}: initial mTRE {:.1} .. {:.1} mm (median {:.1} mm); \
         capture range = last {} mm bin of initial mTRE up to which >= 95 % succeed\n\n",
        config.protocol,
        config.volume,
        config.seed,
        initial.iter().copied().fold(f64::INFINITY, f64::min),
        initial.iter().copied().fold(0.0, f64::max),
        fluoreg::eval::experiment::median(&initial),
        config.bin_mm
    );
    print!("{heading}{table}");
    fluoreg_io::atomic_write(&out.join("summary.md"), |w| {
        w.write_all(heading.as_bytes())?;
        w.write_all(table.as_bytes())
    })?;
    let json = serde_json::json!({
        "protocol": config.protocol,
        "success_mm": config.success_mm,
        "bin_mm": config.bin_mm,
        "registrations": records.len(),
        "optimizers": summaries.iter().map(|(m, s, drrs)| serde_json::json!({
            "optimizer": m.name(),
            "runs": s.runs,
            "successes": s.successes,
            "successes_below_1mm": s.successes_below_1mm,
            "mean_success_tre_mm": finite_or_null(s.mean_success_tre_mm),
            "median_success_tre_mm": finite_or_null(s.median_success_tre_mm),
            "median_success_pe_px": finite_or_null(s.median_success_pe_px),
            "capture_range_mm": s.capture_range_mm,
            "median_wall_s": s.median_wall_s,
            "median_drr_count": drrs,
            "success_by_bin": success_by_bin(
                &by_method[m].iter().map(|r| r.outcome()).collect::<Vec<_>>(),
                config.success_mm,
                config.bin_mm,
            ).iter().map(|b| serde_json::json!({
                "lo_mm": b.lo_mm, "hi_mm": b.hi_mm, "runs": b.runs, "successes": b.successes,
            })).collect::<Vec<_>>(),
        })).collect::<Vec<_>>(),
    });
    fluoreg_io::write_json(&out.join("summary.json"), &json)?;
    write_plots(out, config, &by_method)?;
    eprintln!("wrote {}", out.display());
    Ok(())
}

fn finite_or_null(v: f64) -> serde_json::Value {
    if v.is_finite() {
        serde_json::json!(v)
    } else {
        serde_json::Value::Null
    }
}

fn write_plots(
    out: &Path,
    config: &Config,
    by_method: &BTreeMap<MethodArg, Vec<&RunRecord>>,
) -> Result<()> {
    let series = |f: &dyn Fn(&RunRecord) -> Option<(f64, f64)>| -> Vec<Series> {
        by_method
            .iter()
            .map(|(m, rs)| Series {
                name: m.name().into(),
                points: rs.iter().filter_map(|r| f(r)).collect(),
            })
            .collect()
    };
    let title = format!("{} ({})", config.protocol, config.volume_name());
    save_plot(
        &out.join("tre_scatter"),
        &Plot::Scatter {
            title: format!("Initial vs final mTRE, {title}"),
            x_label: "initial mTRE (mm)".into(),
            y_label: "final mTRE (mm)".into(),
            series: series(&|r| Some((r.initial_tre_mm, r.final_tre_mm))),
            diagonal: true,
            y_max: None,
        },
    )?;
    save_plot(
        &out.join("tre_scatter_successes"),
        &Plot::Scatter {
            title: format!("Successes (final mTRE < {} mm), {title}", config.success_mm),
            x_label: "initial mTRE (mm)".into(),
            y_label: "final mTRE (mm)".into(),
            series: series(&|r| {
                (r.final_tre_mm < config.success_mm).then_some((r.initial_tre_mm, r.final_tre_mm))
            }),
            diagonal: false,
            y_max: Some(config.success_mm),
        },
    )?;
    if config.protocol == Protocol::OneView.name() {
        save_plot(
            &out.join("pe_scatter"),
            &Plot::Scatter {
                title: format!("Initial vs final projection error, {title}"),
                x_label: "initial PE (px)".into(),
                y_label: "final PE (px)".into(),
                series: series(&|r| Some((mean(&r.initial_pe_px), mean(&r.final_pe_px)))),
                diagonal: true,
                y_max: None,
            },
        )?;
    }
    let rates: Vec<Series> = by_method
        .iter()
        .map(|(m, rs)| {
            let outcomes: Vec<RunOutcome> = rs.iter().map(|r| r.outcome()).collect();
            Series {
                name: m.name().into(),
                points: success_by_bin(&outcomes, config.success_mm, config.bin_mm)
                    .iter()
                    .filter(|b| b.runs > 0)
                    .map(|b| {
                        (
                            0.5 * (b.lo_mm + b.hi_mm),
                            100.0 * b.successes as f64 / b.runs as f64,
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    save_plot(
        &out.join("success_by_bin"),
        &Plot::Rate {
            title: format!(
                "Success (final mTRE < {} mm) per {} mm bin, {title}",
                config.success_mm, config.bin_mm
            ),
            x_label: "initial mTRE (mm), bin centre".into(),
            y_label: "success rate (%)".into(),
            series: rates,
        },
    )?;
    Ok(())
}

impl Config {
    fn volume_name(&self) -> String {
        Path::new(&self.volume)
            .file_name()
            .map_or_else(|| self.volume.clone(), |n| n.to_string_lossy().into_owned())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_parse_and_bad_ones_are_refused() {
        assert_eq!(parse_shard("2/4"), Ok((2, 4)));
        for bad in ["0/4", "5/4", "2", "a/b", "1/0"] {
            assert!(parse_shard(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_partial_last_line_is_not_a_run_but_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.jsonl");
        let record = RunRecord {
            run: 3,
            optimizer: MethodArg::Mrf,
            seed: 1,
            offset: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            initial_tre_mm: 10.0,
            initial_pe_px: vec![4.0, 5.0],
            final_tre_mm: 0.5,
            final_pe_px: vec![0.1, 0.2],
            success: true,
            found: [0.0; 6],
            final_cost: -0.9,
            cost_evaluations: 10,
            drr_count: 20,
            wall_s: 1.5,
        };
        let line = serde_json::to_string(&record).unwrap() + "\n";
        std::fs::write(&path, format!("{line}{line}{}", &line[..20])).unwrap();
        let (runs, len) = read_runs(&path).unwrap();
        assert_eq!(runs, vec![record.clone(), record.clone()]);
        assert_eq!(len, 2 * line.len() as u64);
        std::fs::write(&path, format!("{line}garbage\n{line}")).unwrap();
        let err = read_runs(&path).unwrap_err().to_string();
        assert!(err.contains("line 2"), "{err}");
        assert!((record.outcome().final_pe_px - 0.15).abs() < 1e-12);
    }
}
