//! The files of `fluoreg experiment`: its settings (`experiment.json`), its run records
//! (`runs.jsonl`, one JSON line per finished registration) and the readers that `--resume`,
//! `merge` and other tools use. `runs.jsonl` is the one file that is appended rather than
//! replaced: an interruption can leave at most a partial last line, which the reader skips.

use std::fs::File;
use std::io::{BufRead, BufReader, Read};
use std::path::Path;

use fluoreg::eval::experiment::{CasePlan, Protocol, RunOutcome};
use fluoreg::{MrfSchedule, MrfSolverChoice, MrfUpdateRule};
use fluoreg::{OptimizerChoice, RendererChoice};
use serde::{Deserialize, Serialize};

use crate::IoError;

/// A point of the MRF's (labels, alpha) grid.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GridPoint {
    /// Labels per parameter.
    pub labels: usize,
    /// Range shrink factor.
    pub alpha: f64,
}

/// One method of an experiment: an optimiser, and for a grid experiment's MRF its grid point.
/// Ordered by optimiser, then labels, then alpha.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Method {
    /// The optimiser.
    pub optimizer: OptimizerChoice,
    /// The MRF's grid point, if any.
    pub grid: Option<GridPoint>,
    /// The global protocol's baseline: the multi-start search with this optimiser (not the
    /// global search).
    pub multistart: bool,
}

impl Method {
    fn key(&self) -> (bool, OptimizerChoice, usize, u64) {
        match self.grid {
            // alpha > 0, so its bits order as its value.
            Some(g) => (self.multistart, self.optimizer, g.labels, g.alpha.to_bits()),
            None => (self.multistart, self.optimizer, 0, 0),
        }
    }

    /// `mrf`, `simplex`, ..., `mrf L=5 alpha=0.6` for a grid point, `multistart cmaes` for the
    /// global protocol's baseline.
    pub fn name(&self) -> String {
        match (self.grid, self.multistart) {
            (Some(g), _) => format!("{} L={} alpha={}", self.optimizer, g.labels, g.alpha),
            (None, true) => format!("multistart {}", self.optimizer),
            (None, false) => self.optimizer.to_string(),
        }
    }
}

impl Eq for Method {}

impl PartialOrd for Method {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Method {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.key().cmp(&other.key())
    }
}

/// Everything that decides an experiment's cases and methods: shards of one experiment and a
/// resumed experiment must agree on all of it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// The protocol.
    pub protocol: Protocol,
    /// Cases (random starts).
    pub runs: usize,
    /// Seed of the cases.
    pub seed: u64,
    /// The optimisers compared.
    pub optimizers: Vec<OptimizerChoice>,
    /// `phantom` or the CT file given.
    pub volume: String,
    /// Times the CT was halved in resolution first.
    pub volume_downsample: usize,
    /// Attenuation of water for the HU conversion, 1/mm.
    pub mu_water: f64,
    /// Phantom voxels per side.
    pub phantom_dims: usize,
    /// Phantom voxel size, mm.
    pub phantom_voxel_mm: f64,
    /// Detector pixels per side.
    pub detector_px: usize,
    /// Detector pixel size, mm.
    pub pixel_mm: f64,
    /// Source to isocentre, mm.
    pub sid_mm: f64,
    /// Source to detector, mm.
    pub sdd_mm: f64,
    /// Uniform noise on the targets, fraction of each image range.
    pub noise: f64,
    /// Largest offset translation, mm.
    pub max_translation_mm: f64,
    /// Largest offset rotation, degrees.
    pub max_rotation_deg: f64,
    /// Capture range: initial mTRE spread over [0, this], mm.
    pub capture_max_mm: f64,
    /// Width of the initial mTRE bins, mm.
    pub bin_mm: f64,
    /// Success: final mTRE below this, mm.
    pub success_mm: f64,
    /// Pyramid levels.
    pub levels: usize,
    /// Similarity measure, text form.
    pub metric: String,
    /// MRF labels per parameter; stored as `labels` before 0.2.0.
    #[serde(alias = "labels")]
    pub mrf_labels: usize,
    /// MRF shrink factor; stored as `alpha` before 0.2.0.
    #[serde(alias = "alpha")]
    pub mrf_alpha: f64,
    /// MRF inference.
    pub mrf_solver: MrfSolverChoice,
    /// MRF update rule.
    pub mrf_rule: MrfUpdateRule,
    /// Absent in experiments made before the renderer was a choice: trilinear.
    #[serde(default)]
    pub renderer: RendererChoice,
    /// The MRF's range schedule; absent in experiments made before it was a choice: paper.
    #[serde(default = "paper_schedule")]
    pub mrf_schedule: MrfSchedule,
    /// Rays per view and level of a sampled cost; absent: every pixel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sample_rays: Option<usize>,
    /// Half-widths of the search region around the start; absent in experiments made before
    /// the bound existed: the default.
    #[serde(default = "default_search_bound")]
    pub search_bound: [f64; 6],
    /// The coverage rule's fraction; absent in older experiments: the default.
    #[serde(default = "default_min_coverage")]
    pub min_coverage: f64,
    /// Realistic targets' simulator settings; absent: DRR targets with uniform noise.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub xray: Option<fluoreg::XraySettings>,
    /// The MRF's (labels, alpha) grid (the paper's robustness study): when given, the MRF
    /// runs once per pair; empty otherwise.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid_labels: Vec<usize>,
    /// The grid's shrink factors.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub grid_alphas: Vec<f64>,
    /// The global protocol's region, views and outside fraction.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub global: Option<fluoreg::eval::experiment::GlobalPlan>,
    /// The global protocol's baselines: the multi-start search with each of these optimisers.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub multistart: Vec<OptimizerChoice>,
}

