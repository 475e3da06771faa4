//! The experiment's files: settings (`experiment.json`), run records (`runs.jsonl`), reading
//! them back for `--resume`, and `merge`.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufRead, BufReader, Write};
use std::path::Path;

use anyhow::{anyhow, bail, Context, Result};
use fluoreg::eval::experiment::{CasePlan, Protocol, RunOutcome};
use serde::{Deserialize, Serialize};

use fluoreg::optim::mrf::{SolverChoice, UpdateRule};
use fluoreg::{OptimizerChoice, RendererChoice};

use super::{ExperimentArgs, MergeArgs};

/// Everything that decides an experiment's cases and methods: shards of one experiment and a
/// resumed experiment must agree on all of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Config {
    pub(super) protocol: Protocol,
    pub(super) runs: usize,
    pub(super) seed: u64,
    pub(super) optimizers: Vec<OptimizerChoice>,
    pub(super) volume: String,
    pub(super) volume_downsample: usize,
    pub(super) mu_water: f64,
    pub(super) phantom_dims: usize,
    pub(super) phantom_voxel_mm: f64,
    pub(super) detector_px: usize,
    pub(super) pixel_mm: f64,
    pub(super) sid_mm: f64,
    pub(super) sdd_mm: f64,
    pub(super) noise: f64,
    pub(super) max_translation_mm: f64,
    pub(super) max_rotation_deg: f64,
    pub(super) capture_max_mm: f64,
    pub(super) bin_mm: f64,
    pub(super) success_mm: f64,
    pub(super) levels: usize,
    pub(super) metric: String,
    pub(super) labels: usize,
    pub(super) alpha: f64,
    pub(super) mrf_solver: SolverChoice,
    pub(super) mrf_rule: UpdateRule,
    /// Absent in experiments made before the renderer was a choice: trilinear.
    #[serde(default)]
    pub(super) renderer: RendererChoice,
}

/// `experiment.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct Manifest {
    pub(super) fluoreg_version: String,
    pub(super) config: Config,
    /// `[i, n]`, 1-based; absent for a whole (or merged) experiment.
    pub(super) shard: Option<(usize, usize)>,
}

/// One line of `runs.jsonl`: one optimiser on one case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RunRecord {
    pub(super) run: usize,
    pub(super) optimizer: OptimizerChoice,
    /// The experiment seed; the case is stream `run` of ChaCha8(seed).
    pub(super) seed: u64,
    /// The true pose's parameters (mm, degrees); registration starts at the identity.
    pub(super) offset: [f64; 6],
    pub(super) initial_tre_mm: f64,
    /// Per view (AP, then lateral), pixels.
    pub(super) initial_pe_px: Vec<f64>,
    pub(super) final_tre_mm: f64,
    pub(super) final_pe_px: Vec<f64>,
    pub(super) success: bool,
    pub(super) found: [f64; 6],
    pub(super) final_cost: f64,
    pub(super) cost_evaluations: usize,
    pub(super) drr_count: usize,
    pub(super) wall_s: f64,
}

pub(super) fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

impl RunRecord {
    pub(super) fn outcome(&self) -> RunOutcome {
        RunOutcome {
            initial_tre_mm: self.initial_tre_mm,
            final_tre_mm: self.final_tre_mm,
            final_pe_px: mean(&self.final_pe_px),
            wall_s: self.wall_s,
        }
    }
}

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
        noise: args.noise,
        max_translation_mm: args.max_translation_mm.unwrap_or(t),
        max_rotation_deg: args.max_rotation_deg.unwrap_or(r),
        capture_max_mm: args.capture_max_mm,
        bin_mm: args.bin_mm,
        success_mm: args.success_mm,
        levels: args.method.levels,
        metric: args.method.metric.to_string(),
        labels: args.method.labels,
        alpha: args.method.alpha,
        mrf_solver: args.method.mrf_solver,
        mrf_rule: args.method.mrf_rule,
        renderer: args.method.renderer,
    }
}

pub(super) fn plan_from(config: &Config) -> Result<CasePlan> {
    let plan = CasePlan {
        protocol: config.protocol,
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

pub(super) const MANIFEST: &str = "experiment.json";
pub(super) const RUNS: &str = "runs.jsonl";

pub(super) fn read_manifest(dir: &Path) -> Result<Manifest> {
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

pub(super) fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<()> {
    let value = serde_json::to_value(manifest)?;
    fluoreg_io::write_json(&dir.join(MANIFEST), &value)?;
    Ok(())
}

/// The finished runs in `path`, and the byte length of its complete lines. A last line
/// without its newline, or one that does not parse, is what an interruption leaves: it is not
/// counted (`--resume` cuts it off). A bad line before the last is an error.
pub(super) fn read_runs(path: &Path) -> Result<(Vec<RunRecord>, u64)> {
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

pub(super) fn merge(args: &MergeArgs) -> Result<()> {
    let mut config: Option<Config> = None;
    let mut records: BTreeMap<(usize, OptimizerChoice), RunRecord> = BTreeMap::new();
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
    super::summary::report(&args.out, &config, &all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_partial_last_line_is_not_a_run_but_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.jsonl");
        let record = RunRecord {
            run: 3,
            optimizer: OptimizerChoice::Mrf,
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
