//! Gaussian pyramids of images and volumes, coarse levels at half the resolution each.
//!
//! One level down: a separable Gaussian blur with sigma = 1 (fine) pixel, then the mean of
//! each 2 x 2 (x 2) block. Coarse sample `i` is centred on fine position `2i + 0.5`, matching
//! [`crate::geometry::Camera::downsampled`]; odd trailing samples are dropped.

use nalgebra::Vector3;
use rayon::prelude::*;

use crate::error::{Error, Result};
use crate::grid::Grid3;
use crate::volume::{Image2, Volume};

/// A normalised Gaussian kernel with radius `ceil(3 sigma)`.
fn gaussian_kernel(sigma: f64) -> Vec<f32> {
    let r = (3.0 * sigma).ceil() as isize;
    let k: Vec<f64> = (-r..=r)
        .map(|x| (-(x * x) as f64 / (2.0 * sigma * sigma)).exp())
        .collect();
    let s: f64 = k.iter().sum();
    k.iter().map(|v| (v / s) as f32).collect()
}

/// Convolve `n` samples at `data[offset + i * stride]` with `kernel`, clamping at the edges.
fn convolve_line(data: &[f32], n: usize, get: impl Fn(usize) -> usize, kernel: &[f32]) -> Vec<f32> {
    let r = kernel.len() as isize / 2;
    (0..n as isize)
        .map(|i| {
            kernel
                .iter()
                .enumerate()
                .map(|(k, w)| {
                    let j = (i + k as isize - r).clamp(0, n as isize - 1) as usize;
                    w * data[get(j)]
                })
                .sum()
        })
        .collect()
}

/// `src` (a volume of `dims`) convolved with `kernel` along `axis`, edges clamped, into `out`:
/// each output voxel is [`convolve_line`]'s sum, the same products added in the same order.
/// Along `i` a row is a line, summed tap by tap over the row with its edges repeated; along
/// `j` and `k` each output row is the kernel-weighted sum of whole input rows (contiguous, so
/// the loop runs over memory in order and vectorises), where walking each line through
/// memory with the stride of a row or a slice missed the cache at every voxel (most of a
/// chest-CT pyramid's time).
fn blur_volume_axis(src: &[f32], dims: [usize; 3], axis: usize, kernel: &[f32], out: &mut [f32]) {
    let [nx, ny, nz] = dims;
    let r = kernel.len() as isize / 2;
    // What `Sum` starts from (a sum of nothing), so that each voxel's sum is `convolve_line`'s.
    let start: f32 = std::iter::empty::<f32>().sum();
    if axis == 0 {
        // The row with its edge voxels repeated `r` times on either side: output `i` is the
        // sum over taps `t` of `kernel[t] * extended[i + t]`, taken for the whole row tap by
        // tap (each voxel's products in convolve_line's order, the row's voxels side by side
        // in vector registers, where a voxel's taps one after another wait on each add).
        let r = r as usize;
        out.par_chunks_mut(nx)
            .zip(src.par_chunks(nx))
            .for_each_init(
                || Vec::with_capacity(nx + 2 * r),
                |extended, (line, row)| {
                    extended.clear();
                    extended.extend(std::iter::repeat_n(row[0], r));
                    extended.extend_from_slice(row);
                    extended.extend(std::iter::repeat_n(row[nx - 1], r));
                    line.fill(start);
                    for (t, &w) in kernel.iter().enumerate() {
                        for (x, &v) in line.iter_mut().zip(&extended[t..]) {
                            *x += w * v;
                        }
                    }
                },
            );
        return;
    }
    let (n, along) = if axis == 1 { (ny, 1) } else { (nz, ny) };
    out.par_chunks_mut(nx).enumerate().for_each(|(row, line)| {
        let (j, k) = (row % ny, row / ny);
        let m = if axis == 1 { j } else { k } as isize;
        let first_row = row - (m as usize) * along;
        line.fill(start);
        for (t, &w) in kernel.iter().enumerate() {
            let mm = (m + t as isize - r).clamp(0, n as isize - 1) as usize;
            let from = &src[(first_row + mm * along) * nx..][..nx];
            for (x, &v) in line.iter_mut().zip(from) {
                *x += w * v;
            }
        }
    });
}

/// Gaussian blur of an image (edges clamped), sigma in pixels.
pub fn blur_image(image: &Image2<f32>, sigma: f64) -> Image2<f32> {
    let kernel = gaussian_kernel(sigma);
    let (w, h) = (image.width, image.height);
    let mut tmp = vec![0.0f32; w * h];
    tmp.par_chunks_mut(w).enumerate().for_each(|(y, row)| {
        row.copy_from_slice(&convolve_line(&image.data, w, |x| y * w + x, &kernel));
    });
    let mut cols = vec![0.0f32; w * h];
    cols.par_chunks_mut(h).enumerate().for_each(|(x, col)| {
        col.copy_from_slice(&convolve_line(&tmp, h, |y| y * w + x, &kernel));
    });
    let mut out = vec![0.0f32; w * h];
    for x in 0..w {
        for y in 0..h {
            out[y * w + x] = cols[x * h + y];
        }
    }
    Image2 {
        width: w,
        height: h,
        data: out,
    }
}

