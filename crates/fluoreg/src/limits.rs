//! Upper bounds on what fluoreg allocates or computes for one input, checked before the work.
//!
//! A corrupt header, a typo or a hostile file can ask for any size: a volume of 2^61 voxels,
//! a detector of 100,000^2 pixels, 10,001 MRF labels. Each is refused here, with overflow-safe
//! arithmetic and the field named, before any buffer exists, instead of aborting the process
//! when the allocation fails. The bounds are generous for clinical data and can be raised for
//! big data ([`Limits::set_current`]; the CLI's `--limit NAME=VALUE`).
//!
//! The limits are one process-wide setting, not a parameter of every function, because they
//! are a policy of the whole run (every reader, renderer and optimiser applies the same one)
//! and are reached through many entry points. Memory that is within the limits but not
//! available is a separate matter: the big buffers are reserved with [`try_vec`], which turns
//! an allocation failure into an error.

use std::sync::RwLock;

use crate::error::{Error, Result};

/// The largest inputs and settings fluoreg accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Voxels of a volume (all slices). Default 2^30 (4 GiB as 32-bit floats).
    pub max_voxels: u64,
    /// Pixels of a 2D image or detector (all frames of a multi-frame file). Default 2^28
    /// (16384^2).
    pub max_pixels: u64,
    /// Bytes of stored or decompressed voxel or pixel data. Default 8 GiB.
    pub max_bytes: u64,
    /// MRF labels per parameter. Default 31: the exact solver enumerates up to `labels^6`
    /// labelings (8.9e8 at 31) and an iteration renders `15 labels^2` DRRs (14,415 at 31).
    pub max_labels: u64,
    /// Registrations of one experiment (`--runs` times the optimisers). Default 10^6: a month
    /// of a two-core machine, and a work list that fits in memory many times over.
    pub max_runs: u64,
}

impl Default for Limits {
    fn default() -> Self {
        DEFAULT_LIMITS
    }
}

/// The limits in force unless [`Limits::set_current`] changes them.
pub const DEFAULT_LIMITS: Limits = Limits {
    max_voxels: 1 << 30,
    max_pixels: 1 << 28,
    max_bytes: 8 << 30,
    max_labels: 31,
    max_runs: 1_000_000,
};

static CURRENT: RwLock<Limits> = RwLock::new(DEFAULT_LIMITS);

/// What a checked size allows: the element count and the data's byte count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Checked {
    /// Voxels or pixels.
    pub count: usize,
    /// `count * element_size`.
    pub bytes: usize,
}

/// The names [`Limits::set`] accepts, with what each bounds.
pub const LIMIT_NAMES: [(&str, &str); 5] = [
    ("voxels", "voxels of a volume"),
    ("pixels", "pixels of an image or detector"),
    ("bytes", "bytes of stored or decompressed data"),
    ("labels", "MRF labels per parameter"),
    ("runs", "registrations of one experiment"),
];

impl Limits {
    /// The limits in force for this process.
    pub fn current() -> Limits {
        *CURRENT.read().unwrap_or_else(|e| e.into_inner())
    }

    /// Make `limits` the ones in force for this process (from now on, every thread).
    pub fn set_current(limits: Limits) {
        *CURRENT.write().unwrap_or_else(|e| e.into_inner()) = limits;
    }

    /// These limits with the one called `name` (see [`LIMIT_NAMES`]) set to `value`, or an
    /// error naming the known names.
    pub fn set(mut self, name: &str, value: u64) -> Result<Limits> {
        if value == 0 {
            return Err(Error::invalid(
                format!("limit {name}"),
                "a count >= 1",
                value,
            ));
        }
        match name {
            "voxels" => self.max_voxels = value,
            "pixels" => self.max_pixels = value,
            "bytes" => self.max_bytes = value,
            "labels" => self.max_labels = value,
            "runs" => self.max_runs = value,
            _ => {
                let names: Vec<&str> = LIMIT_NAMES.iter().map(|(n, _)| *n).collect();
                return Err(Error::invalid(
                    "limit",
                    format!("one of {}", names.join(", ")),
                    name,
                ));
            }
        }
        Ok(self)
    }

    /// The voxel and byte counts of a volume of `dims` elements of `element_size` bytes, or an
    /// error naming `field` when a size is 0, the product overflows or a limit is passed.
    pub fn volume(&self, field: &str, dims: &[usize], element_size: usize) -> Result<Checked> {
        self.check(field, dims, element_size, self.max_voxels, "voxels")
    }

    /// The same for a 2D image or detector (the frames of a multi-frame file as a third size).
    pub fn image(&self, field: &str, dims: &[usize], element_size: usize) -> Result<Checked> {
        self.check(field, dims, element_size, self.max_pixels, "pixels")
    }

    /// Refuses more MRF labels than [`Limits::max_labels`].
    pub fn labels(&self, field: &str, labels: usize) -> Result<()> {
        if labels as u64 > self.max_labels {
            return Err(Error::invalid(
                field,
                format!(
                    "at most {} labels per parameter (the limit `labels`)",
                    self.max_labels
                ),
                labels,
            ));
        }
        Ok(())
    }

