//! `fluoreg`: intensity-based 2D/3D registration from the command line.
//!
//! A thin layer over the `fluoreg` library: arguments become validated option structs,
//! errors become messages and exit codes (0 success, 1 failure, 2 bad usage).

mod bench;
mod demo;
mod drr;
mod experiment;
mod info;
mod method;
mod plot;
mod progress;
mod register_cmd;
mod report;

use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// Intensity-based 2D/3D registration of CT volumes to X-ray images.
#[derive(Parser, Debug)]
#[command(name = "fluoreg", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Register a built-in phantom to simulated X-rays with the MRF method and the simplex,
    /// and report how well each did (no input files needed; about 40 s on 2 cores).
    Demo(demo::DemoArgs),
    /// Register a CT to X-ray images as a case file (TOML) describes them.
    Register(register_cmd::RegisterArgs),
    /// Render one DRR of a volume at a pose (float TIFF, MHA or 16-bit PNG).
    Drr(drr::DrrArgs),
    /// Show what a volume, image, DICOM folder or case file holds (a case file: check it all).
    Info(info::InfoArgs),
    /// The paper's evaluation: many seeded random starts, every chosen optimiser on the same
    /// cases, one JSON line per run (resumable, shardable), a summary table and plots.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Benchmarks on real data (FLUOREG_DATA or a given file).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Register(args) => register_cmd::run(&args),
        Command::Drr(args) => drr::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Experiment(command) => experiment::run(&command),
        Command::Bench(command) => bench::run(&command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            if e.downcast_ref::<method::UsageError>().is_some() {
                ExitCode::from(2)
            } else {
                ExitCode::FAILURE
            }
        }
    }
}
