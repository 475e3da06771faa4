//! Register the built-in phantom to an AP and a lateral view rendered at a known pose, from
//! the identity, and check the answer: the mean target registration error (TRE) over a cube
//! of points about the volume must be below 1 mm.
//!
//! Run with `cargo run --release -p fluoreg --example register_two_views`.

use fluoreg::eval::{default_target_points, score};
use fluoreg::{
    head_phantom, register, render, CArm, DrrValue, PhantomOptions, Pose, RayMarcher,
    RegistrationOptions, View,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A 64^3 phantom of 3 mm voxels (attenuation in 1/mm, in its CT frame).
    let volume = head_phantom(&PhantomOptions {
        seed: 0,
        dims: [64; 3],
        voxel_mm: 3.0,
    })?;
    let centre = volume.grid.centre_in_ct();
    // The unknown pose: 8 mm and 4 degrees away from the start (the identity).
    let truth = Pose::new([6.0, -4.0, 5.0, 3.0, -2.0, 4.0], centre);
    let start = Pose::new([0.0; 6], centre);
    // Two views of the reference C-arm (source 850 mm from the isocentre, detector at
    // 1020 mm): AP, and lateral (primary angle 90 degrees), 96 x 96 pixels of 2.5 mm.
    let renderer = RayMarcher::new(&volume, None)?;
    let mut views = Vec::new();
    for (name, primary_deg) in [("ap", 0.0), ("lateral", 90.0)] {
        let camera = CArm::reference(96, 96, 2.5)
            .with_angles(primary_deg, 0.0)
            .camera()?;
        let target = render(
            &renderer,
            &camera,
            &truth.world_from_ct(),
            DrrValue::LineIntegral,
        );
        views.push(View::new(name, camera, target));
    }
    // The default method: the MRF with its staged schedule.
    let options = RegistrationOptions::default().with_levels(2);
    let result = register(&volume, &views, &start, &options, &mut |_| {})?;
    let points = default_target_points(&volume.grid);
    let cameras = views.iter().map(|v| &v.camera);
    let found = score(&truth, &result.pose, cameras, &points);
    println!(
        "found {:?} in {:.1} s ({} DRRs): TRE {:.3} mm, confidence {}",
        result.pose.params,
        result.wall_s,
        result.drr_count,
        found.tre_mm,
        result.confidence.verdict
    );
    assert!(found.tre_mm < 1.0, "TRE {} mm", found.tre_mm);
    Ok(())
}
