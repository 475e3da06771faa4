//! The global search's first stage: every rotation of a grid over the region, each with the
//! translation the images themselves give, scored on coarse DRRs.
//!
//! Translations need no search of their own. The CT's attenuation centroid `m_ct` is where the
//! images' own centroids point: each view's target centroid (background removed) is a ray from
//! its source, and the rays' closest point `m_world` is where the anatomy lies. A rotation `R`
//! then puts the grid centre at `m_world - R (m_ct - c)`. A DRR at that pose is shifted over
//! its target (normalised cross-correlation over every shift that keeps a quarter of the
//! image, on a 2x coarser copy, then +-1 px at full size), and the best shifts of the views,
//! triangulated, move `m_world` to where that rotation wants it. The rotation's score is the
//! weighted mean of `1 - NCC` at the best shifts: a rotation is judged as if its translation
//! were already right.

use nalgebra::{Matrix3, Point3, Vector3};
use rayon::prelude::*;

use super::region::{pose_of, rotation_of, SearchRegion};
use crate::geometry::{Camera, Pose};
use crate::pyramid::{downsample_image, downsample_mask};
use crate::register::View;
use crate::render::{render_batch, DrrValue, Renderer};
use crate::volume::{Image2, Volume};

/// A rotation of the grid with its translation from the images and its score.
#[derive(Clone, Debug)]
pub struct Scored {
    /// The pose (about the grid centre).
    pub pose: Pose,
    /// `1 - NCC` at the best shifts, weighted mean over views (0 best, 2 worst); the global
    /// search then replaces it by the method's measure at the pose.
    pub cost: f64,
}

/// The grid of rotations over the region: superior-axis directions on the cap of the region's
/// tilt with about `step_deg` between neighbours (rings of constant tilt), times rolls every
/// `step_deg` over the region's roll range, times the allowed flips. No rotation is favoured:
/// the truth lies anywhere between grid points.
pub fn rotation_grid(region: &SearchRegion, step_deg: f64) -> Vec<Matrix3<f64>> {
    let mut directions = vec![Vector3::z()];
    let rings = (region.tilt_deg / step_deg).round() as usize;
    for ring in 1..=rings {
        let tilt = (region.tilt_deg * ring as f64 / rings as f64).to_radians();
        let around = ((std::f64::consts::TAU * tilt.sin()) / step_deg.to_radians())
            .round()
            .max(3.0) as usize;
        // Each ring turned by half a step against the last, so that rings do not line up.
        let offset = if ring % 2 == 1 { 0.5 } else { 0.0 };
        for a in 0..around {
            let azimuth = std::f64::consts::TAU * (a as f64 + offset) / around as f64;
            directions.push(Vector3::new(
                tilt.sin() * azimuth.cos(),
                tilt.sin() * azimuth.sin(),
                tilt.cos(),
            ));
        }
    }
    let [from, to] = region.roll_deg;
    let span = to - from;
    let full = span >= 360.0;
    let rolls = ((span / step_deg).round() as usize).max(1);
    let roll_values: Vec<f64> = if full {
        (0..rolls)
            .map(|k| from + span * k as f64 / rolls as f64)
            .collect()
    } else {
        (0..=rolls)
            .map(|k| from + span * k as f64 / rolls as f64)
            .collect()
    };
    let mut grid = Vec::new();
    for &feet in region.orientation.flips() {
        for d in &directions {
            for &roll in &roll_values {
                grid.push(rotation_of(d, feet, roll));
            }
        }
    }
    grid
}

/// The attenuation-weighted centroid of a volume, CT frame, mm.
pub fn attenuation_centroid(volume: &Volume<f32>) -> Point3<f64> {
    let [nx, ny, nz] = volume.grid.dims;
    let (mut sum, mut total) = (Vector3::zeros(), 0.0f64);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                let v = volume.data[(k * ny + j) * nx + i].max(0.0) as f64;
                if v > 0.0 {
                    let p = volume
                        .grid
                        .point_from_index(&Vector3::new(i as f64, j as f64, k as f64));
                    sum += p.coords * v;
                    total += v;
                }
            }
        }
    }
    if total > 0.0 {
        Point3::from(sum / total)
    } else {
        volume.grid.centre_in_ct()
    }
}

