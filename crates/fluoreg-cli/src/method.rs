//! The method settings on the command line: the library's [`RegistrationOptions`] as flags,
//! with its defaults and its parsers, and the usage error that exits with 2.

use clap::Args;
use fluoreg::{MetricChoice, RegistrationOptions, RendererChoice};
use fluoreg::{MrfSchedule, MrfSolverChoice, MrfUpdateRule};

/// A bad command-line value found after clap parsed the line (a range the library checks):
/// reported like clap's own errors, with exit code 2.
#[derive(Debug)]
pub struct UsageError(pub String);

impl std::fmt::Display for UsageError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for UsageError {}

/// Refuse a bad command-line value with exit code 2.
/// A picture flag's file name, which must end in `.png` (the only format it is written in): a
/// usage error naming `flag` otherwise, so that no file gets bytes its name does not say.
pub fn png_name(flag: &str, path: &std::path::Path) -> anyhow::Result<()> {
    let png = path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"));
    if png {
        Ok(())
    } else {
        Err(usage(format!(
            "{flag} {}: expected a .png name (the picture is written as PNG)",
            path.display()
        )))
    }
}

pub fn usage(message: impl Into<String>) -> anyhow::Error {
    UsageError(message.into()).into()
}

/// clap's parser for any library choice: its `FromStr`, with the library's message (the same
/// words a case file gets).
pub fn parse_text<T>(text: &str) -> Result<T, String>
where
    T: std::str::FromStr,
    T::Err: std::fmt::Display,
{
    text.parse::<T>().map_err(|e| e.to_string())
}

fn defaults() -> RegistrationOptions {
    RegistrationOptions::default()
}

/// The method settings shared by the commands that register (`demo`, `experiment`); the
/// defaults are the library's ([`RegistrationOptions::default`]).
#[derive(Args, Debug, Clone)]
pub struct MethodArgs {
    /// Similarity measure: ncc, local-ncc[:PATCH], multiscale-ncc, grad-ncc[:SIGMA],
    /// grad-diff, mi[:BINS[:linear|parzen]], nmi[:BINS], ssd, pattern-intensity[:R[:SIGMA]].
    #[arg(long, default_value_t = defaults().metric, value_parser = parse_text::<MetricChoice>)]
    pub metric: MetricChoice,
    /// Pyramid levels, 1 (full resolution only) to 12.
    #[arg(long, default_value_t = defaults().levels)]
    pub levels: usize,
    /// DRR renderer: trilinear or siddon.
    #[arg(long, default_value_t = defaults().renderer, value_parser = parse_text::<RendererChoice>)]
    pub renderer: RendererChoice,
    /// MRF labels per parameter (odd, >= 3).
    #[arg(long, default_value_t = defaults().mrf_labels)]
    pub mrf_labels: usize,
    /// `--mrf-labels` under its name before 0.2.0: read, with a deprecation warning, until
    /// 0.3.0.
    #[arg(long = "labels", hide = true, conflicts_with = "mrf_labels")]
    pub old_labels: Option<usize>,
    /// MRF range shrink factor per iteration, in (0, 1).
    #[arg(long, default_value_t = defaults().mrf_alpha)]
    pub mrf_alpha: f64,
    /// `--mrf-alpha` under its name before 0.2.0 (see `--labels`).
    #[arg(long = "alpha", hide = true, conflicts_with = "mrf_alpha")]
    pub old_alpha: Option<f64>,
    /// MRF inference method: exact, expansion, trw-s, bp or icm.
    #[arg(long, default_value_t = defaults().mrf_solver, value_parser = parse_text::<MrfSolverChoice>)]
    pub mrf_solver: MrfSolverChoice,
    /// MRF update rule: paper or verified.
    #[arg(long, default_value_t = defaults().mrf_rule, value_parser = parse_text::<MrfUpdateRule>)]
    pub mrf_rule: MrfUpdateRule,
    /// MRF schedule: staged (adaptive ranges on a deeper pyramid's coarse levels, then a
    /// simplex finish), adaptive (ranges at an edge grow, at the centre shrink faster, every
    /// level) or paper (every range shrinks by alpha, every level).
    #[arg(long, default_value_t = defaults().mrf_schedule, value_parser = parse_text::<MrfSchedule>)]
    pub mrf_schedule: MrfSchedule,
    /// Compute the cost on a fixed, stratified sample of about N detector pixels per view
    /// and level (each with the pixels its measure reads around it), rendered alone
    /// [default: every pixel].
    #[arg(long, value_name = "N")]
    pub sample_rays: Option<usize>,
    /// Half-widths of the search region around the start, TX,TY,TZ,RX,RY,RZ (mm, degrees): a
    /// pose beyond costs the measure's worst value; the result says when the found pose lies
    /// at the bound [default: 100,100,100,60,60,60].
    #[arg(long, value_delimiter = ',', value_name = "MM,MM,MM,DEG,DEG,DEG")]
    pub search_bound: Option<Vec<f64>>,
    /// A DRR must show the CT on at least this fraction of the pixels it shows it on at the
    /// start, else the view costs the measure's worst value (0: no rule).
    #[arg(long, default_value_t = defaults().min_coverage)]
    pub min_coverage: f64,
    /// The trilinear renderer's slab thickness at the finest level, voxels: one sample per
    /// slab of this many voxels along each ray (2: about 1.5 times faster DRRs, a coarser model
    /// of the line integral); the case file's `slab_voxels`.
    #[arg(long, default_value_t = defaults().slab_voxels)]
    pub slab_voxels: f64,
    /// The slab thickness on the levels above the finest, voxels (the same as --slab-voxels:
    /// one thickness everywhere); the case file's `coarse_slab_voxels`.
    #[arg(long, default_value_t = defaults().coarse_slab_voxels)]
    pub coarse_slab_voxels: f64,
}

