//! The method settings of a registration: one type for the library, the command line and the
//! case file's `[method]` (serde, every field optional with the defaults below).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::geometry::PoseParams;
use crate::metric::MetricChoice;
use crate::optim::mrf::{
    MrfLevels, MrfOptions, MrfSchedule, MrfSolverChoice, MrfUpdateRule, StagedMrf,
};
use crate::optim::{
    CmaEs, CmaEsOptions, ContinuousOptimizer, EachLevel, LevelOptimizer, NelderMead,
    NelderMeadOptions, Powell,
};
use crate::render::{DrrValue, RendererChoice};

crate::closed_choice! {
    /// The optimiser of a registration (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum OptimizerChoice as "optimizer" {
        /// The MRF method of Zikic et al. (2010), with the range schedule of the settings'
        /// `mrf_schedule`. The default.
        #[default]
        Mrf = "mrf",
        /// The MRF with the paper's range schedule whatever `mrf_schedule` says: the
        /// reference that a study runs beside `mrf`.
        MrfPaper = "mrf-paper",
        /// The Nelder-Mead simplex, initial steps the search ranges.
        Simplex = "simplex",
        /// Powell's direction set with Brent line searches, initial directions the ranges.
        Powell = "powell",
        /// CMA-ES, initial standard deviations the search ranges.
        Cmaes = "cmaes",
    }
}

impl OptimizerChoice {
    /// The default iteration limit per pyramid level, sized by the work of one iteration:
    /// 25 for the MRF (hundreds of poses each), 1000 for the simplex (one to seven), 60 for
    /// Powell (six line searches), 300 for CMA-ES (one generation of about nine).
    pub fn default_max_iterations_per_level(self) -> usize {
        match self {
            OptimizerChoice::Mrf | OptimizerChoice::MrfPaper => 25,
            OptimizerChoice::Simplex => 1000,
            OptimizerChoice::Powell => 60,
            OptimizerChoice::Cmaes => 300,
        }
    }
}

/// The fewest sampled rays per view a cost may use: below, a similarity estimate is noise.
pub const MIN_SAMPLE_RAYS: usize = 64;

/// Extra pyramid levels of the staged MRF below the `levels` of the settings.
pub const STAGED_EXTRA_LEVELS: usize = 1;
/// The staged MRF's coarsest detector keeps at least this many pixels a side.
pub const STAGED_COARSEST_SIDE: usize = 16;
/// The largest CMA-ES population: a generation renders one DRR per offspring and view (the
/// default population for six parameters is 9).
pub const MAX_CMAES_POPULATION: usize = 1000;

/// The staged MRF's labels per parameter on its levels after the coarsest.
pub const STAGED_FINE_LABELS: usize = 3;
/// The staged MRF's finish on the finest `levels - 1` levels: the simplex, which needed
/// fewer DRRs than Powell from the MRF's coarse result (docs/mrf-schedule.md).
pub const STAGED_FINISH: OptimizerChoice = OptimizerChoice::Simplex;

/// The `[method]` keys renamed in 0.2.0, `(old, new)`: the old names are read (serde
/// aliases) until 0.3.0, and [`deprecated_method_keys`] names each one a caller used.
pub const RENAMED_METHOD_KEYS: [(&str, &str); 3] = [
    ("labels", "mrf_labels"),
    ("alpha", "mrf_alpha"),
    ("step_fraction", "slab_voxels"),
];

/// A deprecation warning for each old method key among `keys` (a case file's `[method]`
/// keys, Python's method dict, the CLI's flag names without `--` and with `_` for `-`),
/// naming the new key: the one wording of every front end.
///
/// ```
/// let warnings = fluoreg::deprecated_method_keys(["levels", "labels"]);
/// assert_eq!(warnings.len(), 1);
/// assert!(warnings[0].contains("`mrf_labels`"));
/// ```
pub fn deprecated_method_keys<'a>(keys: impl IntoIterator<Item = &'a str>) -> Vec<String> {
    keys.into_iter()
        .filter_map(|key| {
            RENAMED_METHOD_KEYS
                .iter()
                .find(|(old, _)| *old == key)
                .map(|(old, new)| {
                    format!(
                        "method setting `{old}` is deprecated: it is `{new}` since fluoreg 0.2.0 \
                         (the old name is read until 0.3.0)"
                    )
                })
        })
        .collect()
}

