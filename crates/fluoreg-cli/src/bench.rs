//! `fluoreg bench drr`: DRR rendering speed at the reference geometry of
//! docs/reference-geometry.md, on a CT (`--volume`, else the shared data's chest CT when
//! `FLUOREG_DATA` is set) or on the built-in phantom.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use fluoreg::{
    render, CArm, Camera, DrrValue, HuToMu, Image2, Placement, RayMarcher, Renderer, Siddon, Volume,
};
use nalgebra::Isometry3;

use crate::method::usage;

/// Benchmarks.
#[derive(Subcommand, Debug)]
pub enum BenchCommand {
    /// Time DRRs of a CT at the AP reference geometry of docs/reference-geometry.md (source 850 mm from the
    /// isocentre, detector at 1020 mm, a 384 mm square detector): each renderer and inner
    /// loop at 1 and 2 threads, with the relative RMS difference from plastimatch's exact
    /// DRRs in `$FLUOREG_DATA/reference` where the detector is 256 or 512 px. `--steps` adds
    /// the marcher's accuracy-against-time curve, `--scaling` the growth of the time with the
    /// detector and the volume; `--primary 90` times a lateral view of the same C-arm.
    Drr(DrrBenchArgs),
}

/// Arguments of `fluoreg bench drr`.
#[derive(Args, Debug)]
pub struct DrrBenchArgs {
    /// The CT (any volume format fluoreg reads); default `$FLUOREG_DATA/chest_ct.nii.gz` when
    /// `FLUOREG_DATA` is set, else the built-in phantom (256^3 voxels of 1 mm).
    #[arg(long)]
    pub volume: Option<PathBuf>,
    /// Timed DRRs per setting (after one untimed warm-up); the median is reported.
    #[arg(long, default_value_t = 5)]
    pub repeats: usize,
    /// Detector sizes to time, px a side (the 384 mm detector: 256 px are 1.5 mm pixels).
    #[arg(long, value_delimiter = ',', default_value = "256,512")]
    pub detector: Vec<usize>,
    /// Thread counts to time.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    pub threads: Vec<usize>,
    /// The C-arm's primary angle, degrees: 0 is the AP reference view, 90 a lateral one (the
    /// source at the patient's left). plastimatch's reference DRRs are of the AP view only.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    pub primary: f64,
    /// Time only the renderers whose names (as in the tables) contain this text; the table of
    /// batches and sparse rays (rows `trilinear`, `siddon`) is left out when neither matches.
    #[arg(long)]
    pub only: Option<String>,
    /// Time only each renderer as registration uses it (its fastest inner loop, with
    /// empty-space skipping), in rows named `trilinear` and `siddon`.
    #[arg(long)]
    pub defaults: bool,
    /// The marcher's step study instead: these slab thicknesses, in voxels, each timed
    /// (fastest inner loop, with skipping) and compared with plastimatch.
    #[arg(long, value_delimiter = ',')]
    pub steps: Option<Vec<f64>>,
    /// The scaling table instead: detectors of 64 to 1024 px a side and the CT at full, 1/2
    /// and 1/4 resolution, each renderer at each thread count, with fitted exponents.
    #[arg(long)]
    pub scaling: bool,
}

/// The median wall time of one DRR, ms, over `repeats` after one warm-up, on `threads`.
fn median_ms(
    renderer: &dyn Renderer,
    camera: &Camera,
    world_from_ct: &Isometry3<f64>,
    threads: usize,
    repeats: usize,
) -> Result<f64> {
    median_ms_of(threads, repeats, || {
        std::hint::black_box(render(
            renderer,
            camera,
            world_from_ct,
            DrrValue::LineIntegral,
        ));
    })
}

/// The volume to time: `--volume`, else the shared data's chest CT when `FLUOREG_DATA` is
/// set, else `None` (the built-in phantom).
fn volume_path(args: &DrrBenchArgs) -> Option<PathBuf> {
    match &args.volume {
        Some(p) => Some(p.clone()),
        None => data_dir().ok().map(|d| d.join("chest_ct.nii.gz")),
    }
}

