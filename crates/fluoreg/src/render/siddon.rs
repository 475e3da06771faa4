//! Exact radiological path: Siddon's algorithm in the incremental form of Jacobs et al.

use nalgebra::Vector3;

use super::Renderer;
use crate::error::Result;
use crate::geometry::clip_to_box;
use crate::grid::Grid3;
use crate::volume::Volume;

/// The exact line integral of the piecewise-constant volume (each voxel a uniform cube):
/// `sum over voxels crossed of mu_voxel * length of the ray inside it`.
///
/// Siddon, "Fast calculation of the exact radiological path for a three-dimensional CT array",
/// Med. Phys. 12(2), 1985, in the incremental form of Jacobs, Sundermann, De Sutter,
/// Christiaens and Lemahieu, "A fast algorithm to calculate the exact radiological path
/// through a pixel or voxel space", J. Comput. Inf. Technol. 6(1), 1998: after clipping the ray
/// to the volume box (voxel faces at index +-0.5), it keeps for each axis the parameter of the
/// next face crossing and steps to the nearest one, so each voxel visit costs a comparison
/// and an addition. Rays are first clipped to the box of the non-zero voxels (exact: the rest
/// adds 0).
#[derive(Clone, Debug)]
pub struct Siddon {
    grid: Grid3,
    data: Vec<f32>,
    /// Face-coordinate box (index + 0.5) of the non-zero voxels: `[lo, hi + 1]`.
    content_lo: Vector3<f64>,
    content_hi: Vector3<f64>,
}

impl Siddon {
    /// A Siddon renderer over `volume` (mu in 1/mm). Fails on non-finite voxels.
    pub fn new(volume: &Volume<f32>) -> Result<Self> {
        volume.check_finite()?;
        let (content_lo, content_hi) = match super::nonzero_bounds(volume) {
            None => (Vector3::zeros(), Vector3::zeros()),
            Some((lo, hi)) => (
                Vector3::new(lo[0] as f64, lo[1] as f64, lo[2] as f64),
                Vector3::new(hi[0] as f64 + 1.0, hi[1] as f64 + 1.0, hi[2] as f64 + 1.0),
            ),
        };
        Ok(Self {
            grid: volume.grid.clone(),
            data: volume.data.clone(),
            content_lo,
            content_hi,
        })
    }

    /// Bytes held for the volume.
    pub fn bytes_held(&self) -> usize {
        self.data.len() * std::mem::size_of::<f32>()
    }

    /// The exact line integral along `source + t d`, `t` in `[0, 1]`; `d_len_mm = |d|` in mm.
    fn walk(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        // Face coordinates: voxel i spans [i, i + 1].
        let s = source + Vector3::repeat(0.5);
        let Some((t0, t1)) = clip_to_box(&s, d, &self.content_lo, &self.content_hi, 0.0, 1.0)
        else {
            return 0.0;
        };
        let dims = self.grid.dims;
        let mut index = [0isize; 3];
        let mut step = [0isize; 3];
        let mut t_next = [f64::INFINITY; 3];
        let mut t_delta = [f64::INFINITY; 3];
        // The voxel the ray is in just after entering: evaluated between the entry and the
        // first face crossing, so that a ray entering on a face starts in the right voxel.
        for a in 0..3 {
            if d[a] > 0.0 {
                step[a] = 1;
                t_delta[a] = 1.0 / d[a];
                t_next[a] = ((s[a] + d[a] * t0).floor() + 1.0 - s[a]) / d[a];
            } else if d[a] < 0.0 {
                step[a] = -1;
                t_delta[a] = -1.0 / d[a];
                t_next[a] = ((s[a] + d[a] * t0).ceil() - 1.0 - s[a]) / d[a];
            }
        }
        let first = t_next.iter().cloned().fold(t1, f64::min);
        let mid = 0.5 * (t0 + first);
        for a in 0..3 {
            index[a] = ((s[a] + d[a] * mid).floor() as isize).clamp(0, dims[a] as isize - 1);
        }
        // Walk the voxels: the linear index and the voxels left along each axis step
        // incrementally, so a visit is a comparison, an addition and a load.
        let stride = [1isize, dims[0] as isize, (dims[0] * dims[1]) as isize];
        let mut n = index[0] * stride[0] + index[1] * stride[1] + index[2] * stride[2];
        let mut left = [0isize; 3];
        for a in 0..3 {
            left[a] = if step[a] > 0 {
                dims[a] as isize - 1 - index[a]
            } else {
                index[a]
            };
        }
        let mut t = t0;
        let mut sum = 0.0f64;
        loop {
            // The nearest face crossing (or the exit).
            let (mut axis, mut t_hit) = (3, t1);
            for (a, &ta) in t_next.iter().enumerate() {
                if ta < t_hit {
                    t_hit = ta;
                    axis = a;
                }
            }
            sum += self.data[n as usize] as f64 * (t_hit - t);
            if axis == 3 || left[axis] == 0 {
                break;
            }
            t = t_hit;
            left[axis] -= 1;
            n += step[axis] * stride[axis];
            t_next[axis] += t_delta[axis];
        }
        (sum * d_len_mm) as f32
    }
}

impl Renderer for Siddon {
    fn grid(&self) -> &Grid3 {
        &self.grid
    }