fn default_search_bound() -> [f64; 6] {
    fluoreg::RegistrationOptions::default().search_bound
}

fn default_min_coverage() -> f64 {
    fluoreg::RegistrationOptions::default().min_coverage
}

/// The schedule of experiments stored before the schedule was a choice.
fn paper_schedule() -> MrfSchedule {
    MrfSchedule::Paper
}

/// `experiment.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// The version that made it.
    pub fluoreg_version: String,
    /// The settings.
    pub config: Config,
    /// `[i, n]`, 1-based; absent for a whole (or merged) experiment.
    pub shard: Option<(usize, usize)>,
}

/// One line of `runs.jsonl`: one optimiser on one case.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunRecord {
    /// Case index k (stream k of ChaCha8(seed)).
    pub run: usize,
    /// The optimiser.
    pub optimizer: OptimizerChoice,
    /// The MRF's labels and alpha, for a run of a grid experiment.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub grid: Option<GridPoint>,
    /// The experiment seed; the case is stream `run` of ChaCha8(seed).
    pub seed: u64,
    /// The true pose's parameters (mm, degrees); registration starts at the identity.
    pub offset: [f64; 6],
    /// mTRE at the start, mm.
    pub initial_tre_mm: f64,
    /// Per view (AP, then lateral), pixels.
    pub initial_pe_px: Vec<f64>,
    /// mTRE at the result, mm.
    pub final_tre_mm: f64,
    /// Projection error per view at the result, pixels.
    pub final_pe_px: Vec<f64>,
    /// Final mTRE below the success threshold.
    pub success: bool,
    /// The parameters found (mm, degrees).
    pub found: [f64; 6],
    /// Cost at the result.
    pub final_cost: f64,
    /// Cost evaluations.
    pub cost_evaluations: usize,
    /// DRRs rendered.
    pub drr_count: usize,
    /// Wall time, seconds.
    pub wall_s: f64,
    /// How sure the result is (absent in records written before it existed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<fluoreg::Confidence>,
    /// The global protocol's baseline (the multi-start search) made this run.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub multistart: bool,
    /// The global protocol: whether the truth lies in the searched region.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth_in_region: Option<bool>,
    /// The global protocol: the rival finalist's relative cost gap and its distance from the
    /// chosen pose, mm (`fluoreg::GlobalReport::rival_gap`; absent without a rival).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rival: Option<(f64, f64)>,
}

fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len().max(1) as f64
}