/// The built-in phantom timed when no CT is at hand: 256^3 voxels of 1 mm (a 256 mm cube,
/// the size class of a CT), centred on the isocentre.
fn phantom() -> Result<(Volume<f32>, Isometry3<f64>)> {
    let mu = fluoreg::head_phantom(&fluoreg::PhantomOptions {
        seed: 0,
        dims: [256; 3],
        voxel_mm: 1.0,
    })?;
    let placement = isocentre_placement(&mu);
    Ok((mu, placement))
}

/// `mu` placed with its grid centre on the isocentre (the reference geometry).
fn isocentre_placement(mu: &Volume<f32>) -> Isometry3<f64> {
    Placement::isocentre(&mu.grid)
        .pose([0.0; 6])
        .world_from_ct()
}

fn data_dir() -> Result<PathBuf> {
    Ok(PathBuf::from(std::env::var_os("FLUOREG_DATA").context(
        "no --volume given and FLUOREG_DATA is not set",
    )?))
}

/// The reference C-arm with a `size` px square detector of 384 mm, at `--primary` (0: the
/// AP reference camera).
fn camera(args: &DrrBenchArgs, size: usize) -> Result<Camera> {
    Ok(CArm::reference(size, size, 384.0 / size as f64)
        .with_angles(args.primary, 0.0)
        .camera()?)
}

/// plastimatch's exact DRR of the chest CT for a `size` detector, when the shared data has
/// it and the CT timed is the shared chest CT.
fn reference(args: &DrrBenchArgs, size: usize) -> Option<Image2<f32>> {
    if args.volume.is_some() || args.primary != 0.0 || volume_path(args).is_none() {
        return None;
    }
    let dir = data_dir().ok()?;
    let path = dir.join(format!("reference/chest_ap_{size}_plastimatch_exact.mha"));
    fluoreg_io::read_mha_image(&path).ok()
}

/// Relative RMS difference `sqrt(sum (a - r)^2 / sum r^2)` over the pixels where the
/// reference is above 1e-3 (the pixels the volume covers), as `bench/peers/compare_drr.py`.
fn relative_rms(a: &Image2<f32>, reference: &Image2<f32>) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (&x, &r) in a.data.iter().zip(&reference.data) {
        if r > 1e-3 {
            num += ((x - r) as f64).powi(2);
            den += (r as f64).powi(2);
        }
    }
    (num / den).sqrt()
}

/// The CT as mu by plastimatch's HU rule, so that the numbers compare with
/// `bench/peers/plastimatch.sh`, and its placement on the isocentre.
fn load(path: &Path) -> Result<(Volume<f32>, Isometry3<f64>)> {
    let hu = fluoreg_io::read_volume(path, None)?;
    let mu = HuToMu::plastimatch().apply(&hu);
    let placement = isocentre_placement(&mu);
    Ok((mu, placement))
}

/// Run a benchmark.
pub fn run(command: &BenchCommand) -> Result<()> {
    let BenchCommand::Drr(args) = command;
    if args.repeats == 0 || args.threads.contains(&0) || args.detector.contains(&0) {
        return Err(usage(
            "--repeats, --threads and --detector: expected counts >= 1",
        ));
    }
    if let Some(d) = args.detector.iter().find(|d| **d > 4096) {
        return Err(usage(format!(
            "--detector: expected at most 4096 px a side, got {d}"
        )));
    }
    if let Some(s) = args
        .steps
        .iter()
        .flatten()
        .find(|s| !(s.is_finite() && **s > 0.0))
    {
        return Err(usage(format!("--steps: expected fractions > 0, got {s}")));
    }
    if !args.primary.is_finite() {
        return Err(usage(format!(
            "--primary: expected an angle in degrees, got {}",
            args.primary
        )));
    }
    let path = volume_path(args);
    let (mu, placement) = match &path {
        Some(path) => load(path)?,
        None => phantom()?,
    };
    let name = path.map_or_else(
        || "the built-in phantom".to_string(),
        |p| p.display().to_string(),
    );
    say!(
        "volume {name} ({} x {} x {}, {:.1} MB as f32), {} repeats, median ms per DRR (volume \
         loading not timed)",
        mu.grid.dims[0],
        mu.grid.dims[1],
        mu.grid.dims[2],
        mu.data.len() as f64 * 4.0 / 1e6,
        args.repeats
    );
    if let Some(steps) = &args.steps {
        return step_study(args, &mu, &placement, steps);
    }
    if args.scaling {
        return scaling(args, mu, &placement);
    }
    renderers_table(args, &mu, &placement)
}