/// A pose flag's six numbers `tx,ty,tz,rx,ry,rz` (mm, degrees), checked: six, all finite, the
/// rotations within one turn ([`fluoreg::check_pose_params`]; a usage error naming `flag`
/// otherwise).
pub fn pose_flag(flag: &str, values: &[f64]) -> anyhow::Result<[f64; 6]> {
    let Ok(p) = <[f64; 6]>::try_from(values) else {
        return Err(usage(format!(
            "{flag}: expected 6 numbers tx,ty,tz,rx,ry,rz, got {}",
            values.len()
        )));
    };
    fluoreg::check_pose_params(&p).map_err(|e| usage(format!("{flag}: {e}")))?;
    Ok(p)
}

impl MethodArgs {
    /// The MRF's labels: `--mrf-labels`, or `--labels` where the old name was used.
    pub fn labels(&self) -> usize {
        self.old_labels.unwrap_or(self.mrf_labels)
    }

    /// The MRF's shrink factor: `--mrf-alpha`, or `--alpha` where the old name was used.
    pub fn alpha(&self) -> f64 {
        self.old_alpha.unwrap_or(self.mrf_alpha)
    }

    /// The library's deprecation warning for each flag used under its old name, with the
    /// flag to use instead.
    pub fn deprecation_warnings(&self) -> Vec<String> {
        let used = [
            ("labels", self.old_labels.is_some()),
            ("alpha", self.old_alpha.is_some()),
        ];
        fluoreg::RENAMED_METHOD_KEYS
            .iter()
            .filter(|(old, _)| used.contains(&(*old, true)))
            .flat_map(|(old, new)| {
                let flag = new.replace('_', "-");
                fluoreg::deprecated_method_keys([*old])
                    .into_iter()
                    .map(move |w| format!("{w}; on the command line --{old} is --{flag}"))
            })
            .collect()
    }

    /// Print [`Self::deprecation_warnings`], once, where a command starts.
    pub fn warn_deprecated(&self) {
        for warning in self.deprecation_warnings() {
            tell!("warning: {warning}");
        }
    }

