//! Digitally reconstructed radiographs (DRRs).
//!
//! A DRR pixel is the line integral of the attenuation coefficient mu (1/mm) along the ray from
//! the source to the pixel centre, clipped to the volume box (dimensionless); optionally
//! converted to intensity `I0 exp(-line integral)` (see [`DrrValue`]).
//!
//! Renderers work in the volume's continuous index space: [`ViewRays`] transforms the camera's
//! rays there once per pose, so the inner loop steps a ray with additions only.

mod empty_space;
mod lanes;
pub mod march;
pub mod siddon;

use nalgebra::{Isometry3, Vector3};
use rayon::prelude::*;

use crate::error::Result;
use crate::geometry::Camera;
use crate::grid::Grid3;
use crate::volume::{Image2, Volume};

pub use march::{RayMarcher, DEFAULT_SLAB_VOXELS};
pub use siddon::Siddon;

crate::closed_choice! {
    /// Which renderer makes the DRRs (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum RendererChoice as "renderer" {
        /// [`RayMarcher`]: trilinear samples, one per voxel slab along the ray (Joseph). The default.
        #[default]
        Trilinear = "trilinear",
        /// [`Siddon`]: the exact radiological path through the voxels.
        Siddon = "siddon",
    }
}

impl RendererChoice {
    /// The chosen renderer of `volume`: the marcher with slabs of `slab_voxels` voxels
    /// (`None`: its default, one voxel) or Siddon (which has no slabs).
    pub fn build(
        self,
        volume: &Volume<f32>,
        slab_voxels: Option<f64>,
    ) -> Result<Box<dyn Renderer>> {
        Ok(match self {
            RendererChoice::Trilinear => Box::new(RayMarcher::new(volume, slab_voxels)?),
            RendererChoice::Siddon => Box::new(Siddon::new(volume)?),
        })
    }
}

/// A boxed renderer renders as the renderer in the box (each method forwarded, so that a
/// packet renderer keeps its packets).
impl Renderer for Box<dyn Renderer> {
    fn grid(&self) -> &Grid3 {
        self.as_ref().grid()
    }

    fn trace(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32 {
        self.as_ref().trace(source, d, d_len_mm)
    }

    fn render_span(&self, rays: &ViewRays, v: usize, u0: usize, out: &mut [f32]) {
        self.as_ref().render_span(rays, v, u0, out);
    }

    fn render_tile(&self, rays: &ViewRays, v0: usize, u0: usize, columns: usize, out: &mut [f32]) {
        self.as_ref().render_tile(rays, v0, u0, columns, out);
    }

    fn render_pixels(&self, rays: &ViewRays, pixels: &[(usize, usize)], out: &mut [f32]) {
        self.as_ref().render_pixels(rays, pixels, out);
    }
}

/// What a DRR pixel holds.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
#[non_exhaustive]
pub enum DrrValue {
    /// The line integral of mu along the ray (dimensionless). The default.
    #[default]
    LineIntegral,
    /// The transmitted intensity `i0 * exp(-line integral)` (Beer-Lambert).
    Intensity {
        /// Unattenuated intensity.
        i0: f32,
    },
}

impl DrrValue {
    fn apply(self, line_integral: f32) -> f32 {
        match self {
            DrrValue::LineIntegral => line_integral,
            DrrValue::Intensity { i0 } => i0 * (-line_integral).exp(),
        }
    }
}

/// The rays of one view for one pose, in the volume's continuous index space.
///
/// The ray of pixel `(u, v)` is `source + t * (d0 + u du + v dv)` for `t` in `[0, 1]` (t = 1 on
/// the detector), in index units; `*_mm` are the same direction vectors in mm, for lengths.
#[derive(Clone, Debug)]
pub struct ViewRays {
    /// The source in index coordinates.
    pub source: Vector3<f64>,
    /// Direction basis in index units.
    pub d0: Vector3<f64>,
    /// Change of the direction per column.
    pub du: Vector3<f64>,
    /// Change of the direction per row.
    pub dv: Vector3<f64>,
    /// `d0` in mm (any rigid frame: only its length is used).
    pub d0_mm: Vector3<f64>,
    /// `du` in mm.
    pub du_mm: Vector3<f64>,
    /// `dv` in mm.
    pub dv_mm: Vector3<f64>,
    /// Detector columns.
    pub width: usize,
    /// Detector rows.
    pub height: usize,
}

impl ViewRays {
    /// The rays of `camera` through a volume on `grid` placed in the world by `world_from_ct`.
    pub fn new(camera: &Camera, world_from_ct: &Isometry3<f64>, grid: &Grid3) -> Self {
        let index_from_ct = grid.index_from_ct();
        let linear = index_from_ct.fixed_view::<3, 3>(0, 0).into_owned();
        let offset: Vector3<f64> = index_from_ct.fixed_view::<3, 1>(0, 3).into_owned();
        let ct_from_world = world_from_ct.inverse();
        let source_ct = ct_from_world * camera.source_in_world();
        let (d0w, duw, dvw) = camera.pixel_direction_basis();
        let to_ct = |d: Vector3<f64>| ct_from_world.rotation * d;
        let (d0c, duc, dvc) = (to_ct(d0w), to_ct(duw), to_ct(dvw));
        Self {
            source: linear * source_ct.coords + offset,
            d0: linear * d0c,
            du: linear * duc,
            dv: linear * dvc,
            d0_mm: d0c,
            du_mm: duc,
            dv_mm: dvc,
            width: camera.width(),
            height: camera.height(),
        }
    }