/// The renderers `renderers_table` times, by name: each inner loop of each renderer (and the
/// marcher without skipping), or with `--defaults` each renderer as registration uses it;
/// only those `--only` names.
fn renderers_to_time(
    args: &DrrBenchArgs,
    marcher: &RayMarcher,
    siddon: &Siddon,
) -> Vec<(String, Box<dyn Renderer>)> {
    let mut renderers: Vec<(String, Box<dyn Renderer>)> = Vec::new();
    if args.defaults {
        renderers.push(("trilinear".into(), Box::new(marcher.clone())));
        renderers.push(("siddon".into(), Box::new(siddon.clone())));
    } else {
        for inner in marcher.inner_loops() {
            let m = marcher
                .clone()
                .with_inner_loop(inner)
                .expect("an inner loop this CPU runs");
            renderers.push((format!("trilinear {inner}"), Box::new(m.clone())));
            renderers.push((
                format!("trilinear {inner}, no skipping"),
                Box::new(m.without_empty_space_skipping()),
            ));
        }
        for inner in siddon.inner_loops() {
            let s = siddon
                .clone()
                .with_inner_loop(inner)
                .expect("an inner loop this CPU runs");
            renderers.push((format!("siddon {inner}"), Box::new(s)));
        }
    }
    if let Some(only) = &args.only {
        renderers.retain(|(name, _)| name.contains(only.as_str()));
    }
    renderers
}

/// Each renderer and inner loop at each detector size and thread count.
fn renderers_table(
    args: &DrrBenchArgs,
    mu: &Volume<f32>,
    placement: &Isometry3<f64>,
) -> Result<()> {
    let marcher = RayMarcher::new(mu, None)?;
    let siddon = Siddon::new(mu)?;
    let voxels = mu.data.len() as f64;
    say!(
        "held: trilinear {:.1} MB ({:.2} bytes per voxel: 16-bit padded volume + distance map, \
         {:.0} % of 8^3 blocks empty; a lateral view adds a copy of the padded volume, 2 bytes \
         per voxel), siddon {:.1} MB ({:.2} bytes per voxel)",
        marcher.bytes_held() as f64 / 1e6,
        marcher.bytes_held() as f64 / voxels,
        100.0 * marcher.empty_fraction(),
        siddon.bytes_held() as f64 / 1e6,
        siddon.bytes_held() as f64 / voxels,
    );
    let renderers = renderers_to_time(args, &marcher, &siddon);
    say!(
        "| detector | renderer | threads | ms per DRR | Mrays/s | M samples or visits /s per core | rel. RMS to plastimatch |"
    );
    say!("| --- | --- | --- | --- | --- | --- | --- |");
    for &size in &args.detector {
        let camera = camera(args, size)?;
        // The marcher's samples: along the clipped rays (the nominal work of one DRR) and
        // those it visits.
        let (samples, visited) = marcher.sample_counts(&camera, placement);
        let visits = siddon.visit_count(&camera, placement);
        say!(
            "| {size}^2: {samples} trilinear samples along the clipped rays, {visited} visited; {visits} Siddon voxel visits | | | | | | |"
        );
        let reference = reference(args, size);
        for (name, renderer) in &renderers {
            let rms = match &reference {
                Some(r) => {
                    let drr = render(
                        renderer.as_ref(),
                        &camera,
                        placement,
                        DrrValue::LineIntegral,
                    );
                    format!("{:.2e}", relative_rms(&drr, r))
                }
                None => "-".into(),
            };
            for &threads in &args.threads {
                let ms = median_ms(renderer.as_ref(), &camera, placement, threads, args.repeats)?;
                // Samples (trilinear) or voxel visits (Siddon) per second per core.
                let work = if name.starts_with("trilinear") {
                    visited
                } else {
                    visits
                };
                let msamples = format!("{:.0}", work as f64 / (ms * 1e3) / threads as f64);
                say!(
                    "| {size}^2 @ {:.3} mm | {name} | {threads} | {ms:.1} | {:.2} | {msamples} | {rms} |",
                    384.0 / size as f64,
                    (size * size) as f64 / (ms * 1e3)
                );
            }
        }
    }
    batches_and_sparse_rays(args, mu, placement, &marcher, &siddon)
}