/// The next coarser image: blur, then 2 x 2 means.
pub fn downsample_image(image: &Image2<f32>) -> Image2<f32> {
    let b = blur_image(image, 1.0);
    let (w, h) = ((image.width / 2).max(1), (image.height / 2).max(1));
    let at = |x: usize, y: usize| b.data[y.min(b.height - 1) * b.width + x.min(b.width - 1)];
    let data = (0..w * h)
        .map(|n| {
            let (x, y) = (2 * (n % w), 2 * (n / w));
            0.25 * (at(x, y) + at(x + 1, y) + at(x, y + 1) + at(x + 1, y + 1))
        })
        .collect();
    Image2 {
        width: w,
        height: h,
        data,
    }
}

/// The next coarser mask: a coarse pixel is valid only if all four fine pixels it covers are.
pub fn downsample_mask(mask: &Image2<bool>) -> Image2<bool> {
    let (w, h) = ((mask.width / 2).max(1), (mask.height / 2).max(1));
    let at =
        |x: usize, y: usize| mask.data[y.min(mask.height - 1) * mask.width + x.min(mask.width - 1)];
    let data = (0..w * h)
        .map(|n| {
            let (x, y) = (2 * (n % w), 2 * (n / w));
            at(x, y) && at(x + 1, y) && at(x, y + 1) && at(x + 1, y + 1)
        })
        .collect();
    Image2 {
        width: w,
        height: h,
        data,
    }
}

/// The next coarser volume: separable blur (sigma = 1 voxel per axis), then 2 x 2 x 2 means.
/// The grid doubles its spacing and keeps its direction; voxel 0's centre moves to the old
/// index (0.5, 0.5, 0.5). Fails when an axis would fall below 2 voxels.
pub fn downsample_volume(volume: &Volume<f32>) -> Result<Volume<f32>> {
    downsample_volume_axes(volume, [true; 3])
}

