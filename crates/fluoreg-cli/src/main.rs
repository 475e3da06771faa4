//! `fluoreg`: intensity-based 2D/3D registration from the command line.
//!
//! A thin layer over the `fluoreg` library: arguments become validated option structs,
//! errors become messages and exit codes (0 success, 1 failure, 2 bad usage, 130 and 143 when
//! SIGINT or SIGTERM stopped it: `signals`).

/// `println!` that never panics: a closed stdout (`fluoreg info F | head -1`) silences the
/// report and the work goes on (the results are the files, the report is a courtesy).
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// `print!` without the newline, on the same terms as [`say!`].
macro_rules! say_raw {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout().lock(), $($arg)*);
    }};
}

/// `eprintln!` that never panics on a closed stderr.
macro_rules! tell {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr().lock(), $($arg)*);
    }};
}

mod bench;
mod case_cmd;
mod demo;
mod drr;
mod experiment;
mod info;
mod method;
mod outputs;
mod plot;
mod register_cmd;
mod report;
mod reporter;
mod signals;
mod simulate;
mod simulate_sequence;
mod track;

use std::process::ExitCode;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

/// Intensity-based 2D/3D registration of CT volumes to X-ray images.
#[derive(Parser, Debug)]
#[command(name = "fluoreg", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
    /// Change a size limit for big data (repeatable): voxels (default 2^30), pixels (2^28,
    /// per image or detector), bytes (8 GiB of stored or decompressed data), labels (31 MRF
    /// labels per parameter) or runs (10^6 registrations of one experiment); e.g. `--limit
    /// voxels=4e9`
    #[arg(long = "limit", global = true, value_name = "NAME=VALUE")]
    limits: Vec<String>,
}

/// The limits in force after `--limit NAME=VALUE` options, or a usage error.
fn limits_from(options: &[String]) -> anyhow::Result<fluoreg::Limits> {
    let mut limits = fluoreg::Limits::current();
    for option in options {
        let bad = || {
            method::usage(format!(
                "--limit: expected NAME=VALUE with a count >= 1 (voxels, pixels, bytes or \
                 labels), got {option:?}"
            ))
        };
        let (name, value) = option.split_once('=').ok_or_else(bad)?;
        let value: f64 = value.trim().parse().map_err(|_| bad())?;
        if !(value.is_finite() && value >= 1.0 && value <= u64::MAX as f64 && value.fract() == 0.0)
        {
            return Err(bad());
        }
        limits = limits
            .set(name.trim(), value as u64)
            .map_err(|e| method::usage(format!("--limit: {e}")))?;
    }
    Ok(limits)
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Register a built-in phantom to simulated X-rays with the MRF method and the simplex,
    /// and report how well each did (no input files needed; a few seconds on 2 cores).
    Demo(demo::DemoArgs),
    /// Register a CT to X-ray images as a case file (TOML) describes them.
    Register(register_cmd::RegisterArgs),
    /// Render one DRR of a volume at a pose (float TIFF, MHA, 16-bit PNG or a DICOM X-ray).
    Drr(drr::DrrArgs),
    /// Simulate realistic radiographs of a CT (polychromatic beam, scatter, quantum noise,
    /// blur, the vendor's processing, collimation, a marker) and a case file with the truth.
    Simulate(Box<simulate::SimulateArgs>),
    /// Follow a fluoroscopy sequence: the first frame registered, every later one tracked
    /// from the one before (a line per frame in track.jsonl, with its verdict and latency).
    Track(track::TrackArgs),
    /// Show what a volume, image, DICOM folder or case file holds (a case file: check it all;
    /// a DICOM X-ray: its geometry tags, found and missing, and its mask).
    Info(info::InfoArgs),
    /// Case files: `fluoreg case new` writes one from a CT and DICOM X-rays.
    #[command(subcommand)]
    Case(case_cmd::CaseCommand),
    /// The paper's evaluation: many seeded random starts, every chosen optimiser on the same
    /// cases, one JSON line per run (resumable, shardable), a summary table and plots.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Benchmarks on real data (FLUOREG_DATA or a given file).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

/// `command` and every subcommand under it reading a value that starts with `-` and a digit
/// as a number (`--kvp -80` is a value the range check then refuses, not an unknown flag
/// `-8`).
fn with_negative_numbers(command: clap::Command) -> clap::Command {
    let names: Vec<String> = command
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .collect();
    names
        .iter()
        .fold(command.allow_negative_numbers(true), |c, name| {
            c.mut_subcommand(name, with_negative_numbers)
        })
}

fn main() -> ExitCode {
    let matches = with_negative_numbers(Cli::command()).get_matches();
    let cli = Cli::from_arg_matches(&matches).unwrap_or_else(|e| e.exit());
    let token = signals::install();
    let result = limits_from(&cli.limits).and_then(|limits| {
        fluoreg::Limits::set_current(limits);
        token.run(|| run(cli.command))
    });
    if let Some((signal, code)) = signals::received() {
        tell!("stopped by {signal}: {}", signals::kept());
        return ExitCode::from(code);
    }
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            tell!("error: {e:#}");
            if e.downcast_ref::<method::UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}

fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Demo(args) => demo::run(&args),
        Command::Register(args) => register_cmd::run(&args),
        Command::Drr(args) => drr::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Track(args) => track::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Case(command) => case_cmd::run(&command),
        Command::Experiment(command) => experiment::run(&command),
        Command::Bench(command) => bench::run(&command),
    }
}