    /// Direction of pixel `(u, v)` in index units and its length in mm.
    #[inline]
    pub fn direction(&self, u: f64, v: f64) -> (Vector3<f64>, f64) {
        let d = self.d0 + self.du * u + self.dv * v;
        let len = (self.d0_mm + self.du_mm * u + self.dv_mm * v).norm();
        (d, len)
    }
}

/// A DRR renderer: the line integral of mu along rays through a volume it holds.
pub trait Renderer: Sync + Send {
    /// The grid of the volume being rendered.
    fn grid(&self) -> &Grid3;

    /// The line integral along one ray `source + t d`, `t` in `[0, 1]`, in index space, where
    /// `d_len_mm` is the length of `d` in mm.
    fn trace(&self, source: &Vector3<f64>, d: &Vector3<f64>, d_len_mm: f64) -> f32;

    /// Line integrals for the pixels `u0 .. u0 + out.len()` of row `v` of a view into `out`.
    fn render_span(&self, rays: &ViewRays, v: usize, u0: usize, out: &mut [f32]) {
        for (k, px) in out.iter_mut().enumerate() {
            let (d, len) = rays.direction((u0 + k) as f64, v as f64);
            *px = self.trace(&rays.source, &d, len);
        }
    }

    /// Line integrals for the tile of pixels `u0 .. u0 + columns` of rows `v0 ..` of a view
    /// into `out` (row after row, `out.len() / columns` rows), each the same value as
    /// [`Self::render_span`] gives it: the batch renderer's unit of work, which a renderer
    /// tracing rays in packets traces together.
    fn render_tile(&self, rays: &ViewRays, v0: usize, u0: usize, columns: usize, out: &mut [f32]) {
        for (r, row) in out.chunks_mut(columns).enumerate() {
            self.render_span(rays, v0 + r, u0, row);
        }
    }

