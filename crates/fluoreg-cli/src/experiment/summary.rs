//! The summary of an experiment: a table per optimiser (Markdown and JSON) and the plots.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

use anyhow::Result;
use fluoreg::eval::experiment::{success_by_bin, summarize, Protocol, RunOutcome, Summary};

use crate::plot::{save_plot, Plot, Series};
use fluoreg_io::experiment::{Config, Method, RunRecord};

/// Summary statistics, table and plots of a set of runs, written into `out`.
pub(super) fn report(out: &Path, config: &Config, records: &[RunRecord]) -> Result<()> {
    // One order, whatever order the runs finished in, so that sums round the same way.
    let mut records = records.to_vec();
    records.sort_by_key(|r| (r.run, r.method()));
    let records = &records[..];
    let expected = config.methods().len() * config.runs;
    if records.len() < expected {
        tell!(
            "note: {} of the experiment's {expected} registrations are here (a shard, or \
             runs still missing); the summary covers those",
            records.len()
        );
    }
    let mut by_method: BTreeMap<Method, Vec<&RunRecord>> = BTreeMap::new();
    for r in records {
        by_method.entry(r.method()).or_default().push(r);
    }
    let summaries: Vec<(Method, Summary, f64)> = by_method
        .iter()
        .map(|(m, rs)| {
            let outcomes: Vec<RunOutcome> = rs.iter().map(|r| r.outcome()).collect();
            let drrs: Vec<f64> = rs.iter().map(|r| r.drr_count as f64).collect();
            (
                *m,
                summarize(&outcomes, config.success_mm, config.bin_mm),
                fluoreg::eval::experiment::median(&drrs),
            )
        })
        .collect();
    let table = markdown_table(config, &summaries);
    let heading = heading(config, records);
    let detector: Vec<(Method, DetectorCounts)> = by_method
        .iter()
        .map(|(m, rs)| (*m, DetectorCounts::of(rs, config.success_mm)))
        .collect();
    let confidence_table = confidence_table(config, &detector)
        + &calibration_table(config, &by_method)
        + &global_table(config, &by_method);
    say_raw!("{heading}{table}{confidence_table}");
    fluoreg_io::atomic_write(&out.join("summary.md"), |w| {
        w.write_all(heading.as_bytes())?;
        w.write_all(table.as_bytes())?;
        w.write_all(confidence_table.as_bytes())
    })?;
    let mut json = summary_json(config, records.len(), &summaries, &by_method);
    json["confidence"] = serde_json::json!(detector
        .iter()
        .map(|(m, c)| serde_json::json!({"method": m.name(), "counts": c}))
        .collect::<Vec<_>>());
    fluoreg_io::write_json(&out.join("summary.json"), &json)?;
    write_plots(out, config, &by_method)?;
    tell!("wrote {}", out.display());
    Ok(())
}

/// One summary per method: the statistics and the median DRR count.
type Summaries = [(Method, Summary, f64)];

/// The Markdown table, one row per method.
fn markdown_table(config: &Config, summaries: &Summaries) -> String {
    let one_view = config.protocol == Protocol::OneView;
    let mut table = format!(
        "| optimiser | runs | success (< {s} mm) | < 1 mm | mean final TRE (successes) | \
         median final TRE (successes) |{pe} capture range | median time | median DRRs |\n\
         | --- | --- | --- | --- | --- | --- |{pe_sep} --- | --- | --- |\n",
        s = config.success_mm,
        pe = if one_view {
            " median PE (successes) |"
        } else {
            ""
        },
        pe_sep = if one_view { " --- |" } else { "" },
    );
    for (m, s, drrs) in summaries {
        table.push_str(&format!(
            "| {} | {} | {} ({:.0} %) | {} | {} | {} |{} {:.0} mm | {:.1} s | {:.0} |\n",
            m.name(),
            s.runs,
            s.successes,
            100.0 * s.successes as f64 / s.runs.max(1) as f64,
            s.successes_below_1mm,
            or_none(s.mean_success_tre_mm, "mm"),
            or_none(s.median_success_tre_mm, "mm"),
            if one_view {
                format!(" {} |", or_none(s.median_success_pe_px, "px"))
            } else {
                String::new()
            },
            s.capture_range_mm,
            s.median_wall_s,
            drrs
        ));
    }
    table
}

