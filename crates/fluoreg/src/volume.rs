//! Voxel volumes and 2D images.

use crate::error::{Error, Result};
use crate::grid::Grid3;

/// A 3D volume: a [`Grid3`] and one value per voxel, `i` fastest.
///
/// For rendering, values are linear attenuation coefficients mu in 1/mm (see
/// [`crate::hu_to_mu`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Volume<T> {
    /// Where the voxels are.
    pub grid: Grid3,
    /// Voxel values, `grid.len()` of them, index `i + nx * (j + ny * k)`.
    pub data: Vec<T>,
}

impl<T: Copy> Volume<T> {
    /// A volume; fails when `data.len()` differs from the grid's voxel count.
    pub fn new(grid: Grid3, data: Vec<T>) -> Result<Self> {
        if data.len() != grid.len() {
            return Err(Error::SizeMismatch {
                what: "volume data (voxel count)".into(),
                expected: grid.len(),
                got: data.len(),
            });
        }
        Ok(Self { grid, data })
    }

    /// The value of voxel (i, j, k). Panics when out of range (programming error).
    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[self.grid.linear_index(i, j, k)]
    }
}

impl Volume<f32> {
    /// Fails with the first non-finite voxel's index, so that NaN never reaches a renderer.
    pub fn check_finite(&self) -> Result<()> {
        // Blocks of voxels tested without an early exit (so the test vectorises: the scan
        // with one was about a cycle per voxel, a few per cent of a CT registration), then the
        // first bad block searched for its first bad voxel.
        const BLOCK: usize = 4096;
        let any_bad = |block: &[f32]| block.iter().fold(false, |bad, v| bad | !v.is_finite());
        let first_bad = self.data.chunks(BLOCK).position(any_bad).and_then(|b| {
            let block = &self.data[b * BLOCK..];
            block
                .iter()
                .position(|v| !v.is_finite())
                .map(|n| b * BLOCK + n)
        });
        match first_bad {
            None => Ok(()),
            Some(n) => {
                let [nx, ny, _] = self.grid.dims;
                let (i, j, k) = (n % nx, (n / nx) % ny, n / (nx * ny));
                Err(Error::invalid(
                    format!("voxel ({i}, {j}, {k})"),
                    "a finite value",
                    self.data[n],
                ))
            }
        }
    }

    /// Whether some voxel attenuates (`mu > 0`): a volume of air alone (as HU all at or below
    /// the conversion's `min_hu`) projects to blank DRRs that nothing can be registered to.
    pub fn check_attenuates(&self) -> Result<()> {
        if self.data.iter().any(|&v| v > 0.0) {
            return Ok(());
        }
        Err(Error::invalid(
            "volume",
            "some voxel that attenuates (mu > 0; for HU, some voxel above min_hu)",
            "no voxel above 0",
        ))
    }
}

/// A 2D image, row-major: pixel `(u, v)` = column `u`, row `v` at `data[v * width + u]`.
///
/// Integer `(u, v)` are pixel centres, matching the camera convention of
/// [`crate::geometry::Camera`].
#[derive(Clone, Debug, PartialEq)]
pub struct Image2<T> {
    /// Number of columns.
    pub width: usize,
    /// Number of rows.
    pub height: usize,
    /// `width * height` values, row 0 first.
    pub data: Vec<T>,
}