impl Config {
    /// The experiment's methods, in order: each optimiser once (sorted, duplicates dropped),
    /// the MRF once per (labels, alpha) pair of the grid when one is given.
    pub fn methods(&self) -> Vec<Method> {
        let mut optimizers = self.optimizers.clone();
        optimizers.sort();
        optimizers.dedup();
        let mut methods = Vec::new();
        for optimizer in optimizers {
            if optimizer != OptimizerChoice::Mrf || self.grid_labels.is_empty() {
                methods.push(Method {
                    optimizer,
                    grid: None,
                    multistart: false,
                });
                continue;
            }
            for &labels in &self.grid_labels {
                for &alpha in &self.grid_alphas {
                    let grid = Some(GridPoint { labels, alpha });
                    methods.push(Method {
                        optimizer,
                        grid,
                        multistart: false,
                    });
                }
            }
        }
        let mut baselines = self.multistart.clone();
        baselines.sort();
        baselines.dedup();
        methods.extend(baselines.into_iter().map(|optimizer| Method {
            optimizer,
            grid: None,
            multistart: true,
        }));
        methods
    }
}

impl RunRecord {
    /// The method that made this run.
    pub fn method(&self) -> Method {
        Method {
            optimizer: self.optimizer,
            grid: self.grid,
            multistart: self.multistart,
        }
    }

    /// The run as the experiment statistics see it.
    pub fn outcome(&self) -> RunOutcome {
        RunOutcome {
            initial_tre_mm: self.initial_tre_mm,
            final_tre_mm: self.final_tre_mm,
            final_pe_px: self.mean_final_pe_px(),
            wall_s: self.wall_s,
        }
    }

    /// The projection error at the start, mean over views, pixels.
    pub fn mean_initial_pe_px(&self) -> f64 {
        mean(&self.initial_pe_px)
    }

    /// The projection error at the result, mean over views, pixels.
    pub fn mean_final_pe_px(&self) -> f64 {
        mean(&self.final_pe_px)
    }
}

/// The case plan of an experiment's settings, checked.
pub fn plan_from(config: &Config) -> Result<CasePlan, fluoreg::Error> {
    let plan = CasePlan {
        protocol: config.protocol,
        seed: config.seed,
        max_translation_mm: config.max_translation_mm,
        max_rotation_deg: config.max_rotation_deg,
        noise_fraction: config.noise,
        capture_max_mm: config.capture_max_mm,
        bin_mm: config.bin_mm,
        global: config.global.clone(),
    };
    plan.validate()?;
    Ok(plan)
}

/// The longest line of `runs.jsonl` read as a record.
const MAX_RUN_LINE_BYTES: u64 = 1 << 20;

/// The settings file of an experiment folder.
pub const MANIFEST: &str = "experiment.json";
/// The run records of an experiment folder.
pub const RUNS: &str = "runs.jsonl";

/// The manifest of the experiment folder `dir`.
pub fn read_manifest(dir: &Path) -> Result<Manifest, IoError> {
    let path = dir.join(MANIFEST);
    let text = crate::limits::read_text(&path)?;
    serde_json::from_str(&text).map_err(|e| {
        IoError::format(
            &path,
            format!("expected an experiment manifest written by fluoreg: {e}"),
        )
    })
}

/// Write the manifest of the experiment folder `dir` (atomically).
pub fn write_manifest(dir: &Path, manifest: &Manifest) -> Result<(), IoError> {
    crate::write_json(&dir.join(MANIFEST), manifest)
}

/// The finished runs in `path`, and the byte length of its complete lines. A last line
/// without its newline, or one that does not parse, is what an interruption leaves: it is not
/// counted (`--resume` cuts it off). A bad line before the last is an error naming the line.
pub fn read_runs(path: &Path) -> Result<(Vec<RunRecord>, u64), IoError> {
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok((Vec::new(), 0)),
        Err(e) => return Err(IoError::io(path, e)),
    };
    let mut reader = BufReader::new(file);
    let (mut records, mut good_len, mut line_no) = (Vec::new(), 0u64, 0usize);
    let mut pending_error: Option<IoError> = None;
    loop {
        let mut line = String::new();
        // One record is about a kilobyte; a longer line is damage, refused before it fills
        // the memory.
        let n = (&mut reader)
            .take(MAX_RUN_LINE_BYTES + 1)
            .read_line(&mut line)
            .map_err(|e| IoError::io(path, e))?;
        if n == 0 {
            break;
        }
        line_no += 1;
        if n as u64 > MAX_RUN_LINE_BYTES {
            return Err(IoError::format(
                path,
                format!("line {line_no}: longer than {MAX_RUN_LINE_BYTES} bytes, not a run record"),
            ));
        }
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
                pending_error = Some(IoError::format(
                    path,
                    format!("line {line_no}: expected a run record: {e}"),
                ))
            }
        }
    }
    Ok((records, good_len))
}

