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
//!
//! `mod.rs` holds the command line; `store.rs` the files (settings, run records, resume and
//! merge); `runner.rs` the registrations; `summary.rs` the table and plots.

mod runner;
mod store;
mod summary;
mod tracking;

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use fluoreg::eval::experiment::Protocol;
use std::path::PathBuf;

use crate::method::{parse_text, usage, MethodArgs};
use fluoreg::OptimizerChoice;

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
    /// No start: truths drawn over a search region (any roll, head- or feet-first,
    /// translations within 100 mm by default), registered by the global search and by the
    /// multi-start baseline (--multistart); success per roll bin and orientation.
    Global(Box<ExperimentArgs>),
    /// Seeded sequences (irregular breathing, a drift, optionally a jump) followed frame by
    /// frame by `fluoreg track`'s tracker, the first frame and re-acquisitions registered by
    /// each optimiser: error per frame, latency at the frame rate, losses and recoveries.
    Tracking(Box<tracking::TrackingArgs>),
    /// Join the runs of several shard folders into one summary and one set of plots.
    Merge(MergeArgs),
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
    /// Optimisers to compare: mrf, mrf-paper (the paper's schedule whatever --mrf-schedule
    /// says), simplex, powell, cmaes (comma-separated).
    #[arg(long, value_delimiter = ',', default_value = "mrf,simplex", value_parser = parse_text::<OptimizerChoice>)]
    pub optimizers: Vec<OptimizerChoice>,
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
    /// phantom; its grid centre is put on the isocentre and HU become mu with --mu-water
    /// (`mu = mu_water (1 + HU / 1000)`, clamped at 0).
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
    #[arg(long, default_value_t = fluoreg::REFERENCE_SID_MM)]
    pub sid_mm: f64,
    /// Source to detector, mm.
    #[arg(long, default_value_t = fluoreg::REFERENCE_SDD_MM)]
    pub sdd_mm: f64,
    /// Targets: drr (DRRs with --noise uniform noise, the paper's) or realistic (radiographs
    /// from `fluoreg simulate`'s simulator with the --kvp ... --xray-output settings, masked
    /// by what their pixels show; --noise is not used).
    #[arg(long, default_value = "drr", value_parser = parse_text::<Targets>)]
    pub targets: Targets,
    /// The realistic targets' simulator.
    #[command(flatten)]
    pub xray: crate::simulate::XrayArgs,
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
    /// The MRF's label counts of a (labels, alpha) grid, the paper's robustness study: with
    /// --grid-alphas, the MRF runs once per pair (e.g. `--grid-labels 3,5,7,9,11
    /// --grid-alphas 0.5,0.6,0.7,0.8,0.9`).
    #[arg(long, value_delimiter = ',')]
    pub grid_labels: Vec<usize>,
    /// The grid's range shrink factors.
    #[arg(long, value_delimiter = ',')]
    pub grid_alphas: Vec<f64>,
    /// The method settings.
    #[command(flatten)]
    pub method: MethodArgs,
    /// Global protocol: views, 1 (AP) or 2 (AP and lateral) [default: 2].
    #[arg(long)]
    pub views: Option<usize>,
    /// Global protocol: the fraction of runs whose truth is drawn just outside the region
    /// (they must not come back `ok`).
    #[arg(long, default_value_t = 0.0)]
    pub outside_region: f64,
    /// Global protocol: the multi-start baselines, one per optimiser (comma-separated;
    /// `none` for no baseline).
    #[arg(long, value_delimiter = ',', default_value = "cmaes")]
    pub multistart: Vec<String>,
    /// Global protocol: the region the truths are drawn from and searched.
    #[command(flatten)]
    pub region: crate::method::RegionArgs,
}

fluoreg::closed_choice! {
    /// What an experiment's targets are (a closed choice).
    pub enum Targets as "targets" {
        /// DRRs with uniform noise (the paper's).
        Drr = "drr",
        /// Realistic radiographs (`fluoreg::simulate`).
        Realistic = "realistic",
    }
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
    /// Merge even when runs are missing (a shard not given, or one that has not finished):
    /// without it such a merge is refused (exit 1) and names what is missing.
    #[arg(long)]
    pub allow_partial: bool,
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

/// Run a subcommand.
pub fn run(command: &ExperimentCommand) -> Result<()> {
    match command {
        ExperimentCommand::TwoView(args) => runner::run_protocol(Protocol::TwoView, args),
        ExperimentCommand::OneView(args) => runner::run_protocol(Protocol::OneView, args),
        ExperimentCommand::CaptureRange(args) => runner::run_protocol(Protocol::CaptureRange, args),
        ExperimentCommand::Global(args) => runner::run_protocol(Protocol::Global, args),
        ExperimentCommand::Tracking(args) => tracking::run(args),
        ExperimentCommand::Merge(args) => store::merge(args),
    }
}

pub(super) fn check_args(args: &ExperimentArgs) -> Result<()> {
    check_values(args).map_err(|e| usage(e.to_string()))
}

fn check_values(args: &ExperimentArgs) -> Result<()> {
    if args.runs == 0 {
        bail!("--runs: expected at least 1");
    }
    if args.grid_labels.is_empty() != args.grid_alphas.is_empty() {
        bail!("--grid-labels and --grid-alphas: expected both or neither");
    }
    if !args.grid_labels.is_empty() && !args.optimizers.contains(&OptimizerChoice::Mrf) {
        bail!("--grid-labels: the grid is the MRF's; expected mrf among --optimizers");
    }
    if args.optimizers.is_empty() {
        bail!("--optimizers: expected at least one of mrf, simplex, powell, cmaes");
    }
    if args.targets == Targets::Realistic {
        args.xray.settings()?;
    }
    for m in args.multistart.iter().filter(|m| m.as_str() != "none") {
        m.parse::<OptimizerChoice>()
            .map_err(|e| anyhow::anyhow!("--multistart: {e} (or none)"))?;
    }
    args.region.region(&fluoreg::SearchRegion::default())?;
    if args.views.is_some_and(|v| !(1..=2).contains(&v)) {
        bail!("--views: expected 1 (AP) or 2 (AP and lateral)");
    }
    if !(args.outside_region.is_finite() && (0.0..=1.0).contains(&args.outside_region)) {
        bail!(
            "--outside-region: expected a fraction in [0, 1], got {}",
            args.outside_region
        );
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
    for (name, mm) in [
        ("--phantom-voxel-mm", args.phantom_voxel_mm),
        ("--pixel-mm", args.pixel_mm),
    ] {
        fluoreg::check_spacing(name, mm)?;
    }
    let limits = fluoreg::Limits::current();
    if args.runs as u64 > limits.max_runs {
        return Err(crate::method::usage(format!(
            "--runs: expected at most {} (the `runs` limit; `--limit runs=N` raises it), got {}",
            limits.max_runs, args.runs
        )));
    }
    limits.volume("--phantom-dims", &[args.phantom_dims; 3], 4)?;
    limits.image("--detector-px", &[args.detector_px; 2], 4)?;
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
}