/// Registration settings (the "method"). Units: mm for translations, degrees for rotations.
///
/// The defaults are the MRF with the paper's labels (7 labels, alpha 0.66, exact inference,
/// the paper's update rule) on the staged schedule, with local NCC over 11-pixel windows on 3
/// pyramid levels (4 for the staged MRF where the images allow). In a case file this
/// is the `[method]` table with the same field names; names of closed choices are the
/// kebab-case text forms (`optimizer = "simplex"`, `mrf_solver = "trw-s"`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RegistrationOptions {
    /// Optimiser. Default the MRF.
    pub optimizer: OptimizerChoice,
    /// Pyramid levels, 1 (full resolution only) to 12. Default 3.
    pub levels: usize,
    /// Similarity measure, in its text form. Default `local-ncc:11`.
    #[serde(with = "crate::choice::as_text")]
    pub metric: MetricChoice,
    /// The DRR renderer. Default trilinear ray marching.
    pub renderer: RendererChoice,
    /// MRF labels per parameter (odd, >= 3). Default 7. Read as `labels` too, its name before
    /// 0.2.0, until 0.3.0 ([`deprecated_method_keys`]).
    #[serde(alias = "labels")]
    pub mrf_labels: usize,
    /// MRF range shrink factor per iteration, in (0, 1). Default 0.66. Read as `alpha` too
    /// until 0.3.0.
    #[serde(alias = "alpha")]
    pub mrf_alpha: f64,
    /// MRF inference method. Default exact.
    pub mrf_solver: MrfSolverChoice,
    /// MRF update rule. Default the paper's.
    pub mrf_rule: MrfUpdateRule,
    /// MRF schedule (ranges and levels). Default staged.
    pub mrf_schedule: MrfSchedule,
    /// CMA-ES offspring per generation; `None`: `4 + floor(3 ln 6)` = 9.
    pub cmaes_population: Option<usize>,
    /// CMA-ES sampling seed (level `l` uses `seed + l`). Default 0.
    pub cmaes_seed: u64,
    /// Initial search ranges `[tx, ty, tz, rx, ry, rz]`: the MRF's label half-ranges and the
    /// continuous optimisers' initial steps. Default 15 mm and 9 degrees.
    pub ranges: PoseParams,
    /// Stop tolerance at the finest level, per parameter. Default 0.1 mm and 0.06 degrees.
    pub tolerance: PoseParams,
    /// Level `l` (0 = finest) stops at `tolerance * factor^l`. Default 4.
    pub coarse_tolerance_factor: f64,
    /// Iteration limit per level; `None` takes the optimiser's default
    /// ([`OptimizerChoice::default_max_iterations_per_level`]).
    pub max_iterations_per_level: Option<usize>,
    /// The trilinear marcher's slab thickness, in voxels of the axis the slabs cut (one
    /// sample per slab, see [`crate::render::RayMarcher`]). Default
    /// [`crate::DEFAULT_SLAB_VOXELS`] (one voxel). Read as `slab_voxels` too, its name
    /// before 0.2.0, until 0.3.0.
    #[serde(alias = "step_fraction")]
    pub slab_voxels: f64,
    /// The slab thickness on the levels above the finest of every registration (the global
    /// search's refinements included; its rotation scoring uses `slab_voxels`), voxels. Default [`DEFAULT_COARSE_SLAB_VOXELS`] (two voxels): measured
    /// 10-25 % faster with the same successes and mean and 90th-percentile TRE within 0.02 mm
    /// (BENCHMARKS.md, "Two-voxel slabs on the coarse levels"); `slab_voxels` is the finest
    /// level's. The same value as `slab_voxels` gives one thickness everywhere.
    pub coarse_slab_voxels: f64,
    /// Rays per view and level on which the cost is computed: a fixed, stratified sample of
    /// about this many detector pixels, each with the pixels its measure reads around it
    /// (none for NCC, MI and SSD; the Sobel support for gradient measures; the window for
    /// local ones), rendered alone. `None` (the default): every pixel. A level with fewer
    /// pixels uses them all. See `fluoreg::register::PixelSample`.
    pub sample_rays: Option<usize>,
    /// Half-widths of the region around the start the search may explore, per parameter
    /// `[tx, ty, tz, rx, ry, rz]` (mm, degrees): a pose beyond costs the measure's worst
    /// value, and the result says when the found pose lies at the bound. Default 100 mm and
    /// 60 degrees, room for starts 60 mm and 30 degrees off.
    pub search_bound: PoseParams,
    /// A view's DRR must show the CT on at least this fraction (0..1; 0: no rule) of the used
    /// pixels it shows it on at the start, else the view costs the measure's worst value: no
    /// pose that moves the CT off the detector can win. Default 0.5.
    pub min_coverage: f64,
    /// What the DRRs hold; must match the targets. Default the line integral. Not part of a
    /// case file (its targets are X-ray images of line integrals).
    #[serde(skip)]
    pub drr_value: DrrValue,
}

