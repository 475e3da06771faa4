//! The pyramid levels of a registration, built once.
//!
//! One index convention everywhere: **level 0 is the finest** (the input itself); level `l` is
//! `2^l` times coarser (volume, images, masks and cameras downsampled `l` times; each level's
//! volume then halved along any axis still much finer than its detector's pixels). Levels are
//! *run* from the coarsest (`levels - 1`) down to 0; [`build_levels`] returns them in that
//! run order, each carrying its own index.

use std::borrow::Cow;

use nalgebra::Point3;

use super::{RegistrationOptions, View};
use crate::error::Result;
use crate::optim::StopRule;
use crate::pyramid::{
    downsample_image, downsample_mask, downsample_volume, downsample_volume_axes,
};
use crate::volume::Volume;

/// One pyramid level: everything its optimiser run needs.
pub struct Level<'a> {
    /// 0 = finest (full resolution).
    pub index: usize,
    /// The volume at this level: the pyramid's (the input itself at level 0), matched to the
    /// level's detector ([`matched_to_detector`]).
    pub volume: Cow<'a, Volume<f32>>,
    /// Every view at this level: camera, target and mask downsampled together.
    pub views: Vec<View>,
    /// Smallest voxel size at this level, mm.
    pub voxel_mm: f64,
    /// The trilinear renderer's slab thickness, voxels (the options' `slab_voxels`).
    pub slab_voxels: f64,
    /// When this level's optimiser run stops.
    pub stop: StopRule,
    /// The scale a restarting optimiser starts from: the ranges on the coarsest level, the
    /// next coarser level's tolerance on the others.
    pub restart_scale: Vec<f64>,
}

impl Level<'_> {
    /// Detector size (columns, rows) of the first view at this level.
    pub fn detector(&self) -> (usize, usize) {
        let c = &self.views[0].camera;
        (c.width(), c.height())
    }
}

/// The view one level coarser.
pub(crate) fn downsampled_view(finer: &View) -> Result<View> {
    Ok(View {
        name: finer.name.clone(),
        camera: finer.camera.downsampled()?,
        image: downsample_image(&finer.image),
        mask: finer.mask.as_ref().map(downsample_mask),
        weight: finer.weight,
        intensity: finer.intensity,
    })
}

/// An axis is halved while its doubled spacing stays below this many pixel footprints: that
/// is, while halving brings the spacing nearer the footprint by ratio (`2s / p < p / s`), so
/// that a level's voxels end between `1/sqrt(2)` and `sqrt(2)` footprints, or finer when the
/// CT is.
pub(crate) const MATCHED_VOXEL_FOOTPRINTS: f64 = std::f64::consts::SQRT_2;

/// The smallest pixel footprint of `views` at `centre_in_world`, mm: the distance from each
/// source over its focal length in pixels (the larger of the two axes').
fn finest_footprint_mm(views: &[View], centre_in_world: &Point3<f64>) -> f64 {
    views
        .iter()
        .map(|v| {
            let k = v.camera.intrinsics();
            let focal = k[(0, 0)].abs().max(k[(1, 1)].abs());
            (v.camera.source_in_world() - centre_in_world).norm() / focal
        })
        .fold(f64::INFINITY, f64::min)
}

/// The level's volume with each axis halved (blurred and decimated) while that brings its
/// spacing nearer the finest view's pixel footprint ([`MATCHED_VOXEL_FOOTPRINTS`]): rays cross
/// fewer, larger voxels where the detector's pixels could not resolve finer ones (a 0.7 mm CT
/// under 1.25 mm footprints is traced at 1.4 mm). A volume already as coarse as the detector
/// is returned as it is.
fn matched_to_detector<'a>(
    mut volume: Cow<'a, Volume<f32>>,
    views: &[View],
    centre_in_world: &Point3<f64>,
) -> Result<Cow<'a, Volume<f32>>> {
    let footprint = finest_footprint_mm(views, centre_in_world);
    loop {
        let g = &volume.grid;
        let halve: [bool; 3] = std::array::from_fn(|a| {
            g.dims[a] >= 4 && 2.0 * g.spacing_mm[a] < MATCHED_VOXEL_FOOTPRINTS * footprint
        });
        if !halve.contains(&true) {
            return Ok(volume);
        }
        volume = Cow::Owned(downsample_volume_axes(&volume, halve)?);
    }
}

