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
use fluoreg::centred_on_origin;
use fluoreg::downsample_volume;
use fluoreg::eval::experiment::{experiment_case, experiment_points, CasePlan, Protocol};
use fluoreg::eval::score;
use fluoreg::eval::setup::TwoViewSetup;
use fluoreg::{head_phantom, register_from, HuToMu, PhantomOptions, RegistrationOptions, Start};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use fluoreg_io::experiment::{
    in_shard, plan_from, read_experiment_runs, read_manifest, write_manifest, Config, GridPoint,
    Manifest, Method, RunRecord, MANIFEST, RUNS,
};

use super::store::config_from;
use super::{check_args, ExperimentArgs};
use crate::method::usage;

/// The experiment's volume and AP + lateral setup, with the chosen targets.
pub(super) fn build_setup(args: &ExperimentArgs) -> Result<TwoViewSetup> {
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
    let setup = match args.targets {
        super::Targets::Drr => setup,
        super::Targets::Realistic => {
            let settings = args.xray.settings()?;
            tell!(
                "targets: realistic radiographs, {}",
                serde_json::to_string(&settings)?
            );
            setup.realistic(args.mu_water, &settings)?
        }
    };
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
                options.mrf_labels = labels;
                options.mrf_alpha = alpha;
                options
                    .validate()
                    .map_err(|e| usage(format!("--grid-*: {e}")))?;
            }
            Ok((method, options))
        })
        .collect()
}

/// The lock file of an experiment folder, held (an OS advisory lock) while a process runs it.
const LOCK: &str = ".fluoreg-experiment.lock";

/// A lock on an experiment folder: a second process is refused while this one runs. The OS
/// releases it when the process ends in any way (a kill included), so a lock file left by a
/// killed process is stale by construction and the next run takes it over. Dropping the guard
/// removes the file.
struct FolderLock {
    file: File,
    path: PathBuf,
}

impl FolderLock {
    fn take(out: &Path) -> Result<FolderLock> {
        let path = out.join(LOCK);
        loop {
            let file = OpenOptions::new()
                .create(true)
                .truncate(false)
                .write(true)
                .open(&path)
                .with_context(|| format!("cannot create the lock file {}", path.display()))?;
            match file.try_lock() {
                Ok(()) => {}
                Err(std::fs::TryLockError::WouldBlock) => bail!(
                    "{}: another fluoreg process is running this experiment (it holds {}); \
                     wait for it to end or choose another --out",
                    out.display(),
                    path.display()
                ),
                Err(std::fs::TryLockError::Error(e)) => {
                    return Err(e).with_context(|| format!("cannot lock {}", path.display()))
                }
            }
            // The holder before us may have removed the file after we opened it: then our lock
            // is on a deleted file, and we take the lock again on the one at `path`.
            if same_file(&file, &path) {
                let mut file = file;
                let _ = file.set_len(0);
                let _ = writeln!(file, "{}", std::process::id());
                return Ok(FolderLock { file, path });
            }
        }
    }
}