    fn trace(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        self.walk(source, d, d_len_mm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{CArm, Pose};
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::render::{render, DrrValue, RayMarcher};
    use nalgebra::{Isometry3, Point3};

    #[test]
    fn a_uniform_box_gives_mu_times_the_exact_chord() {
        let g = Grid3::centred([40, 30, 20], Vector3::repeat(1.0)).unwrap();
        let vol = Volume::new(g.clone(), vec![0.02; g.len()]).unwrap();
        let siddon = Siddon::new(&vol).unwrap();
        let cam = CArm::new(850.0, 1020.0, 41, 41, 0.5).camera().unwrap();
        let drr = render(
            &siddon,
            &cam,
            &Isometry3::identity(),
            DrrValue::LineIntegral,
        );
        for (u, v) in [(20, 20), (0, 0), (40, 13), (33, 40)] {
            let (_, d) = cam.ray_through_pixel(u as f64, v as f64);
            let expected = 0.02 * 30.0 * d.norm() / d.y.abs();
            assert!((drr.get(u, v) as f64 - expected).abs() < 1e-5 * expected);
        }
        // Rotated 30 degrees about z: the central chord is 30 / cos 30 mm.
        let pose = Pose::new([0.0, 0.0, 0.0, 0.0, 0.0, 30.0], Point3::origin());
        let c = render(&siddon, &cam, &pose.world_from_ct(), DrrValue::LineIntegral).get(20, 20);
        let expected = 0.02 * 30.0 / 30f64.to_radians().cos();
        assert!(
            (c as f64 - expected).abs() < 1e-5 * expected,
            "{c} vs {expected}"
        );
        // Outside the volume: 0.
        let wide = CArm::new(850.0, 1020.0, 400, 3, 1.0).camera().unwrap();
        assert_eq!(
            render(
                &siddon,
                &wide,
                &Isometry3::identity(),
                DrrValue::LineIntegral
            )
            .get(0, 1),
            0.0
        );
    }

    /// The exact path through a single voxel, by hand: a ray along x through voxel (1, 1, 1)
    /// of a 3^3 grid with 2 mm voxels crosses it for 2 mm, and the empty voxels add nothing.
    #[test]
    fn one_voxel_by_hand() {
        let g = Grid3::centred([3, 3, 3], Vector3::repeat(2.0)).unwrap();
        let mut data = vec![0.0f32; 27];
        data[g.linear_index(1, 1, 1)] = 0.5;
        let s = Siddon::new(&Volume::new(g, data).unwrap()).unwrap();
        // Index space: source at (-10, 1, 1), direction (20, 0, 0) = 40 mm per unit t.
        let v = s.walk(
            &Vector3::new(-10.0, 1.0, 1.0),
            &Vector3::new(20.0, 0.0, 0.0),
            40.0,
        );
        assert!((v - 1.0).abs() < 1e-6, "{v}");
        // Diagonal in the xy plane through the centre: sqrt(2) voxel widths = 2 sqrt(2) mm.
        let v = s.walk(
            &Vector3::new(-1.5, -1.5, 1.0),
            &Vector3::new(5.0, 5.0, 0.0),
            5.0 * 2f64.sqrt() * 2.0,
        );
        assert!((v as f64 - 0.5 * 2.0 * 2f64.sqrt()).abs() < 1e-5, "{v}");
    }

    /// Trilinear marching and the exact path model the volume differently (interpolated
    /// against piecewise constant), so on a phantom with sharp, barely resolved structures they
    /// differ by an amount that shrinks with the voxel size. Halving it must halve the
    /// difference (first-order convergence); at the phantom's default 1.5 mm they agree to
    /// 1 %. (On the real chest CT: `fluoreg-io`'s real-data test.)
    #[test]
    fn agrees_with_trilinear_marching_and_converges_with_resolution() {
        let difference = |dims: usize, voxel_mm: f64| {
            let vol = head_phantom(&PhantomOptions {
                seed: 1,
                dims: [dims; 3],
                voxel_mm,
            })
            .unwrap();
            let cam = CArm::new(850.0, 1020.0, 64, 64, 4.0)
                .with_angles(30.0, 10.0)
                .camera()
                .unwrap();
            let pose = Pose::new([3.0, -2.0, 1.0, 4.0, -3.0, 5.0], vol.grid.centre_in_ct())
                .world_from_ct();
            let a = render(
                &Siddon::new(&vol).unwrap(),
                &cam,
                &pose,
                DrrValue::LineIntegral,
            );
            let b = render(
                &RayMarcher::new(&vol, None).unwrap(),
                &cam,
                &pose,
                DrrValue::LineIntegral,
            );
            let num: f64 = a
                .data
                .iter()
                .zip(&b.data)
                .map(|(x, y)| ((x - y) as f64).powi(2))
                .sum();
            let den: f64 = a.data.iter().map(|x| (*x as f64).powi(2)).sum();
            (num / den).sqrt()
        };
        let (coarse, fine) = (difference(64, 3.0), difference(128, 1.5));
        assert!(fine < 0.01, "relative RMS at 1.5 mm: {fine}");
        let ratio = coarse / fine;
        assert!(
            (1.5..3.0).contains(&ratio),
            "{coarse} / {fine} = {ratio}: not first order"
        );
    }
}