    /// Line integrals for any pixels `(column, row)` of a view into `out` (one per pixel),
    /// each the same value as [`Self::render_span`] gives it: sparse rays, for pixel samples
    /// and masks.
    fn render_pixels(&self, rays: &ViewRays, pixels: &[(usize, usize)], out: &mut [f32]) {
        for (&(u, v), px) in pixels.iter().zip(out) {
            let (d, len) = rays.direction(u as f64, v as f64);
            *px = self.trace(&rays.source, &d, len);
        }
    }
}

/// `floor(x)` for |x| < 2^52 without libm's `floor` (a call on baseline x86-64, which has no
/// rounding instruction); the renderers' per-ray set-up uses it.
#[inline]
pub(crate) fn floor(x: f64) -> f64 {
    let t = x as i64 as f64;
    t - f64::from(u8::from(t > x))
}

/// `ceil(x)` for |x| < 2^52, as [`floor`].
#[inline]
pub(crate) fn ceil(x: f64) -> f64 {
    let t = x as i64 as f64;
    t + f64::from(u8::from(t < x))
}

/// The smallest and largest voxel index, per axis, of the non-zero voxels; `None` when every
/// voxel is 0. Renderers clip rays to this box: outside it they would add 0.
///
/// Row by row: a row's first and last non-zero voxels bound it on `i`, and a row with any
/// bounds `j` and `k`, so no voxel's index is divided out of its linear position (three
/// integer divisions per non-zero voxel made this a large part of building a renderer for
/// a CT, 0.4-0.8 s for the chest CT).
pub(crate) fn nonzero_bounds(
    volume: &crate::volume::Volume<f32>,
) -> Option<([usize; 3], [usize; 3])> {
    let [nx, ny, _] = volume.grid.dims;
    let mut lo = [usize::MAX; 3];
    let mut hi = [0usize; 3];
    for (r, row) in volume.data.chunks_exact(nx.max(1)).enumerate() {
        let Some(first) = row.iter().position(|&v| v != 0.0) else {
            continue;
        };
        let last = row.iter().rposition(|&v| v != 0.0).unwrap_or(first);
        let (j, k) = (r % ny, r / ny);
        for (a, (low, high)) in [(first, last), (j, j), (k, k)].into_iter().enumerate() {
            lo[a] = lo[a].min(low);
            hi[a] = hi[a].max(high);
        }
    }
    (lo[0] != usize::MAX).then_some((lo, hi))
}

/// Rows per work item (a band) of the batch renderer.
const TILE_ROWS: usize = 8;
/// Columns per tile within a band.
const TILE_COLUMNS: usize = 16;

/// One DRR of the volume held by `renderer`, placed by `world_from_ct`, seen by `camera`.
/// Rows are rendered in parallel.
///
/// ```
/// use fluoreg::{render, CArm, DrrValue, Grid3, Pose, RendererChoice, Volume};
///
/// // 100 mm of water (mu 0.02 / mm) on the central ray: a line integral of 2.
/// let grid = Grid3::centred([50, 50, 50], nalgebra::Vector3::repeat(2.0))?;
/// let water = Volume::new(grid, vec![0.02f32; 50 * 50 * 50])?;
/// let camera = CArm::reference(33, 33, 2.0).camera()?;
/// let pose = Pose::new([0.0; 6], water.grid.centre_in_ct()).world_from_ct();
/// for choice in [RendererChoice::Siddon, RendererChoice::Trilinear] {
///     let renderer = choice.build(&water, None)?;
///     let drr = render(renderer.as_ref(), &camera, &pose, DrrValue::LineIntegral);
///     assert!((drr.get(16, 16) - 2.0).abs() < 1e-3, "{choice}: {}", drr.get(16, 16));
/// }
/// # Ok::<(), fluoreg::Error>(())
/// ```
pub fn render(
    renderer: &dyn Renderer,
    camera: &Camera,
    world_from_ct: &Isometry3<f64>,
    value: DrrValue,
) -> Image2<f32> {
    let mut out = Image2::filled(camera.width(), camera.height(), 0.0f32);
    render_batch_into(
        renderer,
        camera,
        std::slice::from_ref(world_from_ct),
        value,
        &mut out.data,
    );
    out
}

/// The batch renderers' work split, in ray-major order: every pose's image (one after
/// another in `out`) is cut into bands of `TILE_ROWS` rows, and the bands of the same rows
/// of all poses are handed together, in parallel, to `work` with the poses' rays, the
/// band's first row and one band per pose. A work item thus renders the same pixels for
/// every pose, whose rays (near each other in the volume when the poses are) then follow
/// one another in the cache: measured faster than pose-major order (one pose's band per
/// item) in 7 of 8 cases (BENCHMARKS.md, "Batches"). Small images still keep every core
/// busy when there are at least as many bands as cores.
fn for_each_band(
    renderer: &dyn Renderer,
    camera: &Camera,
    poses: &[Isometry3<f64>],
    out: &mut [f32],
    work: impl Fn(&[ViewRays], usize, &mut [&mut [f32]]) + Sync,
) {
    let (w, h) = (camera.width(), camera.height());
    let rays: Vec<ViewRays> = poses
        .iter()
        .map(|p| ViewRays::new(camera, p, renderer.grid()))
        .collect();
    let mut groups: Vec<Vec<&mut [f32]>> = (0..h.div_ceil(TILE_ROWS))
        .map(|_| Vec::with_capacity(poses.len()))
        .collect();
    for image in out.chunks_mut(w * h) {
        for (b, band) in image.chunks_mut(w * TILE_ROWS).enumerate() {
            groups[b].push(band);
        }
    }
    groups
        .into_par_iter()
        .enumerate()
        .for_each(|(b, mut bands)| work(&rays, b * TILE_ROWS, &mut bands));
}

/// DRRs for many poses of the volume in one view, written one after another into `out`
/// (`poses.len() * width * height` values). Work is spread over the bands of rows, each
/// rendered for all poses (see `for_each_band`).
pub fn render_batch_into(
    renderer: &dyn Renderer,
    camera: &Camera,
    poses: &[Isometry3<f64>],
    value: DrrValue,
    out: &mut [f32],
) {
    let (w, h) = (camera.width(), camera.height());
    assert_eq!(out.len(), poses.len() * w * h, "output buffer size");
    // Bands are walked in tiles of TILE_COLUMNS columns: neighbouring rays cross neighbouring
    // voxels, so a tile's rays share the cache lines a row of the whole detector would have
    // evicted; each tile for every pose in turn.
    for_each_band(renderer, camera, poses, out, |rays, v0, bands| {
        let rows = bands[0].len() / w;
        for u0 in (0..w).step_by(TILE_COLUMNS) {
            let span = TILE_COLUMNS.min(w - u0);
            let mut tile = [0.0f32; TILE_ROWS * TILE_COLUMNS];
            let tile = &mut tile[..rows * span];
            for (rays, band) in rays.iter().zip(bands.iter_mut()) {
                renderer.render_tile(rays, v0, u0, span, tile);
                for (r, row) in tile.chunks(span).enumerate() {
                    band[r * w + u0..][..span].copy_from_slice(row);
                }
            }
        }
        if value != DrrValue::LineIntegral {
            for band in bands.iter_mut() {
                for x in band.iter_mut() {
                    *x = value.apply(*x);
                }
            }
        }
    });
}

/// A run of pixels in one detector row: `len` pixels from column `first_column` of row `row`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RowSpan {
    /// The detector row (v).
    pub row: usize,
    /// The first column (u) of the run.
    pub first_column: usize,
    /// The run's length, pixels.
    pub len: usize,
}

