//! The registrations of an experiment: the setup, the cases, in parallel or in order, each
//! record appended as it ends.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::PathBuf;
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};
use fluoreg::eval::experiment::{experiment_case, experiment_points, Protocol};
use fluoreg::eval::protocol::TwoViewSetup;
use fluoreg::eval::score;
use fluoreg::geometry::centred_on_origin;
use fluoreg::pyramid::downsample_volume;
use fluoreg::{
    head_phantom, register, HuToMu, OptimizerChoice, PhantomOptions, RegistrationOptions,
};
use indicatif::{ProgressBar, ProgressStyle};
use rayon::prelude::*;

use super::store::{
    config_from, plan_from, read_manifest, read_runs, write_manifest, Manifest, RunRecord,
    MANIFEST, RUNS,
};
use super::{check_args, ExperimentArgs};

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

pub(super) fn run_protocol(protocol: Protocol, args: &ExperimentArgs) -> Result<()> {
    check_args(args)?;
    let config = config_from(protocol, args);
    let plan = plan_from(&config)?;
    let method = args.method.options()?;
    let options: Vec<(OptimizerChoice, RegistrationOptions)> = args
        .optimizers
        .iter()
        .collect::<BTreeSet<_>>()
        .into_iter()
        .map(|&m| (m, method.clone().with_optimizer(m)))
        .collect();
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
    let finished: BTreeSet<(usize, OptimizerChoice)> =
        done.iter().map(|r| (r.run, r.optimizer)).collect();
    let todo: Vec<(usize, Vec<OptimizerChoice>)> = (0..args.runs)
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
    let work = |(k, methods): &(usize, Vec<OptimizerChoice>)| -> Result<Vec<RunRecord>> {
        let case = render_pool.install(|| experiment_case(&setup, &plan, &points, *k));
        let cameras = || case.views.iter().map(|v| &v.camera);
        let initial = score(&case.truth, &case.start, cameras(), &points);
        let mut records = Vec::new();
        for method in methods {
            let opts = &options.iter().find(|(m, _)| m == method).expect("listed").1;
            let result = render_pool
                .install(|| register(&setup.volume, &case.views, &case.start, opts, &mut |_| {}))?;
            let found = score(&case.truth, &result.pose, cameras(), &points);
            let (initial_tre_mm, final_tre_mm) = (initial.tre_mm, found.tre_mm);
            let record = RunRecord {
                run: *k,
                optimizer: *method,
                seed: plan.seed,
                offset: case.truth.params,
                initial_tre_mm,
                initial_pe_px: initial.pe_px.clone(),
                final_tre_mm,
                final_pe_px: found.pe_px,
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
    super::summary::report(&out, &manifest.config, &all)
}
