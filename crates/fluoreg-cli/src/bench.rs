//! `fluoreg bench drr`: DRR rendering speed on a real CT at the reference geometry of PEERS.md.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use fluoreg::{render, CArm, Camera, DrrValue, HuToMu, Placement, RayMarcher, Renderer, Siddon};

use crate::method::usage;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Time DRRs of a CT: AP view, source 850 mm from the isocentre, detector at 1020 mm,
    /// 256 x 256 px of 1.5 mm and 512 x 512 of 0.75 mm, each renderer, 1 and 2 threads.
    Drr(DrrBenchArgs),
}

/// Arguments of `fluoreg bench drr`.
#[derive(Args, Debug)]
pub struct DrrBenchArgs {
    /// The CT (NIfTI-1); default `$FLUOREG_DATA/chest_ct.nii.gz`.
    #[arg(long)]
    pub volume: Option<PathBuf>,
    /// Timed DRRs per setting (after one untimed warm-up); the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Detector sizes to time: 256 (1.5 mm pixels) and/or 512 (0.75 mm).
    #[arg(long, value_delimiter = ',', default_value = "256,512")]
    pub detector: Vec<usize>,
    /// Thread counts to time.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
}

/// The median wall time of one DRR, ms, over `repeats` after one warm-up, on `threads`.
fn median_ms(
    renderer: &dyn Renderer,
    camera: &Camera,
    world_from_ct: &nalgebra::Isometry3<f64>,
    threads: usize,
    repeats: usize,
) -> Result<f64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let mut times: Vec<f64> = pool.install(|| {
        render(renderer, camera, world_from_ct, DrrValue::LineIntegral);
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                let drr = render(renderer, camera, world_from_ct, DrrValue::LineIntegral);
                std::hint::black_box(drr);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect()
    });
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// The CT to time: `--volume`, else the shared data's chest CT.
fn volume_path(args: &DrrBenchArgs) -> Result<PathBuf> {
    Ok(match &args.volume {
        Some(p) => p.clone(),
        None => PathBuf::from(
            std::env::var_os("FLUOREG_DATA")
                .context("no --volume given and FLUOREG_DATA is not set")?,
        )
        .join("chest_ct.nii.gz"),
    })
}

/// Run a benchmark.
pub fn run(command: &BenchCommand) -> Result<()> {
    let BenchCommand::Drr(args) = command;
    if args.repeats == 0 || args.threads.contains(&0) {
        return Err(usage("--repeats and --threads: expected counts >= 1"));
    }
    if let Some(d) = args.detector.iter().find(|d| **d != 256 && **d != 512) {
        return Err(usage(format!(
            "--detector: expected 256 or 512 (the reference geometries), got {d}"
        )));
    }
    let path = volume_path(args)?;
    let hu = fluoreg_io::read_volume(&path, None)?;
    // plastimatch's HU rule, so that the numbers compare with `bench/peers/plastimatch.sh`.
    let mu = HuToMu::plastimatch().apply(&hu);
    drop(hu);
    let placement = Placement::isocentre(&mu.grid)
        .pose([0.0; 6])
        .world_from_ct();
    let marcher = RayMarcher::new(&mu, None)?;
    let siddon = Siddon::new(&mu)?;
    println!(
        "volume {} ({} x {} x {}, {:.1} MB as f32), {} repeats, median ms per DRR (volume \
         loading not timed)",
        path.display(),
        mu.grid.dims[0],
        mu.grid.dims[1],
        mu.grid.dims[2],
        mu.data.len() as f64 * 4.0 / 1e6,
        args.repeats
    );
    println!(
        "held: trilinear {:.1} MB (padded volume + empty-space map, {:.0} % of 8^3 blocks \
         empty), siddon {:.1} MB",
        marcher.bytes_held() as f64 / 1e6,
        100.0 * marcher.empty_fraction(),
        siddon.bytes_held() as f64 / 1e6
    );
    drop(mu);
    let renderers: [(&str, Box<dyn Renderer>); 3] = [
        ("trilinear", Box::new(marcher.clone())),
        (
            "trilinear, no skipping",
            Box::new(marcher.clone().without_empty_space_skipping()),
        ),
        ("siddon", Box::new(siddon)),
    ];
    println!("| detector | renderer | threads | ms per DRR | Mrays/s | Msamples/s |");
    println!("| --- | --- | --- | --- | --- | --- |");
    let sizes = [(256usize, 1.5), (512, 0.75)];
    for (size, pixel_mm) in sizes.into_iter().filter(|(s, _)| args.detector.contains(s)) {
        let camera = CArm::new(850.0, 1020.0, size, size, pixel_mm).camera()?;
        // The marcher's samples along the clipped rays: the nominal work of one DRR.
        let (samples, _) = marcher.sample_counts(&camera, &placement);
        for (name, renderer) in &renderers {
            for &threads in &args.threads {
                let ms = median_ms(
                    renderer.as_ref(),
                    &camera,
                    &placement,
                    threads,
                    args.repeats,
                )?;
                let msamples = if name.starts_with("trilinear") {
                    format!("{:.0}", samples as f64 / (ms * 1e3))
                } else {
                    "-".into()
                };
                println!(
                    "| {size}^2 @ {pixel_mm} mm | {name} | {threads} | {ms:.1} | {:.1} | {msamples} |",
                    (size * size) as f64 / (ms * 1e3)
                );
            }
        }
    }
    Ok(())
}