impl RowSpan {
    /// The run's columns.
    pub fn columns(&self) -> std::ops::Range<usize> {
        self.first_column..self.first_column + self.len
    }
}

/// DRRs of only some pixels, for many poses in one view: the runs `spans` (in row order as
/// [`crate::register::PixelSample`] gives them) of each
/// image are rendered into `out` (`poses.len() * width * height` values), the other pixels
/// are left as they are. A pixel's value is the same as [`render_batch_into`]'s (each ray is
/// traced alone), and the work is split the same way.
pub fn render_spans_into(
    renderer: &dyn Renderer,
    camera: &Camera,
    poses: &[Isometry3<f64>],
    value: DrrValue,
    spans: &[RowSpan],
    out: &mut [f32],
) {
    let (w, h) = (camera.width(), camera.height());
    assert_eq!(out.len(), poses.len() * w * h, "output buffer size");
    debug_assert!(
        spans.windows(2).all(|s| s[0].row <= s[1].row),
        "spans in row order"
    );
    for_each_band(renderer, camera, poses, out, |rays, v0, bands| {
        let v1 = v0 + bands[0].len() / w;
        let first = spans.partition_point(|s| s.row < v0);
        let last = spans.partition_point(|s| s.row < v1);
        // The band's pixels as one list, so that a renderer tracing rays in packets fills
        // them however short the runs are.
        let pixels: Vec<(usize, usize)> = spans[first..last]
            .iter()
            .flat_map(|s| s.columns().map(move |u| (u, s.row)))
            .collect();
        let mut values = vec![0.0f32; pixels.len()];
        for (rays, band) in rays.iter().zip(bands.iter_mut()) {
            renderer.render_pixels(rays, &pixels, &mut values);
            for (&(u, v), &x) in pixels.iter().zip(&values) {
                band[(v - v0) * w + u] = value.apply(x);
            }
        }
    });
}

/// DRRs for many poses as separate images (see [`render_batch_into`]).
pub fn render_batch(
    renderer: &dyn Renderer,
    camera: &Camera,
    poses: &[Isometry3<f64>],
    value: DrrValue,
) -> Vec<Image2<f32>> {
    let (w, h) = (camera.width(), camera.height());
    let mut buf = vec![0.0f32; poses.len() * w * h];
    render_batch_into(renderer, camera, poses, value, &mut buf);
    buf.chunks(w * h)
        .map(|c| Image2 {
            width: w,
            height: h,
            data: c.to_vec(),
        })
        .collect()
}