/// The line above the table: protocol, volume, seed, the spread of initial mTRE.
fn heading(config: &Config, records: &[RunRecord]) -> String {
    let initial: Vec<f64> = records.iter().map(|r| r.initial_tre_mm).collect();
    format!(
        "{} experiment, volume {}, seed {}: initial mTRE {:.1} .. {:.1} mm (median {:.1} mm); \
         capture range = last {} mm bin of initial mTRE up to which >= 95 % succeed\n\n",
        config.protocol,
        config.volume,
        config.seed,
        initial.iter().copied().fold(f64::INFINITY, f64::min),
        initial.iter().copied().fold(0.0, f64::max),
        fluoreg::eval::experiment::median(&initial),
        config.bin_mm
    )
}

/// summary.json.
fn summary_json(
    config: &Config,
    registrations: usize,
    summaries: &Summaries,
    by_method: &BTreeMap<Method, Vec<&RunRecord>>,
) -> serde_json::Value {
    serde_json::json!({
        "protocol": config.protocol,
        "success_mm": config.success_mm,
        "bin_mm": config.bin_mm,
        "registrations": registrations,
        "optimizers": summaries.iter().map(|(m, s, drrs)| with_success_stats(s, serde_json::json!({
            "optimizer": m.optimizer,
            "method": m.name(),
            "grid": m.grid,
            "runs": s.runs,
            "successes": s.successes,
            "successes_below_1mm": s.successes_below_1mm,
            "capture_range_mm": s.capture_range_mm,
            "median_wall_s": s.median_wall_s,
            "median_drr_count": drrs,
            "success_by_bin": success_by_bin(
                &by_method[m].iter().map(|r| r.outcome()).collect::<Vec<_>>(),
                config.success_mm,
                config.bin_mm,
            ).iter().map(|b| serde_json::json!({
                "lo_mm": b.lo_mm, "hi_mm": b.hi_mm, "runs": b.runs, "successes": b.successes,
            })).collect::<Vec<_>>(),
        }))).collect::<Vec<_>>(),
    })
}

/// The success rate per bin of initial mTRE, one line per method.
fn write_rate_plot(
    out: &Path,
    config: &Config,
    by_method: &BTreeMap<Method, Vec<&RunRecord>>,
    title: &str,
) -> Result<()> {
    let rates: Vec<Series> = by_method
        .iter()
        .map(|(m, rs)| {
            let outcomes: Vec<RunOutcome> = rs.iter().map(|r| r.outcome()).collect();
            Series {
                name: m.name(),
                points: success_by_bin(&outcomes, config.success_mm, config.bin_mm)
                    .iter()
                    .filter(|b| b.runs > 0)
                    .map(|b| {
                        (
                            0.5 * (b.lo_mm + b.hi_mm),
                            100.0 * b.successes as f64 / b.runs as f64,
                        )
                    })
                    .collect(),
            }
        })
        .collect();
    save_plot(
        &out.join("success_by_bin"),
        &Plot::Rate {
            title: format!(
                "Success (final mTRE < {} mm) per {} mm bin, {title}",
                config.success_mm, config.bin_mm
            ),
            x_label: "initial mTRE (mm), bin centre".into(),
            y_label: "success rate (%)".into(),
            series: rates,
        },
    )?;
    Ok(())
}

/// `entry` with the successes' statistics of `s` where there are successes: absent, never
/// null or NaN, without any.
fn with_success_stats(s: &Summary, mut entry: serde_json::Value) -> serde_json::Value {
    for (key, value) in [
        ("mean_success_tre_mm", s.mean_success_tre_mm),
        ("median_success_tre_mm", s.median_success_tre_mm),
        ("median_success_pe_px", s.median_success_pe_px),
    ] {
        if let Some(v) = value {
            entry[key] = serde_json::json!(v);
        }
    }
    entry
}

