//! The experiment's settings from the command line, and `merge`. The files themselves
//! (settings, run records, their readers) are `fluoreg_io::experiment`'s.

use std::collections::BTreeMap;
use std::io::Write;

use anyhow::{anyhow, bail, Result};
use fluoreg::eval::experiment::Protocol;
use fluoreg_io::experiment::{
    read_experiment_runs, read_manifest, write_manifest, Config, Manifest, Method, RunRecord,
    MANIFEST, RUNS,
};

use super::{ExperimentArgs, MergeArgs, Targets};

/// The settings an experiment's arguments describe.
pub(super) fn config_from(protocol: Protocol, args: &ExperimentArgs) -> Config {
    let (t, r) = protocol.default_offsets();
    Config {
        protocol,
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
        noise: if args.targets == Targets::Realistic {
            0.0
        } else {
            args.noise
        },
        max_translation_mm: args.max_translation_mm.unwrap_or(t),
        max_rotation_deg: args.max_rotation_deg.unwrap_or(r),
        capture_max_mm: args.capture_max_mm,
        bin_mm: args.bin_mm,
        success_mm: args.success_mm,
        levels: args.method.levels,
        metric: args.method.metric.to_string(),
        mrf_labels: args.method.labels(),
        mrf_alpha: args.method.alpha(),
        mrf_solver: args.method.mrf_solver,
        mrf_rule: args.method.mrf_rule,
        renderer: args.method.renderer,
        mrf_schedule: args.method.mrf_schedule,
        sample_rays: args.method.sample_rays,
        search_bound: args
            .method
            .options()
            .map_or(fluoreg::RegistrationOptions::default().search_bound, |o| {
                o.search_bound
            }),
        min_coverage: args.method.min_coverage,
        xray: (args.targets == Targets::Realistic).then(|| args.xray.unchecked()),
        grid_labels: args.grid_labels.clone(),
        grid_alphas: args.grid_alphas.clone(),
        global: (protocol == Protocol::Global).then(|| fluoreg::eval::experiment::GlobalPlan {
            region: args
                .region
                .region(&fluoreg::SearchRegion::default())
                .unwrap_or_default(),
            views: args.views.unwrap_or(2),
            outside_fraction: args.outside_region,
        }),
        multistart: if protocol == Protocol::Global {
            args.multistart
                .iter()
                .filter(|m| m.as_str() != "none")
                .filter_map(|m| m.parse().ok())
                .collect()
        } else {
            Vec::new()
        },
    }
}

/// `fluoreg experiment merge`: the shards' runs joined, checked to agree, summarised.
/// Refuse a merge that lacks runs of the experiment (unless `--allow-partial`), naming how
/// many and, with the shard count, which shards hold them.
fn check_complete(
    args: &MergeArgs,
    config: &Config,
    records: &BTreeMap<(usize, Method), RunRecord>,
    shard_count: Option<usize>,
) -> Result<()> {
    let mut missing_runs = std::collections::BTreeSet::new();
    let mut missing = 0usize;
    for run in 0..config.runs {
        for method in config.methods() {
            if !records.contains_key(&(run, method)) {
                missing += 1;
                missing_runs.insert(run);
            }
        }
    }
    if missing == 0 {
        return Ok(());
    }
    let shards = shard_count
        .map(|n| {
            let mut lacking: Vec<usize> = missing_runs.iter().map(|k| k % n + 1).collect();
            lacking.dedup();
            lacking.sort_unstable();
            lacking.dedup();
            format!(
                "; they belong to shard(s) {} of {n}",
                lacking
                    .iter()
                    .map(usize::to_string)
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
        .unwrap_or_default();
    let what = format!(
        "{missing} of the experiment's {} registrations are missing (runs {}{}){shards}",
        config.runs * config.methods().len(),
        missing_runs
            .iter()
            .take(8)
            .map(usize::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        if missing_runs.len() > 8 { ", ..." } else { "" }
    );
    if args.allow_partial {
        tell!("warning: {what}; merged what there is (--allow-partial)");
        Ok(())
    } else {
        bail!(
            "{what}; give every shard's folder, let unfinished shards finish (or resume them), \
             or merge what there is with --allow-partial"
        )
    }
}

pub(super) fn merge(args: &MergeArgs) -> Result<()> {
    // Merging into a shard's own folder would replace that shard's runs with the merge.
    if let Some(shard) = args
        .shards
        .iter()
        .find(|s| fluoreg_io::same_file(s, &args.out))
    {
        return Err(crate::method::usage(format!(
            "--out {}: expected a folder that is none of the shards (it would replace {})",
            args.out.display(),
            shard.display()
        )));
    }
    let mut config: Option<Config> = None;
    let mut records: BTreeMap<(usize, Method), RunRecord> = BTreeMap::new();
    let mut shard_count = None;
    for dir in &args.shards {
        let manifest = read_manifest(dir)?;
        shard_count = shard_count.or(manifest.shard.map(|(_, n)| n));
        match &config {
            None => config = Some(manifest.config.clone()),
            Some(c) if *c != manifest.config => bail!(
                "{}: its settings differ from {}'s; only shards of one experiment merge",
                dir.join(MANIFEST).display(),
                args.shards[0].join(MANIFEST).display()
            ),
            Some(_) => {}
        }
        let (runs, _, warnings) = read_experiment_runs(&dir.join(RUNS), &manifest)?;
        for w in warnings {
            tell!("warning: {w}");
        }
        for r in runs {
            match records.get(&(r.run, r.method())) {
                Some(old) if old.final_tre_mm != r.final_tre_mm || old.offset != r.offset => bail!(
                    "{}: run {} ({}) disagrees with the same run in another shard",
                    dir.join(RUNS).display(),
                    r.run,
                    r.method().name()
                ),
                _ => {
                    records.insert((r.run, r.method()), r);
                }
            }
        }
    }
    let config = config.ok_or_else(|| anyhow!("no shard folders given"))?;
    check_complete(args, &config, &records, shard_count)?;
    let set = crate::outputs::begin(&args.out, "merge")?;
    let merged = write_merged(args, &config, records.into_values().collect());
    crate::outputs::finish(set, merged)
}

/// The merged experiment folder's files (staged in the output set).
fn write_merged(args: &MergeArgs, config: &Config, all: Vec<RunRecord>) -> Result<()> {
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
    super::summary::report(&args.out, config, &all)
}