/// The default slab thickness above the finest level, voxels (see
/// [`RegistrationOptions::coarse_slab_voxels`]).
pub const DEFAULT_COARSE_SLAB_VOXELS: f64 = 2.0;

impl Default for RegistrationOptions {
    fn default() -> Self {
        Self {
            optimizer: OptimizerChoice::Mrf,
            levels: 3,
            metric: MetricChoice::LocalNcc { patch: 11 },
            renderer: RendererChoice::Trilinear,
            mrf_labels: 7,
            mrf_alpha: 0.66,
            mrf_solver: MrfSolverChoice::Exact,
            mrf_rule: MrfUpdateRule::Paper,
            mrf_schedule: MrfSchedule::Staged,
            cmaes_population: None,
            cmaes_seed: 0,
            ranges: [15.0, 15.0, 15.0, 9.0, 9.0, 9.0],
            tolerance: [0.1, 0.1, 0.1, 0.06, 0.06, 0.06],
            coarse_tolerance_factor: 4.0,
            max_iterations_per_level: None,
            slab_voxels: crate::render::march::DEFAULT_SLAB_VOXELS,
            coarse_slab_voxels: DEFAULT_COARSE_SLAB_VOXELS,
            sample_rays: None,
            search_bound: [100.0, 100.0, 100.0, 60.0, 60.0, 60.0],
            min_coverage: 0.5,
            drr_value: DrrValue::LineIntegral,
        }
    }
}

impl RegistrationOptions {
    /// These options with another optimiser.
    pub fn with_optimizer(mut self, optimizer: OptimizerChoice) -> Self {
        self.optimizer = optimizer;
        self
    }

    /// These options with another pyramid depth.
    pub fn with_levels(mut self, levels: usize) -> Self {
        self.levels = levels;
        self
    }

    /// These options with another metric.
    pub fn with_metric(mut self, metric: MetricChoice) -> Self {
        self.metric = metric;
        self
    }

    /// These options with another renderer.
    pub fn with_renderer(mut self, renderer: RendererChoice) -> Self {
        self.renderer = renderer;
        self
    }

    /// Fails with the field named when a setting is out of range. Every check that needs no
    /// input file is here, so a caller can refuse bad settings before reading anything.
    pub fn validate(&self) -> Result<()> {
        if self.levels == 0 || self.levels > 12 {
            return Err(Error::invalid(
                "levels",
                "1 to 12 pyramid levels",
                self.levels,
            ));
        }
        self.validate_search()?;
        self.validate_method()?;
        // The MRF's settings are checked whatever the optimiser, so that a bad value is
        // refused the same way on every command.
        self.mrf_options().validate()?;
        // One policy for every measure: the parser's, applied to the value itself.
        self.metric.to_string().parse::<MetricChoice>()?;
        Ok(())
    }

    /// The search's settings: the MRF's ranges and the stop tolerances (finite, > 0, ranges at
    /// most a metre or half a turn) and the search bound.
    fn validate_search(&self) -> Result<()> {
        for (name, values) in [("ranges", &self.ranges), ("tolerance", &self.tolerance)] {
            if let Some(i) = values.iter().position(|v| !(v.is_finite() && *v > 0.0)) {
                return Err(Error::invalid(
                    format!("{name}[{i}]"),
                    "a finite value > 0 (mm or degrees)",
                    values[i],
                ));
            }
        }
        // A search wider than a metre or half a turn is no longer a registration's: the CT
        // leaves every view long before.
        for (i, &r) in self.ranges.iter().enumerate() {
            let (max, unit) = if i < 3 {
                (1000.0, "mm")
            } else {
                (180.0, "degrees")
            };
            if r > max {
                return Err(Error::invalid(
                    format!("ranges[{i}]"),
                    format!("at most {max} {unit}"),
                    r,
                ));
            }
        }
        for (i, &b) in self.search_bound.iter().enumerate() {
            let (max, unit) = if i < 3 {
                (10000.0, "mm")
            } else {
                (360.0, "degrees")
            };
            if !(b.is_finite() && b > 0.0 && b <= max) {
                return Err(Error::invalid(
                    format!("search_bound[{i}]"),
                    format!("a value > 0 and at most {max} {unit}"),
                    b,
                ));
            }
            // A bound within the stop tolerance leaves the search no room to move: every
            // step would be charged the worst cost and the run would stop where it began.
            if b < self.tolerance[i] {
                return Err(Error::invalid(
                    format!("search_bound[{i}]"),
                    format!("at least the stop tolerance, {} {unit}", self.tolerance[i]),
                    b,
                ));
            }
        }
        Ok(())
    }