/// A statistic of the successes for the table: `0.123 mm`, or `none` without a success.
fn or_none(v: Option<f64>, unit: &str) -> String {
    v.map_or_else(|| "none".into(), |v| format!("{v:.3} {unit}"))
}

fn write_plots(
    out: &Path,
    config: &Config,
    by_method: &BTreeMap<Method, Vec<&RunRecord>>,
) -> Result<()> {
    let series = |f: &dyn Fn(&RunRecord) -> Option<(f64, f64)>| -> Vec<Series> {
        by_method
            .iter()
            .map(|(m, rs)| Series {
                name: m.name(),
                points: rs.iter().filter_map(|r| f(r)).collect(),
            })
            .collect()
    };
    let title = format!("{} ({})", config.protocol, volume_name(config));
    save_plot(
        &out.join("tre_scatter"),
        &Plot::Scatter {
            title: format!("Initial vs final mTRE, {title}"),
            x_label: "initial mTRE (mm)".into(),
            y_label: "final mTRE (mm)".into(),
            series: series(&|r| Some((r.initial_tre_mm, r.final_tre_mm))),
            diagonal: true,
            y_max: None,
        },
    )?;
    save_plot(
        &out.join("tre_scatter_successes"),
        &Plot::Scatter {
            title: format!("Successes (final mTRE < {} mm), {title}", config.success_mm),
            x_label: "initial mTRE (mm)".into(),
            y_label: "final mTRE (mm)".into(),
            series: series(&|r| {
                (r.final_tre_mm < config.success_mm).then_some((r.initial_tre_mm, r.final_tre_mm))
            }),
            diagonal: false,
            y_max: Some(config.success_mm),
        },
    )?;
    if config.protocol == Protocol::OneView {
        save_plot(
            &out.join("pe_scatter"),
            &Plot::Scatter {
                title: format!("Initial vs final projection error, {title}"),
                x_label: "initial PE (px)".into(),
                y_label: "final PE (px)".into(),
                series: series(&|r| Some((r.mean_initial_pe_px(), r.mean_final_pe_px()))),
                diagonal: true,
                y_max: None,
            },
        )?;
    }
    write_calibration_plot(out, config, by_method, &title)?;
    write_rate_plot(out, config, by_method, &title)
}

/// The failure detector's verdicts against the true outcome, for runs that carry one.
#[derive(Clone, Debug, Default, serde::Serialize)]
struct DetectorCounts {
    /// Runs with a confidence record.
    assessed: usize,
    /// Failures (final mTRE >= the success threshold) and how many were flagged (doubtful or
    /// failed).
    failures: usize,
    failures_flagged: usize,
    /// Successes and how many were flagged (false alarms).
    successes: usize,
    successes_flagged: usize,
    /// Verdict counts: ok, doubtful, failed.
    ok: usize,
    doubtful: usize,
    failed: usize,
}

impl DetectorCounts {
    fn of(runs: &[&RunRecord], success_mm: f64) -> Self {
        use fluoreg::Verdict;
        let mut c = Self::default();
        for r in runs {
            let Some(conf) = &r.confidence else { continue };
            c.assessed += 1;
            let flagged = conf.verdict != Verdict::Ok;
            match conf.verdict {
                Verdict::Ok => c.ok += 1,
                Verdict::Doubtful => c.doubtful += 1,
                Verdict::Failed => c.failed += 1,
                // A verdict added to the library after this table is counted as a doubt.
                _ => c.doubtful += 1,
            }
            if r.final_tre_mm < success_mm {
                c.successes += 1;
                c.successes_flagged += usize::from(flagged);
            } else {
                c.failures += 1;
                c.failures_flagged += usize::from(flagged);
            }
        }
        c
    }
}