impl<T: Copy> Image2<T> {
    /// An image; fails when `data.len() != width * height` or the image is empty.
    pub fn new(width: usize, height: usize, data: Vec<T>) -> Result<Self> {
        if width == 0 || height == 0 {
            return Err(Error::invalid(
                "image size",
                "at least 1 x 1 pixels",
                (width, height),
            ));
        }
        if data.len() != width * height {
            return Err(Error::SizeMismatch {
                what: "image data (pixel count)".into(),
                expected: width * height,
                got: data.len(),
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// An image with every pixel set to `value`.
    pub fn filled(width: usize, height: usize, value: T) -> Self {
        Self {
            width,
            height,
            data: vec![value; width * height],
        }
    }

    /// The pixel at column `u`, row `v`. Panics when out of range (programming error).
    pub fn get(&self, u: usize, v: usize) -> T {
        self.data[v * self.width + u]
    }

    /// The image of the same size with `f` applied to every pixel.
    pub fn map<U>(&self, f: impl FnMut(T) -> U) -> Image2<U> {
        Image2 {
            width: self.width,
            height: self.height,
            data: self.data.iter().copied().map(f).collect(),
        }
    }

    /// The image of the same size with `f` applied to every pixel and the same pixel of
    /// `other` (of this image's size: a programming error otherwise).
    pub fn zip_map<U: Copy, V>(
        &self,
        other: &Image2<U>,
        mut f: impl FnMut(T, U) -> V,
    ) -> Image2<V> {
        assert_eq!(self.data.len(), other.data.len(), "images of one size");
        Image2 {
            width: self.width,
            height: self.height,
            data: self
                .data
                .iter()
                .zip(&other.data)
                .map(|(&a, &b)| f(a, b))
                .collect(),
        }
    }
}

/// Convert Hounsfield units to a linear attenuation coefficient in 1/mm:
/// `mu = mu_water * (1 + HU / 1000)`, clamped at 0.
///
/// `mu_water` is water's attenuation (0.02 /mm is a typical diagnostic-energy value).
pub fn hu_to_mu(hu: f32, mu_water: f32) -> f32 {
    (mu_water * (1.0 + hu / 1000.0)).max(0.0)
}

/// A HU-to-attenuation mapping: `mu = mu_water (1 + HU / 1000)` for `HU > min_hu`, else 0,
/// clamped at 0 (mu in 1/mm).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct HuToMu {
    /// Water's attenuation, 1/mm.
    pub mu_water: f32,
    /// Values at or below this HU count as air (0); `None`: no threshold.
    pub min_hu: Option<f32>,
}

impl Default for HuToMu {
    /// fluoreg's default: `mu_water` 0.02 /mm, no threshold.
    fn default() -> Self {
        Self {
            mu_water: 0.02,
            min_hu: None,
        }
    }
}

crate::closed_choice! {
    /// What a volume file's values are (a closed choice).
    #[derive(Default)]
    #[non_exhaustive]
    pub enum VolumeValues as "values" {
        /// Hounsfield units, converted to mu with a [`HuToMu`]. The default.
        #[default]
        Hu = "hu",
        /// Attenuation coefficients already, 1/mm.
        Mu = "mu",
    }
}

impl VolumeValues {
    /// The volume as mu (1/mm): converted by `conversion` when it holds HU, as it is
    /// otherwise.
    pub fn to_mu(self, volume: Volume<f32>, conversion: &HuToMu) -> Volume<f32> {
        match self {
            VolumeValues::Hu => conversion.apply(&volume),
            VolumeValues::Mu => volume,
        }
    }
}

impl HuToMu {
    /// The mapping of `mu_water` (1/mm) and an optional air threshold `min_hu`, as given on a
    /// command line or in a case file, checked (see [`HuToMu::validate`]).
    pub fn new(mu_water: f64, min_hu: Option<f64>) -> Result<Self> {
        let conversion = Self {
            mu_water: mu_water as f32,
            min_hu: min_hu.map(|v| v as f32),
        };
        conversion.validate()?;
        Ok(conversion)
    }

    /// Fails unless `mu_water` is a finite attenuation > 0 and `min_hu` finite: checked
    /// before any volume is read.
    pub fn validate(&self) -> Result<()> {
        if !(self.mu_water.is_finite() && self.mu_water > 0.0) {
            return Err(Error::invalid(
                "mu_water",
                "a finite attenuation > 0 (1/mm)",
                self.mu_water,
            ));
        }
        if self.min_hu.is_some_and(|v| !v.is_finite()) {
            return Err(Error::invalid("min_hu", "a finite HU value", self.min_hu));
        }
        Ok(())
    }

    /// plastimatch's rule (`plastimatch drr`): `mu_water` 0.022 /mm, air at or below -800 HU.
    pub fn plastimatch() -> Self {
        Self {
            mu_water: 0.022,
            min_hu: Some(-800.0),
        }
    }

    /// The attenuation of one value.
    pub fn mu(&self, hu: f32) -> f32 {
        match self.min_hu {
            Some(t) if hu <= t => 0.0,
            _ => hu_to_mu(hu, self.mu_water),
        }
    }

    /// A volume of HU mapped to mu, on the same grid.
    pub fn apply(&self, hu: &Volume<f32>) -> Volume<f32> {
        Volume {
            grid: hu.grid.clone(),
            data: hu.data.iter().map(|&v| self.mu(v)).collect(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn sizes_are_checked() {
        let g = Grid3::centred([2, 3, 4], Vector3::new(1.0, 1.0, 1.0)).unwrap();
        assert!(Volume::new(g.clone(), vec![0.0f32; 24]).is_ok());
        let e = Volume::new(g, vec![0.0f32; 23]).unwrap_err();
        assert!(e.to_string().contains("expected 24, got 23"), "{e}");
        assert!(Image2::new(3, 2, vec![0u8; 6]).is_ok());
        assert!(Image2::new(3, 2, vec![0u8; 5]).is_err());
        assert!(Image2::<u8>::new(0, 2, vec![]).is_err());
    }

    #[test]
    fn non_finite_voxels_are_found() {
        let g = Grid3::centred([2, 2, 2], Vector3::new(1.0, 1.0, 1.0)).unwrap();
        let mut data = vec![0.0f32; 8];
        data[5] = f32::INFINITY;
        let e = Volume::new(g, data).unwrap().check_finite().unwrap_err();
        assert!(e.to_string().contains("voxel (1, 0, 1)"), "{e}");
        // Over several blocks of the scan: the first bad voxel is named, wherever it lies.
        let g = Grid3::centred([20, 20, 30], Vector3::new(1.0, 1.0, 1.0)).unwrap();
        let n = g.len();
        assert!(Volume::new(g.clone(), vec![1.0f32; n])
            .unwrap()
            .check_finite()
            .is_ok());
        for (bad, first) in [
            (vec![9000, 10000], 9000),
            (vec![4095, 4096], 4095),
            (vec![11999], 11999),
        ] {
            let mut data = vec![1.0f32; n];
            for &b in &bad {
                data[b] = f32::NAN;
            }
            let e = Volume::new(g.clone(), data)
                .unwrap()
                .check_finite()
                .unwrap_err();
            let (i, j, k) = (first % 20, first / 20 % 20, first / 400);
            assert!(
                e.to_string().contains(&format!("voxel ({i}, {j}, {k})")),
                "{e}"
            );
        }
    }

    #[test]
    fn hu_to_mu_matches_water_air_and_bone() {
        assert_eq!(hu_to_mu(0.0, 0.02), 0.02);
        assert_eq!(hu_to_mu(-1000.0, 0.02), 0.0);
        assert_eq!(hu_to_mu(-2048.0, 0.02), 0.0);
        assert!((hu_to_mu(1000.0, 0.02) - 0.04).abs() < 1e-7);
        let p = HuToMu::plastimatch();
        assert_eq!(p.mu(-800.0), 0.0);
        assert!((p.mu(-799.0) - 0.022 * 0.201).abs() < 1e-7);
        assert_eq!(HuToMu::default().mu(-900.0), hu_to_mu(-900.0, 0.02));
    }
}
