//! The registrations of an experiment: the setup, the cases, in parallel or in order, each
//! record appended as it ends.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use fluoreg::eval::experiment::{experiment_case, experiment_points, CasePlan, Protocol};
use fluoreg::eval::protocol::TwoViewSetup;
use fluoreg::eval::score;
use fluoreg::geometry::centred_on_origin;
use fluoreg::pyramid::downsample_volume;
use fluoreg::{head_phantom, register, HuToMu, PhantomOptions, RegistrationOptions};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use fluoreg_io::experiment::{
    plan_from, read_manifest, read_runs, write_manifest, Config, GridPoint, Manifest, Method,
    RunRecord, MANIFEST, RUNS,
};

use super::store::config_from;
use super::{check_args, ExperimentArgs};
use crate::method::usage;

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
    tell!(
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

/// The experiment's methods (`Config::methods`), each with its settings: the command line's,
/// with the method's optimiser and, for a grid point, its labels and alpha (checked).
fn methods_of(
    args: &ExperimentArgs,
    config: &Config,
) -> Result<Vec<(Method, RegistrationOptions)>> {
    let base = args.method.options()?;
    config
        .methods()
        .into_iter()
        .map(|method| {
            let mut options = base.clone().with_optimizer(method.optimizer);
            if let Some(GridPoint { labels, alpha }) = method.grid {
                options.labels = labels;
                options.alpha = alpha;
                options
                    .validate()
                    .map_err(|e| usage(format!("--grid-*: {e}")))?;
            }
            Ok((method, options))
        })
        .collect()
}

/// Open the experiment folder: a new one gets its manifest; `--resume` checks the stored
/// settings, cuts a partial last line and returns the runs already done.
fn open_folder(out: &Path, manifest: &Manifest, resume: bool) -> Result<Vec<RunRecord>> {
    let runs_path = out.join(RUNS);
    let manifest_path = out.join(MANIFEST);
    if !manifest_path.exists() {
        std::fs::create_dir_all(out)
            .with_context(|| format!("cannot create the output folder {}", out.display()))?;
        if runs_path.exists() {
            bail!(
                "{} has runs but no {MANIFEST}: expected an empty folder or an experiment",
                out.display()
            );
        }
        write_manifest(out, manifest)?;
        return Ok(Vec::new());
    }
    if !resume {
        bail!(
            "{} already holds an experiment: pass --resume to continue it, or choose another --out",
            out.display()
        );
    }
    let old = read_manifest(out)?;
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
    tell!(
        "resuming {}: {} runs already done",
        out.display(),
        records.len()
    );
    Ok(records)
}

/// The cases of this shard with the methods each still needs.
fn work_to_do(
    args: &ExperimentArgs,
    methods: &[(Method, RegistrationOptions)],
    done: &[RunRecord],
) -> Vec<(usize, Vec<Method>)> {
    let (shard_i, shard_n) = args.shard.unwrap_or((1, 1));
    let finished: BTreeSet<(usize, Method)> = done.iter().map(|r| (r.run, r.method())).collect();
    (0..args.runs)
        .filter(|k| k % shard_n == shard_i - 1)
        .map(|k| {
            let todo = methods
                .iter()
                .map(|(m, _)| *m)
                .filter(|m| !finished.contains(&(k, *m)))
                .collect::<Vec<_>>();
            (k, todo)
        })
        .filter(|(_, m)| !m.is_empty())
        .collect()
}

/// What every registration of an experiment shares.
struct Study<'a> {
    args: &'a ExperimentArgs,
    setup: TwoViewSetup,
    plan: CasePlan,
    points: Vec<nalgebra::Point3<f64>>,
    methods: Vec<(Method, RegistrationOptions)>,
    render_pool: rayon::ThreadPool,
    writer: Mutex<File>,
    runs_path: PathBuf,
    progress: Progress,
}

/// The progress bar (or, without a terminal, one line per registration) and its counts.
struct Progress {
    bar: ProgressBar,
    total: usize,
    finished: AtomicUsize,
    started: Instant,
}

impl Progress {
    fn new(total: usize) -> Self {
        let bar = ProgressBar::new(total as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "{bar:30} {pos}/{len} registrations [{elapsed} < {eta}] {msg}",
            )
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        Self {
            bar,
            total,
            finished: AtomicUsize::new(0),
            started: Instant::now(),
        }
    }

    fn one_done(&self, message: String) {
        let n = self.finished.fetch_add(1, Ordering::SeqCst) + 1;
        self.bar.inc(1);
        if self.bar.is_hidden() {
            let elapsed = self.started.elapsed().as_secs_f64();
            let eta = elapsed / n as f64 * (self.total - n) as f64;
            tell!("[{n}/{}] {message} (ETA {eta:.0} s)", self.total);
        } else {
            self.bar.set_message(message);
        }
    }
}

