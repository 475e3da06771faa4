//! Progress display for long registrations on stderr: one line per pyramid level when the
//! level ends (its detector, voxels, iterations, final cost and time), a live spinner with the
//! level, iteration and elapsed time while it runs (terminals only), and with `--verbose` one
//! line per iteration as well.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use fluoreg::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// Prints registration progress for one optimiser run.
pub struct Reporter {
    name: String,
    bar: ProgressBar,
    started: Instant,
    verbose: bool,
    /// The level under way, printed when the next one starts or the run ends.
    level: RefCell<Option<LevelLine>>,
}

/// What the summary line of one level says.
struct LevelLine {
    /// "level 2/3: 64x64 px, voxels 3.0 mm".
    heading: String,
    started: Instant,
    iterations: usize,
    cost: Option<f64>,
    /// The run's evaluations when the level started and after its last iteration.
    evaluations_before: usize,
    evaluations: usize,
}

impl Reporter {
    /// A reporter for the run of optimiser `name`; `verbose` adds a line per iteration.
    pub fn new(name: &str, verbose: bool) -> Self {
        let bar = ProgressBar::new_spinner();
        bar.set_style(
            ProgressStyle::with_template("{spinner} {msg} [{elapsed}]")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.enable_steady_tick(Duration::from_millis(120));
        bar.set_message(format!("{name}: building the pyramid"));
        Self {
            name: name.into(),
            bar,
            started: Instant::now(),
            verbose,
            level: RefCell::new(None),
        }
    }

    /// Print a permanent line above the spinner.
    pub fn line(&self, text: &str) {
        self.bar.suspend(|| tell!("{text}"));
    }

    /// Handle one progress event from the library.
    pub fn event(&self, event: Progress<'_>) {
        match event {
            Progress::Level {
                level,
                levels,
                detector,
                voxel_mm,
            } => {
                let evaluations = self.flush_level();
                let heading = format!(
                    "level {}/{levels}: {}x{} px, voxels {voxel_mm:.1} mm",
                    levels - level,
                    detector.0,
                    detector.1
                );
                if self.verbose {
                    self.line(&format!("{} {heading}", self.name));
                }
                self.bar.set_message(format!("{} {heading}", self.name));
                *self.level.borrow_mut() = Some(LevelLine {
                    heading,
                    started: Instant::now(),
                    iterations: 0,
                    cost: None,
                    evaluations_before: evaluations,
                    evaluations,
                });
            }
            Progress::Iteration(r) => {
                if self.verbose {
                    self.line(&format!(
                        "  iter {:>3}  cost {:.5}  scale {:.3} mm {:.3} deg  evals {:>6}  {:.1} s",
                        r.iteration,
                        r.cost,
                        r.scale[..3].iter().cloned().fold(0.0, f64::max),
                        r.scale[3..].iter().cloned().fold(0.0, f64::max),
                        r.evaluations,
                        self.started.elapsed().as_secs_f64()
                    ));
                }
                let mut level = self.level.borrow_mut();
                if let Some(level) = level.as_mut() {
                    level.iterations += 1;
                    level.cost = Some(r.cost);
                    level.evaluations = r.evaluations;
                    self.bar.set_message(format!(
                        "{} {}, iteration {}, cost {:.5}",
                        self.name, level.heading, level.iterations, r.cost
                    ));
                }
            }
            Progress::Global { stage } => {
                self.line(&format!(
                    "{} global search: {stage} ({:.1} s)",
                    self.name,
                    self.started.elapsed().as_secs_f64()
                ));
                self.bar
                    .set_message(format!("{} global search: {stage}", self.name));
            }
            // An event added to the library after this reporter: nothing to show.
            _ => {}
        }
    }

    /// Print the summary line of the level under way, if any; returns the run's evaluations
    /// so far.
    fn flush_level(&self) -> usize {
        let Some(level) = self.level.borrow_mut().take() else {
            return 0;
        };
        let cost = level
            .cost
            .map_or_else(|| "no iteration".to_string(), |c| format!("cost {c:.5}"));
        self.line(&format!(
            "{} {}: {} iterations, {}, {} evaluations, {:.1} s",
            self.name,
            level.heading,
            level.iterations,
            cost,
            level.evaluations - level.evaluations_before,
            level.started.elapsed().as_secs_f64()
        ));
        level.evaluations
    }

    /// Print the last level's line and remove the spinner.
    pub fn finish(&self) {
        self.flush_level();
        self.bar.finish_and_clear();
    }
}
