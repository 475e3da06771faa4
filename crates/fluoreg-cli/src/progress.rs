//! Progress display for long registrations: one line per pyramid level and per iteration on
//! stderr, and a spinner with the elapsed time while an iteration runs (terminals only).

use std::time::{Duration, Instant};

use fluoreg::Progress;
use indicatif::{ProgressBar, ProgressStyle};

/// Prints registration progress for one optimiser run.
pub struct Reporter {
    name: String,
    bar: ProgressBar,
    started: Instant,
}

impl Reporter {
    /// A reporter for the run of optimiser `name`.
    pub fn new(name: &str) -> Self {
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
                self.line(&format!(
                    "{} level {}/{}: {}x{} px, voxels {voxel_mm:.1} mm",
                    self.name,
                    levels - level,
                    levels,
                    detector.0,
                    detector.1
                ));
                self.bar
                    .set_message(format!("{}: level {}/{levels}", self.name, levels - level));
            }
            Progress::Iteration(r) => {
                self.line(&format!(
                    "  iter {:>3}  cost {:.5}  scale {:.3} mm {:.3} deg  evals {:>6}  {:.1} s",
                    r.iteration,
                    r.cost,
                    r.scale[..3].iter().cloned().fold(0.0, f64::max),
                    r.scale[3..].iter().cloned().fold(0.0, f64::max),
                    r.evaluations,
                    self.started.elapsed().as_secs_f64()
                ));
                self.bar
                    .set_message(format!("{}: iteration {} done", self.name, r.iteration));
            }
        }
    }

    /// Remove the spinner.
    pub fn finish(&self) {
        self.bar.finish_and_clear();
    }
}