/// The detector table: per method, failures flagged and false alarms.
fn confidence_table(config: &Config, detector: &[(Method, DetectorCounts)]) -> String {
    if detector.iter().all(|(_, c)| c.assessed == 0) {
        return String::new();
    }
    let pct = |a: usize, b: usize| {
        if b == 0 {
            "none".to_string()
        } else {
            format!("{:.0} %", 100.0 * a as f64 / b as f64)
        }
    };
    let mut t = format!(
        "\nFailure detector (flagged = verdict doubtful or failed; failure = final mTRE >= {} \
         mm):\n\n| optimiser | assessed | failures flagged | false alarms on successes | ok / \
         doubtful / failed |\n| --- | --- | --- | --- | --- |\n",
        config.success_mm
    );
    for (m, c) in detector {
        t.push_str(&format!(
            "| {} | {} | {} of {} ({}) | {} of {} ({}) | {} / {} / {} |\n",
            m.name(),
            c.assessed,
            c.failures_flagged,
            c.failures,
            pct(c.failures_flagged, c.failures),
            c.successes_flagged,
            c.successes,
            pct(c.successes_flagged, c.successes),
            c.ok,
            c.doubtful,
            c.failed
        ));
    }
    t
}

/// Per method and parameter, on successes: the RMS observed error against the RMS predicted
/// standard deviation.
///
/// A rotation error is the difference of the two rotations' canonical angles (each
/// re-expressed by `angles_deg_from_rotation`, `ry` in [-90, 90]), wrapped to (-180, 180]: the
/// same rotation written as `rx + 180, 180 - ry, rz + 180` (as a search from another
/// orientation may write it) is no error.
fn calibration_table(config: &Config, by_method: &BTreeMap<Method, Vec<&RunRecord>>) -> String {
    let mut rows = String::new();
    for (m, rs) in by_method {
        let ok: Vec<(&RunRecord, &fluoreg::Confidence)> = rs
            .iter()
            .filter(|r| r.final_tre_mm < config.success_mm)
            .filter_map(|r| r.confidence.as_ref().map(|c| (*r, c)))
            .collect();
        if ok.is_empty() {
            continue;
        }
        let rms = |f: &dyn Fn(&RunRecord, &fluoreg::Confidence) -> f64| {
            (ok.iter().map(|(r, c)| f(r, c).powi(2)).sum::<f64>() / ok.len() as f64).sqrt()
        };
        let cells: Vec<String> = (0..6)
            .map(|i| {
                let observed = rms(&|r, _| parameter_error(r, i));
                let predicted = rms(&|_, c| c.sd[i]);
                format!(
                    "{observed:.3} / {predicted:.3} ({:.1})",
                    observed / predicted
                )
            })
            .collect();
        rows.push_str(&format!(
            "| {} | {} | {} |\n",
            m.name(),
            ok.len(),
            cells.join(" | ")
        ));
    }
    if rows.is_empty() {
        return rows;
    }
    format!(
        "\nUncertainty on successes: RMS observed error / RMS predicted sd (ratio), mm and \
         degrees:\n\n| optimiser | runs | tx | ty | tz | rx | ry | rz |\n| --- | --- | --- | --- \
         | --- | --- | --- | --- |\n{rows}"
    )
}

/// Predicted standard deviation against the observed error, per parameter, on successes.
fn write_calibration_plot(
    out: &Path,
    config: &Config,
    by_method: &BTreeMap<Method, Vec<&RunRecord>>,
    title: &str,
) -> Result<()> {
    let mut translations = Vec::new();
    let mut rotations = Vec::new();
    for r in by_method.values().flatten() {
        let Some(c) = &r.confidence else { continue };
        if r.final_tre_mm >= config.success_mm {
            continue;
        }
        for i in 0..6 {
            let point = (c.sd[i], (r.found[i] - r.offset[i]).abs());
            if i < 3 {
                translations.push(point);
            } else {
                rotations.push(point);
            }
        }
    }
    if translations.is_empty() {
        return Ok(());
    }
    save_plot(
        &out.join("confidence_calibration"),
        &Plot::Scatter {
            title: format!("Predicted sd vs observed error, successes, {title}"),
            x_label: "predicted standard deviation (mm or degrees)".into(),
            y_label: "observed |error| (mm or degrees)".into(),
            series: vec![
                Series {
                    name: "translations (mm)".into(),
                    points: translations,
                },
                Series {
                    name: "rotations (degrees)".into(),
                    points: rotations,
                },
            ],
            diagonal: true,
            y_max: None,
        },
    )
}