    /// The method's other settings: the guard's coverage, the coarse levels' tolerance, the
    /// marcher's slabs, pixel samples, iteration caps and CMA-ES's population.
    fn validate_method(&self) -> Result<()> {
        if !(self.min_coverage.is_finite() && (0.0..=1.0).contains(&self.min_coverage)) {
            return Err(Error::invalid(
                "min_coverage",
                "a fraction from 0 to 1",
                self.min_coverage,
            ));
        }
        if !(self.coarse_tolerance_factor.is_finite()
            && (1.0..=100.0).contains(&self.coarse_tolerance_factor))
        {
            return Err(Error::invalid(
                "coarse_tolerance_factor",
                "a factor from 1 to 100",
                self.coarse_tolerance_factor,
            ));
        }
        // From a hundred samples per voxel to one per ten voxels: beyond, the marcher either
        // takes hours or skips whole structures.
        let slabs = [
            ("slab_voxels", self.slab_voxels),
            ("coarse_slab_voxels", self.coarse_slab_voxels),
        ];
        for (name, slab) in slabs {
            if !(slab.is_finite() && (0.01..=10.0).contains(&slab)) {
                return Err(Error::invalid(
                    name,
                    "a slab from 0.01 to 10 voxels thick",
                    slab,
                ));
            }
        }
        if self.sample_rays.is_some_and(|n| n < MIN_SAMPLE_RAYS) {
            return Err(Error::invalid(
                "sample_rays",
                format!("at least {MIN_SAMPLE_RAYS} rays per view"),
                self.sample_rays,
            ));
        }
        if self.max_iterations_per_level == Some(0) {
            return Err(Error::invalid("max_iterations_per_level", "at least 1", 0));
        }
        if self
            .cmaes_population
            .is_some_and(|p| !(2..=MAX_CMAES_POPULATION).contains(&p))
        {
            return Err(Error::invalid(
                "cmaes_population",
                format!("2 to {MAX_CMAES_POPULATION} offspring (each a DRR per view)"),
                self.cmaes_population,
            ));
        }
        Ok(())
    }

    /// The search guard these settings describe.
    pub fn search_guard(&self) -> crate::register::SearchGuard {
        crate::register::SearchGuard {
            bound: self.search_bound,
            min_coverage: self.min_coverage,
        }
    }

    /// The MRF's settings (labels, alpha, ranges, solver, rule).
    pub fn mrf_options(&self) -> MrfOptions {
        MrfOptions {
            labels: self.mrf_labels,
            alpha: self.mrf_alpha,
            initial_ranges: self.ranges.to_vec(),
            solver: self.mrf_solver,
            rule: self.mrf_rule,
            schedule: self.mrf_schedule,
        }
    }

    /// The pyramid depth of a registration whose smallest detector side is `detector_side`
    /// pixels: `levels`, and for the staged MRF up to `STAGED_EXTRA_LEVELS` more, as long as
    /// the coarsest detector keeps at least `STAGED_COARSEST_SIDE` pixels a side (the extra
    /// levels are where the MRF's wide search is cheap).
    pub fn pyramid_depth(&self, detector_side: usize) -> usize {
        if !(self.optimizer == OptimizerChoice::Mrf && self.mrf_schedule == MrfSchedule::Staged) {
            return self.levels;
        }
        let mut depth = self.levels;
        while depth < self.levels + STAGED_EXTRA_LEVELS
            && depth < 12
            && detector_side >> depth >= STAGED_COARSEST_SIDE
        {
            depth += 1;
        }
        depth
    }

    /// The iteration limit of every level.
    pub fn max_iterations(&self) -> usize {
        self.max_iterations_per_level
            .unwrap_or_else(|| self.optimizer.default_max_iterations_per_level())
    }