/// Shared checks of the renderers' tests.
#[cfg(test)]
pub(crate) mod testing {
    use super::{render, DrrValue, Renderer};
    use crate::geometry::{CArm, Camera, Pose};
    use crate::phantom::{head_phantom, PhantomOptions};
    use crate::volume::Volume;
    use nalgebra::Isometry3;

    /// The 48^3 phantom (4 mm voxels) with mu below 0.025 /mm set to 0, so that many 8^3
    /// blocks are exactly empty.
    pub fn thresholded_phantom(seed: u64) -> Volume<f32> {
        let mut v = head_phantom(&PhantomOptions {
            seed,
            dims: [48; 3],
            voxel_mm: 4.0,
        })
        .expect("a valid phantom");
        for x in v.data.iter_mut() {
            if *x < 0.025 {
                *x = 0.0;
            }
        }
        v
    }

    /// Views of `v` that renderers are compared at: an AP and a lateral one (rays along voxel
    /// faces, restarts on faces) and two oblique poses, on a `width x height` detector of
    /// `pixel_mm` pixels.
    pub fn comparison_views(
        v: &Volume<f32>,
        width: usize,
        height: usize,
        pixel_mm: f64,
    ) -> Vec<(Camera, Isometry3<f64>)> {
        [
            (0.0, [0.0; 6]),
            (90.0, [0.0; 6]),
            (30.0, [7.0, -3.0, 11.0, 21.0, -33.0, 48.0]),
            (0.0, [-20.0, 5.0, 0.0, 90.0, 0.0, 13.0]),
        ]
        .into_iter()
        .map(|(primary, params)| {
            let camera = CArm::reference(width, height, pixel_mm)
                .with_angles(primary, 0.0)
                .camera()
                .expect("a valid C-arm");
            (
                camera,
                Pose::new(params, v.grid.centre_in_ct()).world_from_ct(),
            )
        })
        .collect()
    }

    /// `a` and `b` render the same DRRs of `v` to `tolerance` of the peak, at the
    /// [`comparison_views`].
    pub fn assert_same_drrs(a: &dyn Renderer, b: &dyn Renderer, v: &Volume<f32>, tolerance: f32) {
        for (camera, pose) in comparison_views(v, 64, 48, 4.0) {
            let x = render(a, &camera, &pose, DrrValue::LineIntegral);
            let y = render(b, &camera, &pose, DrrValue::LineIntegral);
            let worst = x
                .data
                .iter()
                .zip(&y.data)
                .map(|(p, q)| (p - q).abs())
                .fold(0.0, f32::max);
            let peak = y.data.iter().cloned().fold(0.0, f32::max);
            assert!(peak > 1.0 && worst <= tolerance * peak, "{worst} of {peak}");
        }
    }
}

#[cfg(test)]
mod bounds_tests {
    use super::nonzero_bounds;
    use crate::grid::Grid3;
    use crate::volume::Volume;
    use nalgebra::Vector3;
    use rand::{Rng, SeedableRng};

    /// The row-by-row bounds are those of the definition, voxel by voxel, on random volumes
    /// of odd shapes from empty to dense (some with no non-zero voxel, some with one).
    #[test]
    fn nonzero_bounds_match_the_voxel_by_voxel_definition() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for case in 0..60 {
            let dims = [
                rng.gen_range(2..9),
                rng.gen_range(2..9),
                rng.gen_range(2..9),
            ];
            let grid = Grid3::centred(dims, Vector3::repeat(1.0)).unwrap();
            let density = [0.0, 0.01, 0.05, 0.3][case % 4];
            let data: Vec<f32> = (0..grid.len())
                .map(|_| {
                    if rng.gen_bool(density) {
                        rng.gen_range(-1.0..1.0)
                    } else {
                        0.0
                    }
                })
                .collect();
            let mut expected: Option<([usize; 3], [usize; 3])> = None;
            for k in 0..dims[2] {
                for j in 0..dims[1] {
                    for i in 0..dims[0] {
                        if data[i + dims[0] * (j + dims[1] * k)] != 0.0 {
                            let (lo, hi) = expected.get_or_insert(([i, j, k], [i, j, k]));
                            for (a, x) in [i, j, k].into_iter().enumerate() {
                                lo[a] = lo[a].min(x);
                                hi[a] = hi[a].max(x);
                            }
                        }
                    }
                }
            }
            let volume = Volume { grid, data };
            assert_eq!(
                nonzero_bounds(&volume),
                expected,
                "case {case}, dims {dims:?}"
            );
        }
    }
}
