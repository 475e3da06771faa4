//! The similarity-measure study on the phantom (slow: ignored by default).
//!
//! `cargo test --release -p fluoreg --test it metric_study -- --ignored --nocapture`
//! prints the table that BENCHMARKS.md records.

use fluoreg::eval::{add_uniform_noise, detected_intensity, line_integral_from_intensity};
use fluoreg::{MetricChoice, RegistrationOptions};
use rand::SeedableRng;

use crate::{case, check, evaluate, OFFSET};

#[test]
#[ignore = "slow (minutes): run with --ignored metric_study"]
fn metric_study_on_the_phantom() {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    // (a) Targets as the DRR sees them (line integral), with 20 % uniform noise.
    let mut matched = case(OFFSET);
    for v in &mut matched.views {
        add_uniform_noise(&mut v.image, 0.2, &mut rng);
    }
    // (b) Targets through another intensity mapping: detected photons I0 exp(-L) with Poisson
    // noise (I0 = 10^4) and a 1-pixel blur, while the DRRs stay line integrals.
    let mut mismatched = case(OFFSET);
    for v in &mut mismatched.views {
        v.image = detected_intensity(&v.image, 1e4, 1.0, &mut rng);
    }
    // (c) The intensity targets of (b) after the flat-field log transform, ln(I0 / I).
    let mut log_converted = case(OFFSET);
    for (v, m) in log_converted.views.iter_mut().zip(&mismatched.views) {
        v.image = line_integral_from_intensity(&m.image, 1e4);
    }
    let required = ["local-ncc:11", "grad-ncc:0", "grad-diff", "mi:64:parzen"];
    println!(
        "| metric | (a) line-integral target | (b) intensity target | (c) (b) log-converted |"
    );
    println!("| --- | --- | --- | --- |");
    let mut failures = Vec::new();
    let mut initial_tre = 0.0;
    // Every measure at its defaults, plus two variants that answer questions the defaults
    // raise: gradient NCC with smoothing against the blurred targets, MI with finer bins for
    // the exponential targets' compressed range.
    let mut choices = MetricChoice::all_defaults();
    choices.push("grad-ncc:1".parse().expect("valid"));
    choices.push("mi:256:parzen".parse().expect("valid"));
    for choice in choices {
        let options = RegistrationOptions::default()
            .with_levels(2)
            .with_metric(choice.clone());
        let a = evaluate(&matched, &options);
        let b = evaluate(&mismatched, &options);
        let c = evaluate(&log_converted, &options);
        initial_tre = a.initial_tre;
        let cell = |tre: f64| {
            let verdict = if tre < 1.0 { "converged" } else { "failed" };
            format!("{tre:.3} mm ({verdict})")
        };
        println!(
            "| `{choice}` | {} | {} | {} |",
            cell(a.tre),
            cell(b.tre),
            cell(c.tre)
        );
        if required.contains(&choice.to_string().as_str()) && a.tre >= 1.0 {
            failures.push((choice.to_string(), a.tre));
        }
    }
    println!("(initial TRE {initial_tre:.2} mm for every run; converged = final TRE < 1 mm)");
    for (name, tre) in &failures {
        check(&format!("{name} final TRE (mm)"), *tre, 1.0);
    }
}