#[cfg(unix)]
fn same_file(file: &File, path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (file.metadata(), std::fs::metadata(path)) {
        (Ok(a), Ok(b)) => a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &File, path: &Path) -> bool {
    path.exists()
}

impl Drop for FolderLock {
    fn drop(&mut self) {
        // Removed while still locked, so that no other process can hold this file meanwhile.
        let _ = std::fs::remove_file(&self.path);
        let _ = self.file.unlock();
    }
}

/// Open the experiment folder (locked by the caller): a new one gets its manifest (and `true`
/// says so); `--resume` checks the stored settings, cuts a partial last line and returns the
/// runs already done, each counted once (see [`read_experiment_runs`]).
fn open_folder(out: &Path, manifest: &Manifest, resume: bool) -> Result<(Vec<RunRecord>, bool)> {
    let runs_path = out.join(RUNS);
    let manifest_path = out.join(MANIFEST);
    if !manifest_path.exists() {
        if runs_path.exists() {
            bail!(
                "{} has runs but no {MANIFEST}: expected an empty folder or an experiment",
                out.display()
            );
        }
        write_manifest(out, manifest)?;
        return Ok((Vec::new(), true));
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
    let (records, good_len, warnings) = read_experiment_runs(&runs_path, manifest)?;
    for w in warnings {
        tell!("warning: {w}");
    }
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
    Ok((records, false))
}

/// Undo a start that failed before any run was recorded: the manifest and the empty runs file
/// this process wrote, and the folder when this process made it and nothing else is in it.
fn remove_failed_start(out: &Path, made_folder: bool) {
    let runs = out.join(RUNS);
    if std::fs::metadata(&runs).is_ok_and(|m| m.len() > 0) {
        return;
    }
    let _ = std::fs::remove_file(&runs);
    let _ = std::fs::remove_file(out.join(MANIFEST));
    if made_folder {
        // Fails, as it should, when anything else is there (the lock is dropped by then).
        let _ = std::fs::remove_dir(out);
    }
}

/// The cases of this shard with the methods each still needs.
fn work_to_do(
    args: &ExperimentArgs,
    methods: &[(Method, RegistrationOptions)],
    done: &[RunRecord],
) -> Vec<(usize, Vec<Method>)> {
    let finished: BTreeSet<(usize, Method)> = done.iter().map(|r| (r.run, r.method())).collect();
    (0..args.runs)
        .filter(|&k| in_shard(args.shard, k))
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
    /// The command's cancellation token, handed to the pools' threads.
    cancel: fluoreg::Cancel,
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
        let cancelled = || {
            if self.cancel.is_cancelled() {
                Err(fluoreg::Error::Cancelled)
            } else {
                Ok(())
            }
        };
        cancelled()?;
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
            let global = self.plan.global.as_ref();
            let volume = &self.setup.volume;
            let start = match global {
                None => Start::Pose(case.start),
                Some(g) if method.multistart => Start::Multistart(g.region.clone()),
                Some(g) => Start::Global(g.region.clone()),
            };
            cancelled()?;
            let result = self.render_pool.install(|| {
                self.cancel
                    .run(|| register_from(volume, &case.views, &start, options, &mut |_| {}))
            })?;
            let truth_in_region = global.map(|g| {
                g.region
                    .contains(&case.truth, case.views.iter().map(|v| &v.camera))
            });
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
                confidence: Some(result.confidence.clone()),
                multistart: method.multistart,
                truth_in_region,
                rival: result.global.as_ref().and_then(|g| {
                    let gap = g.rival_gap?;
                    Some((gap, g.candidates.get(1)?.distance_mm))
                }),
            };
            self.append(&record)?;
            crate::signals::keep(format!(
                "{} holds every finished run ({} of them this time); the same command resumes \
                 from it",
                self.runs_path.display(),
                self.progress.finished.load(Ordering::Relaxed) + 1
            ));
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
    args.method.warn_deprecated();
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
    let made_folder = !out.exists();
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let lock = FolderLock::take(&out)?;
    let (done, fresh) = match open_folder(&out, &manifest, args.resume) {
        Ok(opened) => opened,
        Err(e) => {
            drop(lock);
            if made_folder {
                remove_failed_start(&out, true);
            }
            return Err(e);
        }
    };
    let result = run_cases(
        args,
        &out,
        &manifest,
        Prepared {
            setup,
            plan,
            points,
            methods,
        },
        done,
    );
    drop(lock);
    if result.is_err() && fresh {
        remove_failed_start(&out, made_folder);
    }
    result
}

/// What `run_cases` needs besides the arguments: the setup and the methods, checked.
struct Prepared {
    setup: TwoViewSetup,
    plan: CasePlan,
    points: Vec<nalgebra::Point3<f64>>,
    methods: Vec<(Method, RegistrationOptions)>,
}

/// The registrations still to do in the locked folder `out`, then the summary of all runs.
fn run_cases(
    args: &ExperimentArgs,
    out: &Path,
    manifest: &Manifest,
    start: Prepared,
    done: Vec<RunRecord>,
) -> Result<()> {
    let Prepared {
        setup,
        plan,
        points,
        methods,
    } = start;
    let todo = work_to_do(args, &methods, &done);
    let total: usize = todo.iter().map(|(_, m)| m.len()).sum();
    let threads = args
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    let (shard_i, shard_n) = args.shard.unwrap_or((1, 1));
    tell!(
        "{} experiment: runs {} of shard {shard_i}/{shard_n}, {total} registrations to \
         do, {} at once on {threads} threads",
        manifest.config.protocol,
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
        cancel: fluoreg::Cancel::current().unwrap_or_default(),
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
    super::summary::report(out, &manifest.config, &all)
}
