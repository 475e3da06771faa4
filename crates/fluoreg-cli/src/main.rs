//! `fluoreg`: intensity-based 2D/3D registration from the command line.
//!
//! A thin layer over the `fluoreg` library: arguments become validated option structs,
//! errors become messages and exit codes (0 success, 1 failure, 2 bad usage).

mod bench;
mod demo;
mod experiment;
mod plot;
mod progress;
mod report;
mod study;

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
    /// The paper's evaluation: many seeded random starts, every chosen optimiser on the same
    /// cases, one JSON line per run (resumable, shardable), a summary table and plots.
    #[command(subcommand)]
    Experiment(experiment::ExperimentCommand),
    /// Benchmarks on real data (FLUOREG_DATA or a given file).
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Studies of the method on the built-in phantom (long: minutes to hours).
    #[command(subcommand)]
    Study(study::StudyCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(args) => demo::run(&args),
        Command::Study(command) => study::run(&command),
        Command::Experiment(command) => experiment::run(&command),
        Command::Bench(command) => bench::run(&command),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
