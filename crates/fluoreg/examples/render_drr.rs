//! Render DRRs of a uniform water cube with both renderers and check them against the
//! analytic answer: a ray that crosses the cube from its front face to its back face has a
//! line integral of mu times the cube's side times `|d| / |d_y|` (its obliquity).
//!
//! Run with `cargo run --release -p fluoreg --example render_drr`.

use fluoreg::{render, CArm, DrrValue, Grid3, Pose, RendererChoice, Volume};
use nalgebra::Vector3;

/// The cube: 100 mm a side (50 voxels of 2 mm), centred on the isocentre, mu 0.02 / mm.
const SIDE_MM: f64 = 100.0;
const MU: f64 = 0.02;
/// The reference C-arm's AP view, 65 x 65 pixels of 2 mm.
const PIXELS: usize = 65;
const PIXEL_MM: f64 = 2.0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let grid = Grid3::centred([50, 50, 50], Vector3::repeat(SIDE_MM / 50.0))?;
    let water = Volume::new(grid, vec![MU as f32; 50 * 50 * 50])?;
    let camera = CArm::reference(PIXELS, PIXELS, PIXEL_MM).camera()?;
    let pose = Pose::new([0.0; 6], water.grid.centre_in_ct()).world_from_ct();
    let centre = (PIXELS - 1) / 2;
    for choice in [RendererChoice::Siddon, RendererChoice::Trilinear] {
        let renderer = choice.build(&water, None)?;
        let drr = render(renderer.as_ref(), &camera, &pose, DrrValue::LineIntegral);
        let mut worst = 0.0f64;
        // Pixels within 10 of the centre: their rays enter through the front face (y = -50 mm)
        // and leave through the back face (y = +50 mm), 1020 mm from source to detector.
        for v in centre - 10..=centre + 10 {
            for u in centre - 10..=centre + 10 {
                let x = (u as f64 - centre as f64) * PIXEL_MM;
                let z = (v as f64 - centre as f64) * PIXEL_MM;
                let sdd = fluoreg::REFERENCE_SDD_MM;
                let expected = MU * SIDE_MM * (x * x + sdd * sdd + z * z).sqrt() / sdd;
                let got = f64::from(drr.get(u, v));
                worst = worst.max((got - expected).abs() / expected);
            }
        }
        println!(
            "{choice}: central ray {:.4} (expected {:.4}), worst relative error over the central \
             21 x 21 pixels {worst:.1e}",
            drr.get(centre, centre),
            MU * SIDE_MM
        );
        assert!(worst < 1e-4, "{choice}: {worst}");
    }
    Ok(())
}