/// The volume a registration's finest level traces for `views`: `volume` matched to their
/// detector ([`matched_to_detector`]) at `centre_in_world`.
pub(crate) fn matched_volume<'a>(
    volume: &'a Volume<f32>,
    views: &[View],
    centre_in_world: &Point3<f64>,
) -> Result<Cow<'a, Volume<f32>>> {
    matched_to_detector(Cow::Borrowed(volume), views, centre_in_world)
}

/// Every level of a registration, in run order (coarsest first, level 0 last).
pub fn build_levels<'a>(
    volume: &'a Volume<f32>,
    views: &[View],
    options: &RegistrationOptions,
    depth: usize,
    centre_in_world: &Point3<f64>,
) -> Result<Vec<Level<'a>>> {
    let mut volumes: Vec<Cow<'a, Volume<f32>>> = vec![Cow::Borrowed(volume)];
    let mut view_sets: Vec<Vec<View>> = vec![views.to_vec()];
    for l in 1..depth {
        volumes.push(Cow::Owned(downsample_volume(&volumes[l - 1])?));
        let coarser = view_sets[l - 1]
            .iter()
            .map(downsampled_view)
            .collect::<Result<Vec<_>>>()?;
        view_sets.push(coarser);
    }
    let coarsest = depth - 1;
    let mut levels = Vec::with_capacity(depth);
    for (index, (volume, views)) in volumes.into_iter().zip(view_sets).enumerate().rev() {
        let volume = matched_to_detector(volume, &views, centre_in_world)?;
        let voxel_mm = volume.grid.min_spacing_mm();
        let restart_scale = if index == coarsest {
            options.ranges.to_vec()
        } else {
            options.level_tolerance(index + 1)
        };
        levels.push(Level {
            index,
            volume,
            views,
            voxel_mm,
            slab_voxels: options.level_slab_voxels(index),
            stop: StopRule {
                tolerance: options.level_tolerance(index),
                max_iterations: options.max_iterations(),
            },
            restart_scale,
        });
    }
    Ok(levels)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CArm;
    use crate::grid::Grid3;
    use crate::volume::Image2;
    use nalgebra::Vector3;

    fn view(pixel_mm: f64) -> View {
        let camera = CArm::reference(32, 32, pixel_mm).camera().unwrap();
        View::new("ap", camera, Image2::filled(32, 32, 1.0f32))
    }

    #[test]
    fn a_volume_finer_than_the_detector_is_halved_until_it_matches_and_a_coarse_one_kept() {
        let grid = Grid3::centred([32, 32, 16], Vector3::new(1.0, 1.0, 3.0)).unwrap();
        let volume = Volume::new(grid.clone(), vec![0.01f32; grid.len()]).unwrap();
        let centre = Point3::origin();
        // 4 mm pixels, 850 / 1020 of that at the isocentre: a footprint of 3.33 mm. Across,
        // 1 -> 2 -> 4 mm (nearer 3.33 each time; 8 would not be); the 3 mm axis is kept (6 mm
        // would be further from 3.33 than 3 mm is).
        let footprint = finest_footprint_mm(&[view(4.0)], &centre);
        let expected = 4.0 * crate::REFERENCE_SID_MM / crate::REFERENCE_SDD_MM;
        assert!((footprint - expected).abs() < 1e-9, "{footprint}");
        let matched = matched_to_detector(Cow::Borrowed(&volume), &[view(4.0)], &centre).unwrap();
        assert_eq!(matched.grid.dims, [8, 8, 16]);
        assert_eq!(matched.grid.spacing_mm, Vector3::new(4.0, 4.0, 3.0));
        // The finest of several views decides: a 1 mm-pixel view keeps the volume as it is.
        let kept =
            matched_to_detector(Cow::Borrowed(&volume), &[view(4.0), view(1.0)], &centre).unwrap();
        assert!(matches!(kept, Cow::Borrowed(_)));
    }
}