/// Whether run `run` belongs to `shard` (`[i, n]`, 1-based: the runs k with k mod n = i - 1;
/// `None`, a whole experiment, holds every run).
pub fn in_shard(shard: Option<(usize, usize)>, run: usize) -> bool {
    shard.is_none_or(|(i, n)| run % n == i - 1)
}

/// The runs of `path` that belong to the experiment of `manifest`, each counted once.
///
/// A record whose run index is outside `0..runs`, outside the manifest's shard, or whose method
/// is not one of the experiment's is an error naming its line (a hand edit or another
/// experiment's file); a second record of the same run and method is dropped and reported in
/// the returned warnings, never counted twice. Also returns the byte length of the complete
/// lines, as [`read_runs`].
pub fn read_experiment_runs(
    path: &Path,
    manifest: &Manifest,
) -> Result<(Vec<RunRecord>, u64, Vec<String>), IoError> {
    let (records, good_len) = read_runs(path)?;
    let methods = manifest.config.methods();
    let runs = manifest.config.runs;
    let mut seen = std::collections::BTreeMap::new();
    let (mut kept, mut warnings) = (Vec::new(), Vec::new());
    for (i, r) in records.into_iter().enumerate() {
        let line = i + 1;
        if r.run >= runs {
            return Err(IoError::format(
                path,
                format!(
                    "line {line}: run {} is outside this experiment's runs 0..{runs}",
                    r.run
                ),
            ));
        }
        if !in_shard(manifest.shard, r.run) {
            let (shard_i, shard_n) = manifest.shard.unwrap_or((1, 1));
            return Err(IoError::format(
                path,
                format!(
                    "line {line}: run {} does not belong to shard {shard_i}/{shard_n}",
                    r.run
                ),
            ));
        }
        if !methods.contains(&r.method()) {
            return Err(IoError::format(
                path,
                format!(
                    "line {line}: method {} is not one of this experiment's",
                    r.method().name()
                ),
            ));
        }
        match seen.get(&(r.run, r.method())) {
            Some(first) => warnings.push(format!(
                "{}: line {line} repeats run {} ({}) of line {first}; it is not counted",
                path.display(),
                r.run,
                r.method().name()
            )),
            None => {
                seen.insert((r.run, r.method()), line);
                kept.push(r);
            }
        }
    }
    Ok((kept, good_len, warnings))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every experiment folder stored in docs/experiments was written before 0.2.0 (MRF
    /// settings as `labels` and `alpha`): each still reads, its runs with it, and what a
    /// resumed run would write back names them `mrf_labels` and `mrf_alpha`.
    #[test]
    fn experiment_folders_stored_before_the_renames_still_read() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../docs/experiments");
        let mut folders = 0;
        for entry in std::fs::read_dir(&root).unwrap() {
            let dir = entry.unwrap().path();
            if !dir.join(MANIFEST).is_file() {
                continue;
            }
            let text = std::fs::read_to_string(dir.join(MANIFEST)).unwrap();
            let manifest = read_manifest(&dir).unwrap();
            if text.contains("\"labels\"") {
                folders += 1;
            }
            read_experiment_runs(&dir.join(RUNS), &manifest).unwrap();
            let written = serde_json::to_string(&manifest).unwrap();
            assert!(written.contains("\"mrf_labels\"") && !written.contains("\"labels\""));
            let again: Manifest = serde_json::from_str(&written).unwrap();
            assert_eq!(again, manifest, "{}", dir.display());
        }
        assert!(
            folders > 10,
            "{folders} old folders found in {}",
            root.display()
        );
    }

    #[test]
    fn a_partial_last_line_is_not_a_run_but_a_bad_middle_line_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("runs.jsonl");
        let record = RunRecord {
            run: 3,
            optimizer: OptimizerChoice::Mrf,
            grid: None,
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
            confidence: None,
            multistart: false,
            truth_in_region: None,
            rival: None,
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
        // A line of megabytes is refused, not read into memory whole.
        std::fs::write(&path, format!("{line}{}\n{line}", "x".repeat(3 << 20))).unwrap();
        let err = read_runs(&path).unwrap_err().to_string();
        assert!(err.contains("line 2: longer than"), "{err}");
    }
}