impl Study<'_> {
    /// Register case `k` with each of `methods`, appending each record as it ends.
    fn case(&self, k: usize, methods: &[Method]) -> Result<Vec<RunRecord>> {
        let case = self
            .render_pool
            .install(|| experiment_case(&self.setup, &self.plan, &self.points, k));
        let cameras = || case.views.iter().map(|v| &v.camera);
        let initial = score(&case.truth, &case.start, cameras(), &self.points);
        let mut records = Vec::new();
        for method in methods {
            let options = &self
                .methods
                .iter()
                .find(|(m, _)| m == method)
                .expect("listed")
                .1;
            let result = self.render_pool.install(|| {
                register(
                    &self.setup.volume,
                    &case.views,
                    &case.start,
                    options,
                    &mut |_| {},
                )
            })?;
            let found = score(&case.truth, &result.pose, cameras(), &self.points);
            let record = RunRecord {
                run: k,
                optimizer: method.optimizer,
                grid: method.grid,
                seed: self.plan.seed,
                offset: case.truth.params,
                initial_tre_mm: initial.tre_mm,
                initial_pe_px: initial.pe_px.clone(),
                final_tre_mm: found.tre_mm,
                final_pe_px: found.pe_px,
                success: found.tre_mm < self.args.success_mm,
                found: result.pose.params,
                final_cost: result.final_cost,
                cost_evaluations: result.cost_evaluations,
                drr_count: result.drr_count,
                wall_s: result.wall_s,
            };
            self.append(&record)?;
            self.progress.one_done(format!(
                "run {k} {}: {:.2} -> {:.3} mm in {:.1} s",
                method.name(),
                initial.tre_mm,
                found.tre_mm,
                result.wall_s
            ));
            records.push(record);
        }
        Ok(records)
    }

    /// One line appended to runs.jsonl and flushed to disk.
    fn append(&self, record: &RunRecord) -> Result<()> {
        let mut file = self.writer.lock().map_err(|_| anyhow!("writer poisoned"))?;
        let mut line = serde_json::to_string(record)?;
        line.push('\n');
        file.write_all(line.as_bytes())
            .and_then(|_| file.sync_data())
            .with_context(|| format!("cannot append to {}", self.runs_path.display()))
    }
}

/// Run a protocol subcommand.
pub(super) fn run_protocol(protocol: Protocol, args: &ExperimentArgs) -> Result<()> {
    check_args(args)?;
    let config = config_from(protocol, args);
    let plan = plan_from(&config).map_err(|e| usage(e.to_string()))?;
    let methods = methods_of(args, &config)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from(format!("fluoreg-experiment-{protocol}")));
    let manifest = Manifest {
        fluoreg_version: env!("CARGO_PKG_VERSION").into(),
        config,
        shard: args.shard,
    };
    // The volume is read (and checked) before the folder is touched, so that a bad volume
    // leaves no experiment behind.
    let setup = build_setup(args)?;
    let points = experiment_points(&setup);
    let done = open_folder(&out, &manifest, args.resume)?;
    let todo = work_to_do(args, &methods, &done);
    let total: usize = todo.iter().map(|(_, m)| m.len()).sum();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let (shard_i, shard_n) = args.shard.unwrap_or((1, 1));
    tell!(
        "{protocol} experiment: runs {} of shard {shard_i}/{shard_n}, {total} registrations to \
         do, {} at once on {threads} threads",
        args.runs,
        args.jobs
    );
    let runs_path = out.join(RUNS);
    let writer = OpenOptions::new()
        .create(true)
        .append(true)
        .open(&runs_path)
        .with_context(|| format!("cannot open {}", runs_path.display()))?;
    let study = Study {
        args,
        setup,
        plan,
        points,
        methods,
        render_pool: rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()?,
        writer: Mutex::new(writer),
        runs_path,
        progress: Progress::new(total),
    };
    let work = |(k, methods): &(usize, Vec<Method>)| study.case(*k, methods);
    // One job at a time goes in run order; more go through their own pool.
    let per_case: Vec<Vec<RunRecord>> = if args.jobs == 1 {
        todo.iter().map(work).collect::<Result<_>>()?
    } else {
        let case_pool = rayon::ThreadPoolBuilder::new()
            .num_threads(args.jobs)
            .build()?;
        case_pool.install(|| todo.par_iter().map(work).collect::<Result<_>>())?
    };
    study.progress.bar.finish_and_clear();
    let new_records: Vec<RunRecord> = per_case.into_iter().flatten().collect();
    tell!(
        "{} registrations in {:.1} s",
        new_records.len(),
        study.progress.started.elapsed().as_secs_f64()
    );
    let mut all = done;
    all.extend(new_records);
    super::summary::report(&out, &manifest.config, &all)
}