/// The centroid `(column, row)` of a target's used pixels above its 10th percentile (the
/// background): where the anatomy's mass projects.
pub fn image_centroid(image: &Image2<f32>, mask: Option<&Image2<bool>>) -> Option<[f64; 2]> {
    let used = |n: usize| mask.is_none_or(|m| m.data[n]);
    let mut values: Vec<f32> = (0..image.data.len())
        .filter(|&n| used(n) && image.data[n].is_finite())
        .map(|n| image.data[n])
        .collect();
    if values.is_empty() {
        return None;
    }
    values.sort_by(f32::total_cmp);
    let floor = values[values.len() / 10];
    let (mut su, mut sv, mut total) = (0.0, 0.0, 0.0);
    for (n, &v) in image.data.iter().enumerate() {
        if used(n) && v.is_finite() && v > floor {
            let w = (v - floor) as f64;
            su += w * (n % image.width) as f64;
            sv += w * (n / image.width) as f64;
            total += w;
        }
    }
    (total > 0.0).then(|| [su / total, sv / total])
}

/// The point closest to the rays from each camera's source through its pixel `(u, v)`, in the
/// least-squares sense, pulled weakly (1e-4 of a ray's weight) towards `prior` so that one view
/// (or parallel rays) still gives a point: the prior's depth along a lone ray.
pub fn triangulate(rays: &[(&Camera, [f64; 2])], prior: &Point3<f64>) -> Point3<f64> {
    let mut a = Matrix3::identity() * 1e-4;
    let mut b = prior.coords * 1e-4;
    for (camera, [u, v]) in rays {
        let (origin, direction) = camera.ray_through_pixel(*u, *v);
        let d = direction.normalize();
        let m = Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * origin.coords;
    }
    a.lu().solve(&b).map_or(*prior, Point3::from)
}

/// NCC of `target` and `drr` with the DRR shifted by `(du, dv)` pixels (the DRR's pixel
/// `(u - du, v - dv)` against the target's `(u, v)`), over the used pixels where both exist;
/// `None` when fewer than a quarter of the pixels overlap or either is flat there.
fn shifted_ncc(
    target: &Image2<f32>,
    mask: Option<&Image2<bool>>,
    drr: &[f32],
    du: i64,
    dv: i64,
) -> Option<f64> {
    let (w, h) = (target.width as i64, target.height as i64);
    let (mut n, mut sa, mut sb, mut saa, mut sbb, mut sab) = (0usize, 0.0, 0.0, 0.0, 0.0, 0.0);
    for v in dv.max(0)..(h + dv).min(h) {
        for u in du.max(0)..(w + du).min(w) {
            let i = (v * w + u) as usize;
            if mask.is_some_and(|m| !m.data[i]) {
                continue;
            }
            let a = target.data[i] as f64;
            let b = drr[((v - dv) * w + (u - du)) as usize] as f64;
            n += 1;
            sa += a;
            sb += b;
            saa += a * a;
            sbb += b * b;
            sab += a * b;
        }
    }
    if n * 4 < (w * h) as usize {
        return None;
    }
    let nf = n as f64;
    let va = saa - sa * sa / nf;
    let vb = sbb - sb * sb / nf;
    let cov = sab - sa * sb / nf;
    (va > 1e-12 && vb > 1e-12).then(|| cov / (va * vb).sqrt())
}

/// The best shift `(du, dv)` of `drr` over `target` within `range` pixels of `around`, and its
/// NCC.
fn best_shift(
    target: &Image2<f32>,
    mask: Option<&Image2<bool>>,
    drr: &[f32],
    around: (i64, i64),
    range: i64,
) -> Option<((i64, i64), f64)> {
    let mut best: Option<((i64, i64), f64)> = None;
    for dv in around.1 - range..=around.1 + range {
        for du in around.0 - range..=around.0 + range {
            if let Some(c) = shifted_ncc(target, mask, drr, du, dv) {
                if best.is_none_or(|(_, b)| c > b) {
                    best = Some(((du, dv), c));
                }
            }
        }
    }
    best
}

/// One view at the coarse stage's size, with its half-size copy for the wide shift search.
pub struct CoarseView {
    view: View,
    half: Image2<f32>,
    half_mask: Option<Image2<bool>>,
}

impl CoarseView {
    /// A view (already at the coarse size) and its half-size copy.
    pub fn new(view: View) -> Self {
        let half = downsample_image(&view.image);
        let half_mask = view.mask.as_ref().map(downsample_mask);
        Self {
            view,
            half,
            half_mask,
        }
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.view.camera
    }

    /// The best shift of a DRR over this view's target (full-size pixels) and its NCC: every
    /// shift on the half-size copies that keeps a quarter of the image, then +-1 px at full
    /// size.
    fn shift(&self, drr: &Image2<f32>) -> Option<((i64, i64), f64)> {
        let half_drr = downsample_image(drr);
        let range = (self.half.width.max(self.half.height) / 2) as i64;
        let ((du, dv), _) = best_shift(
            &self.half,
            self.half_mask.as_ref(),
            &half_drr.data,
            (0, 0),
            range,
        )?;
        best_shift(
            &self.view.image,
            self.view.mask.as_ref(),
            &drr.data,
            (2 * du, 2 * dv),
            1,
        )
    }
}

