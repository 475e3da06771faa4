//! `fluoreg register CASE.toml`: one registration from a case file, with progress, a result
//! file and overlays.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use fluoreg::eval::{mean_projection_error, mean_tre, target_points};
use fluoreg::{register, RayMarcher};
use serde_json::json;

use crate::case::load_case;
use crate::progress::Reporter;
use crate::report::{matrix3x4, matrix4, registration_json, write_view_pictures};

/// Arguments of `fluoreg register`.
#[derive(Args, Debug)]
pub struct RegisterArgs {
    /// The case file (TOML; see examples/case.toml).
    pub case: PathBuf,
    /// Output folder, created if missing [default: ./fluoreg-register].
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// Run `fluoreg register`.
pub fn run(args: &RegisterArgs) -> Result<()> {
    let case = load_case(&args.case)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| PathBuf::from("fluoreg-register"));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("cannot create the output folder {}", out.display()))?;
    let g = &case.volume.grid;
    eprintln!(
        "case {}: volume {} x {} x {} voxels of {:.3} x {:.3} x {:.3} mm, {} view(s), {} with {} levels, {}",
        case.path.display(),
        g.dims[0],
        g.dims[1],
        g.dims[2],
        g.spacing_mm[0],
        g.spacing_mm[1],
        g.spacing_mm[2],
        case.views.len(),
        case.options.optimizer.name(),
        case.options.levels,
        case.options.metric
    );
    let reporter = Reporter::new(case.options.optimizer.name());
    let result = register(
        &case.volume,
        &case.views,
        &case.start,
        &case.options,
        &mut |e| reporter.event(e),
    );
    reporter.finish();
    let result = result?;

    let points = target_points(&case.volume.grid.centre_in_ct(), 200.0, 10.0);
    let found = result.pose.world_from_ct();
    let truth_json = case.truth.map(|truth| {
        let t = truth.world_from_ct();
        let pe: Vec<f64> = case
            .views
            .iter()
            .map(|v| mean_projection_error(&v.camera, &t, &found, &points))
            .collect();
        json!({
            "params": case.user_params(&truth),
            "world_from_ct": matrix4(&truth.world_from_ct_matrix()),
            "initial_tre_mm": mean_tre(&t, &case.start.world_from_ct(), &points),
            "final_tre_mm": mean_tre(&t, &found, &points),
            "final_pe_px_per_view": pe,
        })
    });

    let renderer = RayMarcher::new(&case.volume, None)?;
    let mut views_json = Vec::new();
    for view in &case.views {
        write_view_pictures(
            &out,
            &renderer,
            view,
            &[
                ("initial", case.start, [255, 70, 70]),
                ("found", result.pose, [60, 230, 60]),
            ],
        )?;
        views_json.push(json!({
            "name": view.name,
            "width_px": view.camera.width(),
            "height_px": view.camera.height(),
            "pixel_spacing_mm": view.camera.pixel_spacing_mm(),
            "projection_matrix": matrix3x4(&view.camera.projection_matrix()),
            "weight": view.weight,
        }));
    }
    let mut run = registration_json(&result);
    let o = run.as_object_mut().expect("an object");
    o.insert(
        "found_params_user".into(),
        json!(case.user_params(&result.pose)),
    );
    let report = json!({
        "fluoreg_version": env!("CARGO_PKG_VERSION"),
        "command": "register",
        "case": case.path.display().to_string(),
        "conventions": {
            "world": "imaging system frame, mm; C-arm isocentre at the origin",
            "ct": "the volume file's frame, LPS, mm",
            "params": "[tx, ty, tz] mm, [rx, ry, rz] deg; world_from_ct(x) = R (x - c) + c + t, R = Rx Ry Rz, c = rotation_centre_in_ct_mm",
            "params_user": "the case file's convention: params minus the isocentre placement",
            "matrices": "row-major nested arrays",
        },
        "rotation_centre_in_ct_mm": [case.start.centre_in_ct.x, case.start.centre_in_ct.y, case.start.centre_in_ct.z],
        "isocentre_placement_mm": case.placement_mm,
        "optimizer": case.options.optimizer.name(),
        "metric": case.options.metric.to_string(),
        "levels": case.options.levels,
        "initial_params_user": case.user_params(&case.start),
        "initial_world_from_ct": matrix4(&case.start.world_from_ct_matrix()),
        "result": run,
        "truth": truth_json,
        "views": views_json,
    });
    fluoreg_io::write_json(&out.join("result.json"), &report)?;
    let p = case.user_params(&result.pose);
    println!(
        "found: t = [{:.3}, {:.3}, {:.3}] mm, r = [{:.3}, {:.3}, {:.3}] deg; cost {:.5}; {} DRRs in {:.1} s",
        p[0], p[1], p[2], p[3], p[4], p[5], result.final_cost, result.drr_count, result.wall_s
    );
    if let Some(t) = &truth_json {
        println!(
            "TRE {:.3} mm -> {:.3} mm (truth given in the case)",
            t["initial_tre_mm"].as_f64().unwrap_or(f64::NAN),
            t["final_tre_mm"].as_f64().unwrap_or(f64::NAN)
        );
    }
    println!(
        "wrote {} (result.json, targets, DRRs, overlays)",
        out.display()
    );
    Ok(())
}