/// The volume halved along the axes `halve` names only (Gaussian blur of sigma 1 voxel along
/// each of them, then the mean of each 2-voxel block along them; the other axes are kept as
/// they are). With every axis named it is [`downsample_volume`], to the bit.
pub fn downsample_volume_axes(volume: &Volume<f32>, halve: [bool; 3]) -> Result<Volume<f32>> {
    let g = &volume.grid;
    let [nx, ny, nz] = g.dims;
    let factor = halve.map(|h| if h { 2 } else { 1 });
    let dims = [nx / factor[0], ny / factor[1], nz / factor[2]];
    if dims.iter().any(|&d| d < 2) {
        return Err(Error::invalid(
            "pyramid levels",
            "few enough levels that every axis keeps at least 2 voxels",
            g.dims,
        ));
    }
    let kernel = gaussian_kernel(1.0);
    // Volume-sized buffers are reserved fallibly: memory that is not there is an error.
    let mut data = crate::limits::try_copy(&volume.data, "a pyramid level's volume")?;
    // Blur along each halved axis in turn (a CT's pass takes a tenth of a second: each is
    // a point where cancelled work stops).
    for axis in (0..3).filter(|&a| halve[a]) {
        crate::cancel::check()?;
        let src = crate::limits::try_copy(&data, "a pyramid level's volume")?;
        blur_volume_axis(&src, g.dims, axis, &kernel, &mut data);
    }
    let at = |i: usize, j: usize, k: usize| data[i + nx * (j + ny * k)];
    // The block's corners in the isotropic order (k slowest), so that halving every axis
    // adds the same values in the same order as before.
    let corners: Vec<(usize, usize, usize)> = (0..factor[2])
        .flat_map(|dk| {
            (0..factor[1]).flat_map(move |dj| (0..factor[0]).map(move |di| (di, dj, dk)))
        })
        .collect();
    let weight = 1.0 / corners.len() as f32;
    let mut out =
        crate::limits::try_vec(dims.iter().product(), 0.0f32, "a pyramid level's volume")?;
    out.par_chunks_mut(dims[0] * dims[1])
        .enumerate()
        .for_each(|(k, slice)| {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let (a, b, c) = (factor[0] * i, factor[1] * j, factor[2] * k);
                    let mut s = 0.0;
                    for &(di, dj, dk) in &corners {
                        s += at(a + di, b + dj, c + dk);
                    }
                    slice[j * dims[0] + i] = s * weight;
                }
            }
        });
    let shift = Vector3::from(halve.map(|h| if h { 0.5 } else { 0.0 }));
    let origin = g.origin_mm + g.ct_from_index_linear() * shift;
    let spacing = g
        .spacing_mm
        .component_mul(&Vector3::from(factor.map(|f| f as f64)));
    let grid = Grid3::new(dims, spacing, origin, g.direction)?;
    Volume::new(grid, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn blur_keeps_constants_and_the_mean() {
        let img = Image2::filled(9, 7, 3.0f32);
        assert!(blur_image(&img, 1.5)
            .data
            .iter()
            .all(|v| (v - 3.0).abs() < 1e-5));
        let mut spike = Image2::filled(21, 21, 0.0f32);
        spike.data[10 * 21 + 10] = 1.0;
        let b = blur_image(&spike, 1.0);
        assert!((b.data.iter().sum::<f32>() - 1.0).abs() < 1e-5);
        assert!((b.get(10, 10) - b.get(10, 9)).abs() > 0.0 && b.get(11, 10) == b.get(9, 10));
    }

    /// The row-wise blur of a volume along each axis is, to the bit, every line convolved
    /// on its own with `convolve_line` (the definition, and the code before), on random
    /// volumes of odd sizes, some shorter than the kernel along an axis.
    #[test]
    fn volume_blur_by_rows_is_the_blur_of_each_line() {
        let kernel = gaussian_kernel(1.0);
        let mut state = 7u64;
        for dims in [[5, 3, 2], [9, 7, 11], [2, 13, 4], [17, 2, 9]] {
            let len = dims.iter().product::<usize>();
            let src: Vec<f32> = (0..len)
                .map(|_| {
                    state = state.wrapping_mul(6364136223846793005).wrapping_add(1);
                    (state >> 40) as f32 / 1000.0
                })
                .collect();
            let [nx, ny, nz] = dims;
            for (axis, (n, stride)) in [(nx, 1), (ny, nx), (nz, nx * ny)].into_iter().enumerate() {
                let mut expected = src.clone();
                for start in (0..len).filter(|&i| (i / stride) % n == 0) {
                    let line = convolve_line(&src, n, |j| start + j * stride, &kernel);
                    for (j, v) in line.into_iter().enumerate() {
                        expected[start + j * stride] = v;
                    }
                }
                let mut got = vec![f32::NAN; len];
                blur_volume_axis(&src, dims, axis, &kernel, &mut got);
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&got), bits(&expected), "dims {dims:?}, axis {axis}");
            }
        }
    }

    #[test]
    fn downsampling_halves_sizes_and_places_the_grid() {
        let g = Grid3::centred([8, 6, 5], Vector3::new(1.0, 2.0, 3.0)).unwrap();
        let v = Volume::new(g.clone(), vec![2.0f32; g.len()]).unwrap();
        let d = downsample_volume(&v).unwrap();
        assert_eq!(d.grid.dims, [4, 3, 2]);
        assert_eq!(d.grid.spacing_mm, Vector3::new(2.0, 4.0, 6.0));
        assert!(d.data.iter().all(|x| (x - 2.0).abs() < 1e-5));
        // Coarse voxel 0 is centred between fine voxels 0 and 1.
        let expected = g.point_from_index(&Vector3::repeat(0.5));
        assert!((d.grid.point_from_index(&Vector3::zeros()) - expected).norm() < 1e-12);
        let small = Volume::new(
            Grid3::centred([3, 3, 3], Vector3::repeat(1.0)).unwrap(),
            vec![0.0; 27],
        )
        .unwrap();
        assert!(downsample_volume(&small).is_err());
        let img = downsample_image(&Image2::filled(9, 6, 1.0f32));
        assert_eq!((img.width, img.height), (4, 3));
        let mut mask = Image2::filled(4, 4, true);
        mask.data[5] = false; // (1, 1)
        let m = downsample_mask(&mask);
        assert_eq!(m.data, vec![false, true, true, true]);
    }

    #[test]
    fn halving_some_axes_leaves_the_others_and_places_the_grid() {
        let g = Grid3::centred([6, 8, 4], Vector3::new(1.0, 0.5, 2.0)).unwrap();
        // A ramp along i, constant along j and k: halving j and k keeps every value.
        let data: Vec<f32> = (0..g.len()).map(|n| (n % 6) as f32).collect();
        let v = Volume::new(g.clone(), data).unwrap();
        let d = downsample_volume_axes(&v, [false, true, true]).unwrap();
        assert_eq!(d.grid.dims, [6, 4, 2]);
        assert_eq!(d.grid.spacing_mm, Vector3::new(1.0, 1.0, 4.0));
        for (n, x) in d.data.iter().enumerate() {
            assert!((x - (n % 6) as f32).abs() < 1e-5, "voxel {n}: {x}");
        }
        // Coarse voxel 0 lies on fine voxel 0's i and between fine voxels 0 and 1 along j, k.
        let expected = g.point_from_index(&Vector3::new(0.0, 0.5, 0.5));
        assert!((d.grid.point_from_index(&Vector3::zeros()) - expected).norm() < 1e-12);
    }
}