    /// The stop tolerance of level `l` (0 = finest): `tolerance * coarse_tolerance_factor^l`.
    pub fn level_tolerance(&self, level: usize) -> Vec<f64> {
        let f = self.coarse_tolerance_factor.powi(level as i32);
        self.tolerance.iter().map(|t| t * f).collect()
    }

    /// The marcher's slab thickness at level `l` (0 = finest): `slab_voxels` at the finest,
    /// `coarse_slab_voxels` above it.
    pub fn level_slab_voxels(&self, level: usize) -> f64 {
        if level > 0 {
            self.coarse_slab_voxels
        } else {
            self.slab_voxels
        }
    }

    /// The optimiser, ready for its first (coarsest) level. Every choice is matched here, so
    /// a new optimiser cannot silently run as another.
    pub fn level_optimizer(&self) -> Box<dyn LevelOptimizer> {
        match self.optimizer {
            OptimizerChoice::Mrf if self.mrf_schedule == MrfSchedule::Staged => {
                let finish = self.clone().with_optimizer(STAGED_FINISH);
                Box::new(StagedMrf {
                    mrf: MrfLevels::new(self.mrf_options()),
                    finish: finish.level_optimizer(),
                    fine_labels: STAGED_FINE_LABELS,
                    finish_levels: self.levels - 1,
                    finish_max_iterations: finish.max_iterations(),
                })
            }
            OptimizerChoice::Mrf => Box::new(MrfLevels::new(self.mrf_options())),
            OptimizerChoice::MrfPaper => Box::new(MrfLevels::new(MrfOptions {
                schedule: MrfSchedule::Paper,
                ..self.mrf_options()
            })),
            OptimizerChoice::Simplex => Box::new(EachLevel(|steps, _| {
                Box::new(NelderMead {
                    options: NelderMeadOptions::new(steps),
                }) as Box<dyn ContinuousOptimizer>
            })),
            OptimizerChoice::Powell => Box::new(EachLevel(|steps, _| {
                Box::new(Powell {
                    initial_steps: steps,
                }) as Box<dyn ContinuousOptimizer>
            })),
            OptimizerChoice::Cmaes => {
                let (population, seed) = (self.cmaes_population, self.cmaes_seed);
                Box::new(EachLevel(move |steps, level: usize| {
                    Box::new(CmaEs {
                        options: CmaEsOptions {
                            sigma: steps,
                            population,
                            seed: seed.wrapping_add(level as u64),
                        },
                    }) as Box<dyn ContinuousOptimizer>
                }))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_empty_method_table_is_the_default_and_names_are_the_text_forms() {
        let empty: RegistrationOptions = toml::from_str("").unwrap();
        assert_eq!(empty, RegistrationOptions::default());
        let text = r#"
            optimizer = "cmaes"
            metric = "mi:32:linear"
            mrf_solver = "trw-s"
            renderer = "siddon"
        "#;
        let o: RegistrationOptions = toml::from_str(text).unwrap();
        assert_eq!(o.optimizer, OptimizerChoice::Cmaes);
        assert_eq!(o.mrf_solver, MrfSolverChoice::TrwS);
        assert_eq!(o.renderer, RendererChoice::Siddon);
        assert_eq!(o.metric.to_string(), "mi:32:linear");
        let json = serde_json::to_value(&o).unwrap();
        assert_eq!(json["mrf_solver"], "trw-s");
        assert_eq!(json["metric"], "mi:32:linear");
    }

    #[test]
    fn only_the_staged_mrf_gets_a_deeper_pyramid_and_only_where_the_detector_allows() {
        let staged = RegistrationOptions::default();
        assert_eq!(staged.mrf_schedule, MrfSchedule::Staged);
        // 128 px: 3 levels reach 32 px, one more reaches 16 px.
        assert_eq!(staged.pyramid_depth(128), 4);
        // 48 px: the fourth level would have 6 px a side.
        assert_eq!(staged.pyramid_depth(48), 3);
        let paper = RegistrationOptions {
            mrf_schedule: MrfSchedule::Paper,
            ..RegistrationOptions::default()
        };
        assert_eq!(paper.pyramid_depth(128), 3);
        for optimizer in [OptimizerChoice::MrfPaper, OptimizerChoice::Simplex] {
            let o = RegistrationOptions::default().with_optimizer(optimizer);
            assert_eq!(o.pyramid_depth(1024), 3, "{optimizer}");
        }
    }

    #[test]
    fn old_method_keys_are_read_and_named_as_deprecated() {
        let old: RegistrationOptions =
            toml::from_str("labels = 5\nalpha = 0.5\nstep_fraction = 2.0").unwrap();
        let new: RegistrationOptions =
            toml::from_str("mrf_labels = 5\nmrf_alpha = 0.5\nslab_voxels = 2.0").unwrap();
        assert_eq!(old, new);
        assert_eq!(
            (new.mrf_labels, new.mrf_alpha, new.slab_voxels),
            (5, 0.5, 2.0)
        );
        let warnings = deprecated_method_keys(["levels", "labels", "step_fraction", "mrf_alpha"]);
        assert_eq!(warnings.len(), 2, "{warnings:?}");
        assert!(warnings[0].contains("`labels`") && warnings[0].contains("`mrf_labels`"));
        assert!(warnings[1].contains("`slab_voxels`"), "{warnings:?}");
        // What is written uses the new names only.
        let text = serde_json::to_string(&new).unwrap();
        assert!(
            text.contains("\"mrf_labels\"") && !text.contains("\"labels\""),
            "{text}"
        );
    }

    #[test]
    fn bad_values_name_their_field_in_the_same_words_as_the_parser() {
        let e = toml::from_str::<RegistrationOptions>("mrf_solver = \"trws\"")
            .unwrap_err()
            .to_string();
        let parsed = "trws".parse::<MrfSolverChoice>().unwrap_err().to_string();
        assert!(e.contains(&parsed), "{e}");
        let e = toml::from_str::<RegistrationOptions>("labelz = 3").unwrap_err();
        assert!(e.to_string().contains("labelz"), "{e}");
        let mut o = RegistrationOptions {
            mrf_labels: 4,
            ..RegistrationOptions::default()
        };
        assert!(o.validate().unwrap_err().to_string().contains("mrf_labels"));
        o.mrf_labels = 7;
        o.metric = MetricChoice::LocalNcc { patch: 4 };
        let e = o.validate().unwrap_err().to_string();
        assert!(e.contains("odd PATCH"), "{e}");
    }

    #[test]
    fn settings_that_would_abort_or_never_end_are_refused() {
        // Hostile values: each ran (or aborted allocating 4 GB) before its check.
        let d = RegistrationOptions::default;
        for (o, field) in [
            (
                RegistrationOptions {
                    cmaes_population: Some(1_000_000_000),
                    ..d()
                },
                "cmaes_population",
            ),
            (
                RegistrationOptions {
                    slab_voxels: 1e-30,
                    ..d()
                },
                "slab_voxels",
            ),
            (
                RegistrationOptions {
                    slab_voxels: 1e30,
                    ..d()
                },
                "slab_voxels",
            ),
            (
                RegistrationOptions {
                    coarse_slab_voxels: f64::NAN,
                    ..d()
                },
                "coarse_slab_voxels",
            ),
            (
                RegistrationOptions {
                    search_bound: [100.0, 100.0, 1e-9, 60.0, 60.0, 60.0],
                    ..d()
                },
                "search_bound[2]",
            ),
            (
                RegistrationOptions {
                    coarse_tolerance_factor: 1e300,
                    ..d()
                },
                "coarse_tolerance_factor",
            ),
            (
                RegistrationOptions {
                    ranges: [1e300; 6],
                    ..d()
                },
                "ranges[0]",
            ),
            (
                RegistrationOptions {
                    mrf_labels: 10_001,
                    ..d()
                },
                "mrf_labels",
            ),
        ] {
            let e = o.validate().unwrap_err().to_string();
            assert!(e.contains(field), "{field}: {e}");
        }
        assert!(RegistrationOptions {
            cmaes_population: Some(MAX_CMAES_POPULATION),
            ..d()
        }
        .validate()
        .is_ok());
    }

    #[test]
    fn coarse_slabs_apply_above_the_finest_level_only() {
        let toml_text = "slab_voxels = 1.0\ncoarse_slab_voxels = 2.0";
        let o: RegistrationOptions = toml::from_str(toml_text).unwrap();
        o.validate().unwrap();
        let slabs: Vec<f64> = (0..4).map(|l| o.level_slab_voxels(l)).collect();
        assert_eq!(slabs, vec![1.0, 2.0, 2.0, 2.0]);
        // The default: one-voxel slabs at the finest level, two-voxel ones above it.
        let d = RegistrationOptions::default();
        let slabs: Vec<f64> = (0..3).map(|l| d.level_slab_voxels(l)).collect();
        assert_eq!(slabs, vec![1.0, 2.0, 2.0]);
    }
}
