//! The pyramid levels of a registration, built once.
//!
//! One index convention everywhere: **level 0 is the finest** (the input itself); level `l` is
//! `2^l` times coarser (volume, images, masks and cameras downsampled `l` times). Levels are
//! *run* from the coarsest (`levels - 1`) down to 0; [`build_levels`] returns them in that
//! run order, each carrying its own index.

use std::borrow::Cow;

use super::{RegistrationOptions, View};
use crate::error::Result;
use crate::optim::StopRule;
use crate::pyramid::{downsample_image, downsample_mask, downsample_volume};
use crate::volume::Volume;

/// One pyramid level: everything its optimiser run needs.
pub struct Level<'a> {
    /// 0 = finest (full resolution).
    pub index: usize,
    /// The volume at this level (the input itself at level 0).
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

/// Every level of a registration, in run order (coarsest first, level 0 last).
pub fn build_levels<'a>(
    volume: &'a Volume<f32>,
    views: &[View],
    options: &RegistrationOptions,
    depth: usize,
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
            slab_voxels: options.slab_voxels,
            stop: StopRule {
                tolerance: options.level_tolerance(index),
                max_iterations: options.max_iterations(),
            },
            restart_scale,
        });
    }
    Ok(levels)
}
