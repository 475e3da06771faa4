//! One tracked view, compared on a sparse sample at full resolution (line-integral and raw
//! views, `fit.rs`) or densely at a coarser level (processed radiographs, `dense.rs`): the one
//! interface the tracker's search and assessment use.

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};

use super::dense::{DenseFit, DensePrepared, DenseTarget, DenseView};
use super::fit::{FrameTarget, ViewFit, ViewSample};
use crate::confidence::ViewEvidence;
use crate::error::Result;
use crate::geometry::Camera;
use crate::register::{matched_volume, IntensityModel, RegistrationOptions, View};
use crate::render::{render_batch_into, render_spans_into, DrrValue, RayMarcher};
use crate::volume::{Image2, Volume};
use crate::MetricChoice;

/// How a view is compared.
pub(super) enum TrackView {
    /// A sparse sample at full resolution, traced by the tracker's renderer.
    Sample(ViewSample),
    /// Every pixel of a coarser level, traced by the view's own renderer of the volume
    /// matched to that level.
    Dense(DenseView, Box<RayMarcher>),
}

/// A frame's target for one view.
pub(super) enum Target {
    Sample(FrameTarget),
    Dense(DenseTarget),
}

/// A frame's derivatives made ready for the normal equations of one view.
pub(super) enum Prepared {
    Sample(Vec<Vector6<f64>>),
    Dense(DensePrepared),
}

/// One view's fit at one pose.
pub(super) enum Fit {
    Sample(ViewFit),
    Dense(DenseFit),
}

impl Fit {
    pub fn cost(&self) -> f64 {
        match self {
            Fit::Sample(f) => f.cost,
            Fit::Dense(f) => f.cost,
        }
    }
}

impl TrackView {
    /// `view` as the tracker compares it: densely at a coarser level when processed (with
    /// the registration's local-NCC window, 11 px unless its metric says another), else on
    /// a sample of `rays` pixels.
    pub fn new(
        view: &View,
        volume: &Volume<f32>,
        options: &RegistrationOptions,
        rays: usize,
    ) -> Result<Self> {
        if view.intensity != IntensityModel::Processed {
            return Ok(TrackView::Sample(ViewSample::new(view, rays)));
        }
        let window = match options.metric {
            MetricChoice::LocalNcc { patch } => patch,
            _ => 11,
        };
        let dense = DenseView::new(view, window)?;
        let level_view = View::new(
            view.name.clone(),
            dense.camera.clone(),
            Image2::filled(dense.camera.width(), dense.camera.height(), 0.0),
        );
        let matched = matched_volume(volume, &[level_view], &Point3::origin())?;
        let slab = options.coarse_slab_voxels;
        let renderer = RayMarcher::new(&matched, Some(slab))?;
        Ok(TrackView::Dense(dense, Box::new(renderer)))
    }

    pub fn weight(&self) -> f64 {
        match self {
            TrackView::Sample(s) => s.weight,
            TrackView::Dense(d, _) => d.weight,
        }
    }

    pub fn intensity(&self) -> IntensityModel {
        match self {
            TrackView::Sample(s) => s.intensity,
            TrackView::Dense(d, _) => d.intensity,
        }
    }

    /// The camera the view is compared in (the full detector's, or the level's).
    pub fn camera(&self) -> &Camera {
        match self {
            TrackView::Sample(s) => &s.camera,
            TrackView::Dense(d, _) => &d.camera,
        }
    }

    /// The view's DRRs at `poses` (each the compared camera's size; a sample's zero outside
    /// it), traced by `fine` for a sample.
    pub fn render(&self, fine: &RayMarcher, poses: &[Isometry3<f64>]) -> Vec<Vec<f32>> {
        let camera = self.camera();
        let pixels = camera.width() * camera.height();
        let mut buffer = vec![0.0f32; poses.len() * pixels];
        match self {
            TrackView::Sample(s) => render_spans_into(
                fine,
                camera,
                poses,
                DrrValue::LineIntegral,
                &s.spans,
                &mut buffer,
            ),
            TrackView::Dense(_, renderer) => render_batch_into(
                renderer.as_ref(),
                camera,
                poses,
                DrrValue::LineIntegral,
                &mut buffer,
            ),
        }
        buffer.chunks(pixels).map(<[f32]>::to_vec).collect()
    }

    pub fn target(&self, k: usize, image: &Image2<f32>) -> Result<Target> {
        Ok(match self {
            TrackView::Sample(s) => Target::Sample(s.target(k, image)?),
            TrackView::Dense(d, _) => Target::Dense(d.target(k, image)?),
        })
    }

    pub fn fit(&self, target: &Target, drr: &[f32]) -> Fit {
        match (self, target) {
            (TrackView::Sample(s), Target::Sample(t)) => Fit::Sample(s.fit(t, drr)),
            (TrackView::Dense(d, _), Target::Dense(t)) => Fit::Dense(d.fit(t, drr)),
            _ => unreachable!("a view's target is of its kind"),
        }
    }

    /// Per compared pixel (the sample's, or every pixel of the level), the DRR's
    /// derivatives by central differences of the stencil's DRRs.
    pub fn derivatives(&self, drrs: &[Vec<f32>], h: &[f64; 6]) -> Vec<[f64; 6]> {
        match self {
            TrackView::Sample(s) => s.derivatives(drrs, h),
            TrackView::Dense(..) => DenseView::derivatives(drrs, h),
        }
    }

    /// The frame's derivatives made ready for [`TrackView::add_normal_equations`].
    pub fn prepare(&self, target: &Target, jacobian: &[[f64; 6]]) -> Prepared {
        match (self, target) {
            (TrackView::Sample(s), Target::Sample(t)) => Prepared::Sample(s.prepare(t, jacobian)),
            (TrackView::Dense(d, _), Target::Dense(t)) => Prepared::Dense(d.prepare(t, jacobian)),
            _ => unreachable!("a view's target is of its kind"),
        }
    }

    pub fn add_normal_equations(
        &self,
        target: &Target,
        fit: &Fit,
        prepared: &Prepared,
        h: &mut Matrix6<f64>,
        g: &mut Vector6<f64>,
    ) {
        match (self, target, fit, prepared) {
            (TrackView::Sample(s), Target::Sample(_), Fit::Sample(f), Prepared::Sample(rows)) => {
                s.add_normal_equations(f, rows, h, g);
            }
            (TrackView::Dense(d, _), Target::Dense(t), Fit::Dense(f), Prepared::Dense(p)) => {
                d.add_normal_equations(t, f, p, h, g);
            }
            _ => unreachable!("a view's target, fit and prepared terms are of its kind"),
        }
    }

    /// What the assessment judges of this view: its target, the pixels compared and the
    /// stencil's DRRs.
    pub fn evidence(&self, target: &Target, drrs: Vec<Vec<f32>>) -> ViewEvidence {
        let (image, used) = match target {
            Target::Sample(t) => (t.image.clone(), Some(t.mask.clone())),
            Target::Dense(t) => (t.image.clone(), t.mask.clone()),
        };
        ViewEvidence {
            target: image,
            used,
            line_integral: self.intensity() == IntensityModel::LineIntegral,
            drrs,
        }
    }
}