/// The wall time of `work` on `threads`, ms: the median of `repeats` after a warm-up.
fn median_ms_of(threads: usize, repeats: usize, mut work: impl FnMut() + Send) -> Result<f64> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()?;
    let mut times: Vec<f64> = pool.install(|| {
        work();
        (0..repeats)
            .map(|_| {
                let t = Instant::now();
                work();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect()
    });
    times.sort_by(f64::total_cmp);
    Ok(times[times.len() / 2])
}

/// Per ray: a batch of 32 nearby poses (the spread of an MRF iteration's labels, up to 2
/// mm and 2 degrees), and sparse rays (a stratified
/// sample of 1/16 of the pixels) against the full image, at the largest thread count.
fn batches_and_sparse_rays(
    args: &DrrBenchArgs,
    mu: &Volume<f32>,
    placement: &Isometry3<f64>,
    marcher: &RayMarcher,
    siddon: &Siddon,
) -> Result<()> {
    // `--only` picks these rows too (`trilinear`, `siddon`); a name matching neither (an
    // inner loop's) leaves the table out.
    let chosen = |name: &str| args.only.as_deref().is_none_or(|only| name.contains(only));
    if !["trilinear", "siddon"].into_iter().any(chosen) {
        return Ok(());
    }
    let threads = *args.threads.iter().max().expect("a thread count");
    let centre = mu.grid.centre_in_ct();
    let poses: Vec<Isometry3<f64>> = (0..32)
        .map(|k| {
            let f = k as f64 / 31.0 - 0.5;
            let offset = fluoreg::Pose::new(
                [4.0 * f, -2.0 * f, 3.0 * f, 4.0 * f, 2.0 * f, -3.0 * f],
                centre,
            );
            placement * offset.world_from_ct()
        })
        .collect();
    say!();
    say!("| detector | renderer | threads | full image (us per ray) | batch of 32 (us per ray) | 1/16 sample (us per ray) | sample / full |");
    say!("| --- | --- | --- | --- | --- | --- | --- |");
    for &size in &args.detector {
        let camera = camera(args, size)?;
        let rays = (size * size) as f64;
        let sample = fluoreg::PixelSample::stratified(size, size, size * size / 16, 0, None);
        let renderers: [(&str, &dyn Renderer); 2] = [("trilinear", marcher), ("siddon", siddon)];
        for (name, renderer) in renderers.into_iter().filter(|(name, _)| chosen(name)) {
            let per_ray = |ms: f64, n: f64| ms * 1e3 / n;
            let full = median_ms(renderer, &camera, placement, threads, args.repeats)?;
            let mut out = vec![0.0f32; poses.len() * size * size];
            let batch = median_ms_of(threads, args.repeats, || {
                fluoreg::render_batch_into(
                    renderer,
                    &camera,
                    &poses,
                    DrrValue::LineIntegral,
                    &mut out,
                );
            })?;
            let mut image = vec![0.0f32; size * size];
            let sparse = median_ms_of(threads, args.repeats, || {
                fluoreg::render_spans_into(
                    renderer,
                    &camera,
                    std::slice::from_ref(placement),
                    DrrValue::LineIntegral,
                    &sample.spans,
                    &mut image,
                );
            })?;
            let n_batch = rays * poses.len() as f64;
            let sparse_per_ray = per_ray(sparse, sample.rendered() as f64);
            say!(
                "| {size}^2 | {name} | {threads} | {:.3} | {:.3} | {sparse_per_ray:.3} | {:.2} |",
                per_ray(full, rays),
                per_ray(batch, n_batch),
                sparse_per_ray / per_ray(full, rays),
            );
        }
    }
    Ok(())
}

/// The marcher at each step: samples, time and accuracy against plastimatch's exact DRR.
fn step_study(
    args: &DrrBenchArgs,
    mu: &Volume<f32>,
    placement: &Isometry3<f64>,
    steps: &[f64],
) -> Result<()> {
    let voxel = mu.grid.min_spacing_mm();
    say!("| detector | slab (voxels) | slab (mm, smallest voxel) | samples visited | threads | ms per DRR | rel. RMS to plastimatch |");
    say!("| --- | --- | --- | --- | --- | --- | --- |");
    for &size in &args.detector {
        let camera = camera(args, size)?;
        let reference = reference(args, size);
        for &fraction in steps {
            let marcher = RayMarcher::new(mu, Some(fraction))?;
            let (_, visited) = marcher.sample_counts(&camera, placement);
            let rms = match &reference {
                Some(r) => format!(
                    "{:.2e}",
                    relative_rms(
                        &render(&marcher, &camera, placement, DrrValue::LineIntegral),
                        r
                    )
                ),
                None => "-".into(),
            };
            for &threads in &args.threads {
                let ms = median_ms(&marcher, &camera, placement, threads, args.repeats)?;
                say!(
                    "| {size}^2 | {fraction} | {:.3} | {visited} | {threads} | {ms:.1} | {rms} |",
                    fraction * voxel
                );
            }
        }
    }
    Ok(())
}

/// DRR time against detector size and volume size, each renderer, each thread count, with
/// the exponents of least-squares power laws `time ~ pixels^a` (per volume) and `time ~
/// voxels^b` (per detector), at the largest thread count.
fn scaling(args: &DrrBenchArgs, full: Volume<f32>, placement: &Isometry3<f64>) -> Result<()> {
    let sizes = [64usize, 128, 256, 512, 1024];
    let half = fluoreg::downsample_volume(&full)?;
    let quarter = fluoreg::downsample_volume(&half)?;
    let volumes = [("full", full), ("1/2", half), ("1/4", quarter)];
    let threads = *args.threads.iter().max().expect("a thread count");
    say!("| volume | voxels | detector | renderer | threads | ms per DRR |");
    say!("| --- | --- | --- | --- | --- | --- |");
    // (renderer, volume index, size index) -> ms at the largest thread count.
    let mut at_most = std::collections::BTreeMap::new();
    for (v, (label, volume)) in volumes.iter().enumerate() {
        // Each level is placed like the full CT: its grid has the same centre.
        let renderers: [(&str, Box<dyn Renderer>); 2] = [
            ("trilinear", Box::new(RayMarcher::new(volume, None)?)),
            ("siddon", Box::new(Siddon::new(volume)?)),
        ];
        let [nx, ny, nz] = volume.grid.dims;
        for (s, &size) in sizes.iter().enumerate() {
            let camera = camera(args, size)?;
            for (name, renderer) in &renderers {
                for &t in &args.threads {
                    let ms = median_ms(renderer.as_ref(), &camera, placement, t, args.repeats)?;
                    say!("| {label} | {nx} x {ny} x {nz} | {size}^2 | {name} | {t} | {ms:.2} |");
                    if t == threads {
                        at_most.insert((*name, v, s), ms);
                    }
                }
            }
        }
    }
    let fit = |points: &[(f64, f64)]| {
        // Least squares slope of ln(time) on ln(size).
        let n = points.len() as f64;
        let (sx, sy) = points
            .iter()
            .fold((0.0, 0.0), |(a, b), (x, y)| (a + x.ln(), b + y.ln()));
        let (mx, my) = (sx / n, sy / n);
        let (num, den) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
            (a + (x.ln() - mx) * (y.ln() - my), b + (x.ln() - mx).powi(2))
        });
        num / den
    };
    say!();
    say!("fitted exponents at {threads} threads (time ~ size^a):");
    for name in ["trilinear", "siddon"] {
        for (v, (label, _)) in volumes.iter().enumerate() {
            let points: Vec<(f64, f64)> = sizes
                .iter()
                .enumerate()
                .map(|(s, &size)| ((size * size) as f64, at_most[&(name, v, s)]))
                .collect();
            say!(
                "- {name}, {label} volume: time ~ detector pixels^{:.2}",
                fit(&points)
            );
        }
        for (s, &size) in sizes.iter().enumerate() {
            let points: Vec<(f64, f64)> = volumes
                .iter()
                .enumerate()
                .map(|(v, (_, vol))| (vol.data.len() as f64, at_most[&(name, v, s)]))
                .collect();
            say!(
                "- {name}, {size}^2 detector: time ~ voxels^{:.2}",
                fit(&points)
            );
        }
    }
    Ok(())
}