    fn check(
        &self,
        field: &str,
        dims: &[usize],
        element_size: usize,
        max_count: u64,
        unit: &str,
    ) -> Result<Checked> {
        if dims.contains(&0) {
            return Err(Error::invalid(field, "sizes >= 1", dims));
        }
        let count = dims
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64))
            .filter(|&c| c <= max_count);
        let Some(count) = count else {
            return Err(Error::TooLarge {
                field: field.into(),
                message: format!(
                    "{dims:?} is more than the {max_count} {unit} fluoreg accepts (the limit \
                     `{unit}`)"
                ),
            });
        };
        let bytes = count
            .checked_mul(element_size as u64)
            .filter(|&b| b <= self.max_bytes);
        let Some(bytes) = bytes else {
            return Err(Error::TooLarge {
                field: field.into(),
                message: format!(
                    "{dims:?} of {element_size}-byte elements is more than the {} bytes \
                     fluoreg accepts (the limit `bytes`)",
                    self.max_bytes
                ),
            });
        };
        // Both fit in u64 below limits that fit in usize on 64-bit targets; on 32-bit ones
        // the conversion refuses what cannot be addressed.
        match (usize::try_from(count), usize::try_from(bytes)) {
            (Ok(count), Ok(bytes)) => Ok(Checked { count, bytes }),
            _ => Err(Error::TooLarge {
                field: field.into(),
                message: format!("{dims:?} is too large for this machine's address space"),
            }),
        }
    }
}

/// The voxel and detector pixel sizes fluoreg accepts from its inputs, mm: from a micron
/// (micro-CT) to 10 cm. Outside them a file's spacing is a unit mistake or damage (at 1e20 mm
/// the renderers' arithmetic loses every digit), so it is refused rather than rendered.
/// Pyramid levels may go coarser; only inputs are checked.
pub const PLAUSIBLE_SPACING_MM: std::ops::RangeInclusive<f64> = 1e-3..=100.0;

/// Refuses an input voxel or pixel size outside [`PLAUSIBLE_SPACING_MM`], naming `field`.
pub fn check_spacing(field: &str, mm: f64) -> Result<()> {
    if !PLAUSIBLE_SPACING_MM.contains(&mm) {
        return Err(Error::invalid(
            field,
            format!(
                "a spacing from {} to {} mm",
                PLAUSIBLE_SPACING_MM.start(),
                PLAUSIBLE_SPACING_MM.end()
            ),
            mm,
        ));
    }
    Ok(())
}

/// A vector of `len` copies of `value`, or an error naming `what` when the memory cannot be
/// had (where `vec![value; len]` would abort the process).
pub fn try_vec<T: Clone>(len: usize, value: T, what: &str) -> Result<Vec<T>> {
    let mut v = Vec::new();
    reserve(&mut v, len, what)?;
    v.resize(len, value);
    Ok(v)
}

/// A copy of `v`, or an error naming `what` when the memory cannot be had.
pub fn try_copy<T: Clone>(v: &[T], what: &str) -> Result<Vec<T>> {
    let mut out = Vec::new();
    reserve(&mut out, v.len(), what)?;
    out.extend_from_slice(v);
    Ok(out)
}

/// Reserve room for `additional` more elements in `v`, or an error naming `what`.
pub fn reserve<T>(v: &mut Vec<T>, additional: usize, what: &str) -> Result<()> {
    v.try_reserve_exact(additional)
        .map_err(|_| Error::TooLarge {
            field: what.into(),
            message: format!(
                "not enough memory for {additional} elements ({:.2} GiB)",
                additional as f64 * std::mem::size_of::<T>() as f64 / (1u64 << 30) as f64
            ),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_checked_without_overflow_and_named() {
        let l = DEFAULT_LIMITS;
        assert_eq!(
            l.volume("DimSize", &[512, 512, 100], 2).unwrap(),
            Checked {
                count: 512 * 512 * 100,
                bytes: 512 * 512 * 200
            }
        );
        let e = l
            .volume("DimSize", &[2305843009213693952, 4, 4], 2)
            .unwrap_err();
        assert!(matches!(e, Error::TooLarge { .. }), "{e}");
        assert!(e.to_string().contains("DimSize"), "{e}");
        let e = l.volume("DimSize", &[1024, 1024, 1024], 16).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
        let e = l.image("detector", &[100000, 100000], 1).unwrap_err();
        assert!(e.to_string().contains("pixels"), "{e}");
        assert!(l.volume("sizes", &[0, 3, 3], 1).is_err());
        assert!(l.labels("labels", 31).is_ok());
        assert!(l
            .labels("labels", 10001)
            .unwrap_err()
            .to_string()
            .contains("31"));
    }

    #[test]
    fn limits_are_set_by_name_and_unknown_names_listed() {
        let l = DEFAULT_LIMITS
            .set("voxels", 5)
            .unwrap()
            .set("labels", 99)
            .unwrap();
        assert_eq!((l.max_voxels, l.max_labels), (5, 99));
        assert!(l.volume("v", &[2, 2, 2], 4).is_err());
        let e = DEFAULT_LIMITS.set("voxel", 5).unwrap_err().to_string();
        assert!(e.contains("voxels, pixels, bytes, labels"), "{e}");
        assert!(DEFAULT_LIMITS.set("pixels", 0).is_err());
    }

    #[test]
    fn an_impossible_allocation_is_an_error_not_an_abort() {
        let e = try_vec(usize::MAX / 8, 0u64, "the test buffer").unwrap_err();
        assert!(e.to_string().contains("the test buffer"), "{e}");
        assert_eq!(try_vec(3, 1.5f32, "x").unwrap(), vec![1.5; 3]);
        assert_eq!(try_copy(&[1, 2, 3], "x").unwrap(), vec![1, 2, 3]);
    }
}
