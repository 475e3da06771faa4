//! Render a DRR of the built-in phantom with both renderers and check them against each
//! other and against the analytic answer: through the middle of a uniform volume the line
//! integral is mu times the chord length.
//!
//! Run with `cargo run --release -p fluoreg --example render_drr`.

use fluoreg::{
    head_phantom, render, CArm, DrrValue, Grid3, PhantomOptions, Pose, RayMarcher, Siddon, Volume,
};
use nalgebra::Vector3;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // A uniform cube of water (mu = 0.02 / mm), 100 mm a side, centred on the isocentre.
    let grid = Grid3::centred([50, 50, 50], Vector3::repeat(2.0))?;
    let water = Volume::new(grid, vec![0.02f32; 50 * 50 * 50])?;
    let camera = CArm::reference(65, 65, 2.0).camera()?;
    let pose = Pose::new([0.0; 6], water.grid.centre_in_ct()).world_from_ct();
    let drr = render(
        &Siddon::new(&water)?,
        &camera,
        &pose,
        DrrValue::LineIntegral,
    );
    // The central ray runs along the AP axis through 100 mm of water.
    let centre = f64::from(drr.get(32, 32));
    println!("central ray through 100 mm of water: {centre:.4} (expected 2.0)");
    assert!((centre - 2.0).abs() < 1e-3, "{centre}");

    // The head phantom: the trilinear marcher agrees with Siddon's exact path.
    let head = head_phantom(&PhantomOptions::default())?;
    let pose = Pose::new([0.0; 6], head.grid.centre_in_ct()).world_from_ct();
    let camera = CArm::reference(128, 128, 2.0).camera()?;
    let exact = render(&Siddon::new(&head)?, &camera, &pose, DrrValue::LineIntegral);
    let marched = render(
        &RayMarcher::new(&head, None)?,
        &camera,
        &pose,
        DrrValue::LineIntegral,
    );
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (&m, &e) in marched.data.iter().zip(&exact.data) {
        num += f64::from(m - e).powi(2);
        den += f64::from(e).powi(2);
    }
    let relative_rms = (num / den).sqrt();
    println!(
        "head phantom, 128 x 128 AP: trilinear against Siddon {relative_rms:.2e} relative RMS"
    );
    assert!(relative_rms < 1e-2, "{relative_rms}");
    Ok(())
}