    /// The library settings these flags describe (optimiser: the library's default, the
    /// MRF), checked: a bad value is a usage error naming its flag's field.
    pub fn options(&self) -> anyhow::Result<RegistrationOptions> {
        let options = RegistrationOptions {
            metric: self.metric.clone(),
            levels: self.levels,
            renderer: self.renderer,
            mrf_labels: self.labels(),
            mrf_alpha: self.alpha(),
            mrf_solver: self.mrf_solver,
            mrf_rule: self.mrf_rule,
            mrf_schedule: self.mrf_schedule,
            sample_rays: self.sample_rays,
            search_bound: match &self.search_bound {
                None => defaults().search_bound,
                Some(b) => b
                    .as_slice()
                    .try_into()
                    .map_err(|_| usage("--search-bound: expected 6 numbers"))?,
            },
            min_coverage: self.min_coverage,
            slab_voxels: self.slab_voxels,
            coarse_slab_voxels: self.coarse_slab_voxels,
            ..RegistrationOptions::default()
        };
        options.validate().map_err(|e| usage(e.to_string()))?;
        Ok(options)
    }
}

/// The region a search without a start explores, as flags (the case file's
/// `[start.region]`, `fluoreg::SearchRegion`); each flag left out keeps the base region's
/// value.
#[derive(Args, Debug, Clone, Default)]
pub struct RegionArgs {
    /// Region: head-first, feet-first or either [default: either].
    #[arg(long, value_parser = parse_text::<fluoreg::Orientation>)]
    pub region_orientation: Option<fluoreg::Orientation>,
    /// Region: largest angle of the CT's superior axis from the table's axis, degrees
    /// [default: 45].
    #[arg(long)]
    pub region_tilt_deg: Option<f64>,
    /// Region: roll about the superior axis, FROM,TO degrees (0 supine, 180 prone)
    /// [default: -180,180].
    #[arg(long, value_delimiter = ',', num_args = 1, allow_hyphen_values = true)]
    pub region_roll_deg: Option<Vec<f64>>,
    /// Region: half-widths X,Y,Z of the box of CT-centre positions about the isocentre, mm
    /// [default: 100,100,100].
    #[arg(long, value_delimiter = ',', num_args = 1)]
    pub region_translation_mm: Option<Vec<f64>>,
}

impl RegionArgs {
    /// Whether any region flag was given.
    pub fn any(&self) -> bool {
        self.region_orientation.is_some()
            || self.region_tilt_deg.is_some()
            || self.region_roll_deg.is_some()
            || self.region_translation_mm.is_some()
    }

    /// `base` with the region flags given applied, checked.
    pub fn region(&self, base: &fluoreg::SearchRegion) -> anyhow::Result<fluoreg::SearchRegion> {
        let mut region = base.clone();
        if let Some(o) = self.region_orientation {
            region.orientation = o;
        }
        if let Some(t) = self.region_tilt_deg {
            region.tilt_deg = t;
        }
        if let Some(r) = &self.region_roll_deg {
            let [from, to] = r[..] else {
                return Err(usage(
                    "--region-roll-deg: expected FROM,TO (two angles, degrees)",
                ));
            };
            region.roll_deg = [from, to];
        }
        if let Some(t) = &self.region_translation_mm {
            let [x, y, z] = t[..] else {
                return Err(usage(
                    "--region-translation-mm: expected X,Y,Z (three half-widths, mm)",
                ));
            };
            region.translation_mm = [x, y, z];
        }
        region
            .validate()
            .map_err(|e| usage(format!("--region-*: {e}")))?;
        Ok(region)
    }
}

/// Where a registration starts, and the region a search without a start explores.
#[derive(Args, Debug, Clone)]
pub struct StartArgs {
    /// `global` (no start pose: the global search over the region), `multistart` (the
    /// brute-force baseline over the region) or `local` (from the start pose).
    #[arg(long = "start", value_parser = parse_text::<fluoreg::StartSearch>)]
    pub search: Option<fluoreg::StartSearch>,
    /// The region.
    #[command(flatten)]
    pub region: RegionArgs,
}

impl StartArgs {
    /// Whether any region flag was given.
    pub fn has_region_flags(&self) -> bool {
        self.region.any()
    }

    /// `base` with the region flags given applied, checked.
    pub fn region(&self, base: &fluoreg::SearchRegion) -> anyhow::Result<fluoreg::SearchRegion> {
        self.region.region(base)
    }
}