/// Where the anatomy's centroid lies in the world, from the targets' centroids (the isocentre
/// when no view has one).
pub fn anatomy_in_world(views: &[CoarseView]) -> Point3<f64> {
    let rays: Vec<(&Camera, [f64; 2])> = views
        .iter()
        .filter_map(|v| {
            image_centroid(&v.view.image, v.view.mask.as_ref()).map(|c| (v.camera(), c))
        })
        .collect();
    triangulate(&rays, &Point3::origin())
}

/// Every rotation of `rotations` scored with its translation from the images (see the module
/// documentation), with the anatomy first placed at `anatomy_world`.
pub fn score_rotations(
    renderer: &dyn Renderer,
    views: &[CoarseView],
    rotations: &[Matrix3<f64>],
    m_ct: &Point3<f64>,
    anatomy_world: &Point3<f64>,
    centre_in_ct: Point3<f64>,
) -> Vec<Scored> {
    let place = |r: &Matrix3<f64>, anatomy: &Point3<f64>| {
        let centre_world = anatomy - r * (m_ct - centre_in_ct);
        pose_of(r, &Point3::from(centre_world), centre_in_ct)
    };
    let poses: Vec<Pose> = rotations.iter().map(|r| place(r, anatomy_world)).collect();
    let transforms: Vec<_> = poses.iter().map(Pose::world_from_ct).collect();
    let drrs: Vec<Vec<Image2<f32>>> = views
        .iter()
        .map(|v| render_batch(renderer, v.camera(), &transforms, DrrValue::LineIntegral))
        .collect();
    let total_weight: f64 = views.iter().map(|v| v.view.weight).sum();
    (0..rotations.len())
        .into_par_iter()
        .map(|i| {
            let mut cost = 0.0;
            let mut rays = Vec::new();
            let anatomy = poses[i].world_from_ct() * m_ct;
            for (k, v) in views.iter().enumerate() {
                match v.shift(&drrs[k][i]) {
                    Some(((du, dv), ncc)) => {
                        cost += v.view.weight * (1.0 - ncc);
                        if let Some(p) = v.camera().project(&anatomy) {
                            rays.push((v.camera(), [p.x + du as f64, p.y + dv as f64]));
                        }
                    }
                    None => cost += v.view.weight * 2.0,
                }
            }
            let moved = triangulate(&rays, &anatomy);
            Scored {
                pose: place(&rotations[i], &moved),
                cost: cost / total_weight,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::CArm;

    #[test]
    fn the_grid_covers_the_region_within_its_step() {
        let region = SearchRegion::default();
        let grid = rotation_grid(&region, 20.0);
        assert!(grid.iter().all(|r| region.contains_rotation(r)));
        // Any rotation of the region is within ~ the step's diagonal of a grid rotation.
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let camera = CArm::reference(64, 64, 6.0).camera().unwrap();
        let mut worst: f64 = 0.0;
        for _ in 0..300 {
            let pose = region
                .sample(&mut rng, Point3::origin(), &[&camera])
                .unwrap();
            let p = pose.params;
            let r = crate::geometry::rotation_from_angles_deg([p[3], p[4], p[5]]);
            let nearest = grid
                .iter()
                .map(|g| nalgebra::Rotation3::from_matrix_unchecked(g.transpose() * r).angle())
                .fold(f64::INFINITY, f64::min);
            worst = worst.max(nearest.to_degrees());
        }
        assert!(
            worst < 20.0,
            "a region rotation {worst} degrees from the grid"
        );
    }

    #[test]
    fn rays_through_a_point_triangulate_back_to_it() {
        let point = Point3::new(12.0, -30.0, 41.0);
        let cams: Vec<Camera> = [0.0, 90.0]
            .iter()
            .map(|&a| {
                CArm::reference(64, 64, 6.0)
                    .with_angles(a, 0.0)
                    .camera()
                    .unwrap()
            })
            .collect();
        let rays: Vec<(&Camera, [f64; 2])> = cams
            .iter()
            .map(|c| {
                let p = c.project(&point).unwrap();
                (c, [p.x, p.y])
            })
            .collect();
        let back = triangulate(&rays, &Point3::origin());
        assert!((back - point).norm() < 0.01, "{back}");
    }
}