/// The volume's file name, for plot titles.
fn volume_name(config: &Config) -> String {
    Path::new(&config.volume).file_name().map_or_else(
        || config.volume.clone(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// The global protocol's table: per method, success over the truths in the region, per bin of
/// 45 degrees of roll about the long axis and per orientation; median and 95th-percentile
/// time; and how many truths outside the region came back `ok` (none should).
fn global_table(config: &Config, by_method: &BTreeMap<Method, Vec<&RunRecord>>) -> String {
    if config.global.is_none() {
        return String::new();
    }
    let mut t = format!(
        "\nGlobal search (success = final mTRE < {} mm over the truths in the region; roll bins \
         of 45 degrees from -180; time per registration):\n\n| method | in region | success | \
         head-first | feet-first | per roll bin | median s | p95 s | median DRRs | outside: \
         returned ok |\n| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |\n",
        config.success_mm
    );
    for (m, runs) in by_method {
        let inside: Vec<&&RunRecord> = runs
            .iter()
            .filter(|r| r.truth_in_region != Some(false))
            .collect();
        let ok = |r: &&&RunRecord| r.final_tre_mm < config.success_mm;
        let angles = |r: &RunRecord| {
            let p = r.offset;
            fluoreg::region_angles(&fluoreg::rotation_from_angles_deg([p[3], p[4], p[5]]))
        };
        let rate = |sel: &dyn Fn(&RunRecord) -> bool| {
            let n = inside.iter().filter(|r| sel(r)).count();
            let s = inside.iter().filter(|r| sel(r) && ok(r)).count();
            format!("{s}/{n}")
        };
        let bins: Vec<String> = (0..8)
            .map(|b| {
                rate(&|r: &RunRecord| {
                    let roll = angles(r).roll_deg;
                    (((roll + 180.0) / 45.0).floor() as usize).min(7) == b
                })
            })
            .collect();
        let mut times: Vec<f64> = runs.iter().map(|r| r.wall_s).collect();
        times.sort_by(f64::total_cmp);
        let p95 = times
            .get(((0.95 * times.len() as f64).ceil() as usize).saturating_sub(1))
            .copied()
            .unwrap_or(f64::NAN);
        let drrs: Vec<f64> = runs.iter().map(|r| r.drr_count as f64).collect();
        let outside: Vec<&&RunRecord> = runs
            .iter()
            .filter(|r| r.truth_in_region == Some(false))
            .collect();
        let outside_ok = outside
            .iter()
            .filter(|r| {
                r.confidence
                    .as_ref()
                    .is_some_and(|c| c.verdict == fluoreg::Verdict::Ok)
            })
            .count();
        t.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {:.1} | {:.1} | {:.0} | {} of {} |\n",
            m.name(),
            inside.len(),
            rate(&|_| true),
            rate(&|r| !angles(r).feet_first),
            rate(&|r| angles(r).feet_first),
            bins.join(" "),
            fluoreg::eval::experiment::median(&times),
            p95,
            fluoreg::eval::experiment::median(&drrs),
            outside_ok,
            outside.len()
        ));
    }
    t
}

/// The error of parameter `i` of a run (found minus true; rotations as the calibration
/// table's documentation says).
fn parameter_error(r: &RunRecord, i: usize) -> f64 {
    if i < 3 {
        return r.found[i] - r.offset[i];
    }
    let canonical = |p: &[f64; 6]| {
        fluoreg::angles_deg_from_rotation(&fluoreg::rotation_from_angles_deg([p[3], p[4], p[5]]))
    };
    let d = canonical(&r.found)[i - 3] - canonical(&r.offset)[i - 3];
    let w = d.rem_euclid(360.0);
    if w > 180.0 {
        w - 360.0
    } else {
        w
    }
}
