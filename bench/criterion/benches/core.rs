//! Criterion benchmarks: one DRR of the phantom, every similarity measure, one MRF iteration.
//!
//! Run with `cargo bench --manifest-path bench/criterion/Cargo.toml` (its own workspace); results are in `BENCHMARKS.md`.

#![allow(
    missing_docs,
    reason = "criterion_group! generates an undocumented function"
)]

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use fluoreg::mrf::{mrf_step, ExactSolver};
use fluoreg::MetricChoice;
use fluoreg::{
    head_phantom, render, render_batch, CArm, DrrValue, PhantomOptions, Pose, RayMarcher,
    RegistrationObjective, View,
};
use nalgebra::Isometry3;

fn phantom_drr(c: &mut Criterion) {
    let volume = head_phantom(&PhantomOptions::default()).expect("phantom");
    let marcher = RayMarcher::new(&volume, None).expect("renderer");
    let camera = CArm::reference(256, 256, 1.0).camera().expect("camera");
    let pose = Pose::new([2.0, -3.0, 1.0, 2.0, 1.0, -3.0], volume.grid.centre_in_ct());
    let iso = pose.world_from_ct();
    let mut group = c.benchmark_group("drr");
    group.sample_size(20);
    group.bench_function("phantom_128^3_256x256_trilinear", |b| {
        b.iter(|| render(&marcher, &camera, &iso, DrrValue::LineIntegral))
    });
    let small = CArm::reference(64, 64, 4.0).camera().expect("camera");
    let poses: Vec<Isometry3<f64>> = (0..64)
        .map(|i| {
            Pose::new(
                [i as f64 * 0.1, 0.0, 0.0, 0.0, 0.0, 0.0],
                volume.grid.centre_in_ct(),
            )
            .world_from_ct()
        })
        .collect();
    group.bench_function("phantom_128^3_64x64_batch_of_64", |b| {
        b.iter(|| render_batch(&marcher, &small, &poses, DrrValue::LineIntegral))
    });
    group.finish();
}

/// Every similarity measure, one cost evaluation on a 256 x 256 DRR pair of the phantom.
fn metrics(c: &mut Criterion) {
    let volume = head_phantom(&PhantomOptions::default()).expect("phantom");
    let marcher = RayMarcher::new(&volume, None).expect("renderer");
    let camera = CArm::reference(256, 256, 1.0).camera().expect("camera");
    let fixed = render(
        &marcher,
        &camera,
        &Isometry3::identity(),
        DrrValue::LineIntegral,
    );
    let moving = render(
        &marcher,
        &camera,
        &Isometry3::translation(1.0, 0.0, 0.0),
        DrrValue::LineIntegral,
    );
    let mut group = c.benchmark_group("metric_256x256");
    group.throughput(Throughput::Elements(256 * 256));
    group.sample_size(20);
    for choice in MetricChoice::all_defaults() {
        let prepared = choice.build().prepare(&fixed, None).expect("prepared");
        group.bench_function(choice.to_string(), |b| {
            b.iter(|| prepared.cost(&moving.data))
        });
    }
    group.finish();
}

fn mrf_iteration(c: &mut Criterion) {
    // The demo's middle pyramid level: a 64^3 volume of 3 mm and 80 x 80 views of 3.2 mm.
    let volume = head_phantom(&PhantomOptions {
        seed: 0,
        dims: [64; 3],
        voxel_mm: 3.0,
    })
    .expect("phantom");
    let marcher = RayMarcher::new(&volume, None).expect("renderer");
    let centre = volume.grid.centre_in_ct();
    let truth = Pose::new([4.0, -3.0, 2.0, 2.0, -1.0, 3.0], centre).world_from_ct();
    let targets: Vec<_> = [0.0, 90.0]
        .iter()
        .map(|&primary| {
            let cam = CArm::reference(80, 80, 3.2)
                .with_angles(primary, 0.0)
                .camera()
                .expect("camera");
            let target = render(&marcher, &cam, &truth, DrrValue::LineIntegral);
            View::new("view", cam, target)
        })
        .collect();
    let objective = RegistrationObjective::new(
        marcher,
        &targets,
        MetricChoice::LocalNcc { patch: 11 }.build().as_ref(),
        centre,
        DrrValue::LineIntegral,
    )
    .expect("objective");
    let mut group = c.benchmark_group("mrf");
    group.sample_size(10);
    group.bench_function("iteration_L7_2views_80x80_64^3", |b| {
        b.iter(|| {
            mrf_step(
                &objective,
                &[0.0; 6],
                &[15.0, 15.0, 15.0, 9.0, 9.0, 9.0],
                7,
                &ExactSolver,
            )
            .expect("valid labels")
        })
    });
    group.finish();
}

/// Every MRF solver on one 6-node, 7-label, fully connected model with random tables.
fn mrf_solvers(c: &mut Criterion) {
    use fluoreg::{mrf::PairwiseMrf, MrfSolverChoice};
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let mut mrf = PairwiseMrf::new(vec![7; 6]).expect("model");
    for a in 0..6 {
        for b in a + 1..6 {
            let table = (0..49).map(|_| rng.gen_range(0.0..1.0)).collect();
            mrf.add_edge(a, b, table).expect("edge");
        }
    }
    let mut group = c.benchmark_group("mrf_solver_6x7");
    for choice in MrfSolverChoice::ALL {
        let solver = choice.build();
        group.bench_function(solver.name(), |b| b.iter(|| solver.solve(&mrf)));
    }
    group.finish();
}

criterion_group!(benches, phantom_drr, metrics, mrf_iteration, mrf_solvers);
criterion_main!(benches);
