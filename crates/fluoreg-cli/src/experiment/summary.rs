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
    say_raw!("{heading}{table}");
    fluoreg_io::atomic_write(&out.join("summary.md"), |w| {
        w.write_all(heading.as_bytes())?;
        w.write_all(table.as_bytes())
    })?;
    let json = summary_json(config, records.len(), &summaries, &by_method);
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
    write_rate_plot(out, config, by_method, &title)
}

/// The volume's file name, for plot titles.
fn volume_name(config: &Config) -> String {
    Path::new(&config.volume).file_name().map_or_else(
        || config.volume.clone(),
        |n| n.to_string_lossy().into_owned(),
    )
}
