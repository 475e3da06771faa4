//! `fluoreg study robustness`: the MRF's sensitivity to its label count and shrink factor, as
//! in the paper's robustness experiment, on the built-in phantom.

use std::time::Instant;

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use fluoreg::eval::protocol::TwoViewSetup;
use fluoreg::eval::{default_target_points, mean_tre};
use fluoreg::optim::mrf::UpdateRule;
use fluoreg::{register, RegistrationOptions};

use crate::method::parse_text;
use rand::SeedableRng;
use serde_json::json;

/// Studies.
#[derive(Subcommand, Debug)]
pub enum StudyCommand {
    /// MRF success rate and time for every (labels, alpha) pair on the same seeded cases.
    Robustness(RobustnessArgs),
}

/// Arguments of `fluoreg study robustness`.
#[derive(Args, Debug)]
pub struct RobustnessArgs {
    /// Label counts to try (odd, >= 3).
    #[arg(long, value_delimiter = ',', default_value = "3,5,7,9,11")]
    pub labels: Vec<usize>,
    /// Shrink factors to try, in (0, 1).
    #[arg(long, value_delimiter = ',', default_value = "0.5,0.6,0.7,0.8,0.9")]
    pub alphas: Vec<f64>,
    /// Cases (random offsets) per setting; every setting sees the same cases.
    #[arg(long, default_value_t = 5)]
    pub runs: usize,
    /// Seed of the cases.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Update rule of every run.
    #[arg(long, default_value_t = UpdateRule::Paper, value_parser = parse_text::<UpdateRule>)]
    pub rule: UpdateRule,
    /// Success threshold on the final TRE, mm (van de Kraats et al.: 2 mm).
    #[arg(long, default_value_t = 2.0)]
    pub success_mm: f64,
    /// Largest translation of the offsets, mm.
    #[arg(long, default_value_t = 20.0)]
    pub max_translation_mm: f64,
    /// Largest rotation of the offsets, degrees.
    #[arg(long, default_value_t = 10.0)]
    pub max_rotation_deg: f64,
    /// Write the table and every run as JSON here too.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

/// Run a study.
pub fn run(command: &StudyCommand) -> Result<()> {
    let StudyCommand::Robustness(args) = command;
    if args.runs == 0 {
        bail!("--runs: expected at least 1");
    }
    if let Some(l) = args.labels.iter().find(|&&l| l < 3 || l % 2 == 0) {
        bail!("--labels: expected odd counts >= 3, got {l}");
    }
    if let Some(a) = args.alphas.iter().find(|a| !(**a > 0.0 && **a < 1.0)) {
        bail!("--alphas: expected factors in (0, 1), got {a}");
    }
    let setup = TwoViewSetup::small()?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(args.seed);
    let cases: Vec<_> = (0..args.runs)
        .map(|_| {
            setup.case(
                &mut rng,
                args.max_translation_mm,
                args.max_rotation_deg,
                0.2,
            )
        })
        .collect();
    let points = default_target_points(&setup.volume.grid);
    let rule = args.rule;
    let total = args.labels.len() * args.alphas.len() * args.runs;
    eprintln!(
        "robustness study: {} settings x {} cases on a 64^3 phantom, 2 views of 80 x 80 px, \
         20 % noise, {} rule",
        args.labels.len() * args.alphas.len(),
        args.runs,
        rule
    );
    let started = Instant::now();
    let mut rows = Vec::new();
    let mut done = 0;
    for &labels in &args.labels {
        for &alpha in &args.alphas {
            let options = RegistrationOptions {
                labels,
                alpha,
                mrf_rule: rule,
                ..RegistrationOptions::default().with_levels(2)
            };
            let (mut times, mut tres, mut successes) = (Vec::new(), Vec::new(), 0);
            let mut runs_json = Vec::new();
            for (k, case) in cases.iter().enumerate() {
                let result = register(
                    &setup.volume,
                    &case.views,
                    &case.start,
                    &options,
                    &mut |_| {},
                )?;
                let tre = mean_tre(
                    &case.truth.world_from_ct(),
                    &result.pose.world_from_ct(),
                    &points,
                );
                let initial = mean_tre(
                    &case.truth.world_from_ct(),
                    &case.start.world_from_ct(),
                    &points,
                );
                successes += (tre < args.success_mm) as usize;
                times.push(result.wall_s);
                tres.push(tre);
                runs_json.push(
                    json!({"case": k, "initial_tre_mm": initial, "final_tre_mm": tre,
                    "wall_s": result.wall_s, "drr_count": result.drr_count}),
                );
                done += 1;
                let elapsed = started.elapsed().as_secs_f64();
                eprintln!(
                    "  [{done}/{total}] L = {labels}, alpha = {alpha}: case {k}: {initial:.2} -> {tre:.3} mm in {:.1} s (ETA {:.0} s)",
                    result.wall_s,
                    elapsed / done as f64 * (total - done) as f64
                );
            }
            rows.push((
                labels,
                alpha,
                successes,
                median(&mut times),
                median(&mut tres),
                runs_json,
            ));
        }
    }
    println!(
        "| labels | alpha | success (TRE < {} mm) | median final TRE | median time |",
        args.success_mm
    );
    println!("| --- | --- | --- | --- | --- |");
    for (labels, alpha, successes, time, tre, _) in &rows {
        println!(
            "| {labels} | {alpha} | {successes}/{} | {tre:.3} mm | {time:.1} s |",
            args.runs
        );
    }
    if let Some(path) = &args.json {
        let value = json!({
            "study": "robustness",
            "rule": rule,
            "seed": args.seed,
            "runs": args.runs,
            "success_mm": args.success_mm,
            "settings": rows.iter().map(|(l, a, s, t, tre, runs)| json!({
                "labels": l, "alpha": a, "successes": s, "median_wall_s": t,
                "median_final_tre_mm": tre, "runs": runs,
            })).collect::<Vec<_>>(),
        });
        fluoreg_io::write_json(path, &value)?;
    }
    Ok(())
}
