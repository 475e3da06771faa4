//! Upper bounds on what a reader allocates, checked before any voxel or pixel buffer exists.
//!
//! A corrupt or hostile header can claim any size; every reader turns the sizes it read into
//! an element count and a byte count here, with overflow-safe arithmetic, before it reserves
//! memory, decompresses or decodes, and a compressed stream is inflated no further than the
//! size the header promised.

use std::io::Read;
use std::path::Path;

use crate::IoError;

/// The largest volume, image and decoded data a reader accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Voxels of a volume (all slices). Default 2^30 (4 GiB as 32-bit floats).
    pub max_voxels: u64,
    /// Pixels of a 2D image (all frames of a multi-frame file). Default 2^28 (16384^2).
    pub max_pixels: u64,
    /// Bytes of stored or decompressed voxel or pixel data. Default 8 GiB.
    pub max_bytes: u64,
}

impl Default for Limits {
    fn default() -> Self {
        DEFAULT_LIMITS
    }
}

/// The limits every reader applies.
pub const DEFAULT_LIMITS: Limits = Limits {
    max_voxels: 1 << 30,
    max_pixels: 1 << 28,
    max_bytes: 8 << 30,
};

/// What a checked size allows: the element count and the data's byte count.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Checked {
    /// Voxels or pixels.
    pub count: usize,
    /// `count * element_size`.
    pub bytes: usize,
}

impl Limits {
    /// The voxel count and byte count of a volume of `dims` elements of `element_size` bytes,
    /// or an error naming `field` when a size is 0, the product overflows or a limit is
    /// passed.
    pub fn volume(
        &self,
        path: &Path,
        field: &str,
        dims: &[usize],
        element_size: usize,
    ) -> Result<Checked, IoError> {
        self.check(path, field, dims, element_size, self.max_voxels, "voxels")
    }

    /// The same for a 2D image (the frames of a multi-frame file as a third size).
    pub fn image(
        &self,
        path: &Path,
        field: &str,
        dims: &[usize],
        element_size: usize,
    ) -> Result<Checked, IoError> {
        self.check(path, field, dims, element_size, self.max_pixels, "pixels")
    }

    fn check(
        &self,
        path: &Path,
        field: &str,
        dims: &[usize],
        element_size: usize,
        max_count: u64,
        unit: &str,
    ) -> Result<Checked, IoError> {
        if dims.contains(&0) {
            return Err(IoError::format(
                path,
                format!("{field}: expected sizes >= 1, got {dims:?}"),
            ));
        }
        let count = dims
            .iter()
            .try_fold(1u64, |acc, &d| acc.checked_mul(d as u64))
            .filter(|&c| c <= max_count);
        let Some(count) = count else {
            return Err(IoError::unsupported(
                path,
                format!("{field}: {dims:?} is more than the {max_count} {unit} fluoreg reads"),
            ));
        };
        let bytes = count
            .checked_mul(element_size as u64)
            .filter(|&b| b <= self.max_bytes);
        let Some(bytes) = bytes else {
            return Err(IoError::unsupported(
                path,
                format!(
                    "{field}: {dims:?} of {element_size}-byte elements is more than the {} bytes \
                     fluoreg reads",
                    self.max_bytes
                ),
            ));
        };
        // Both fit in u64 below limits that fit in usize on 64-bit targets; on 32-bit ones
        // the conversion refuses what cannot be addressed.
        match (usize::try_from(count), usize::try_from(bytes)) {
            (Ok(count), Ok(bytes)) => Ok(Checked { count, bytes }),
            _ => Err(IoError::unsupported(
                path,
                format!("{field}: {dims:?} is too large for this machine's address space"),
            )),
        }
    }
}

/// Read a decompressing stream to its end, refusing it as soon as it yields more than
/// `expected` bytes (the header's promise): a small file cannot inflate to gigabytes.
pub(crate) fn read_at_most(
    stream: impl Read,
    expected: usize,
    path: &Path,
    field: &str,
) -> Result<Vec<u8>, IoError> {
    // No reservation of `expected` up front: the buffer grows with what the stream really
    // holds, so a short stream behind a large header costs only its own size.
    let mut out = Vec::new();
    stream
        .take(expected as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|e| IoError::format(path, format!("{field}: unreadable stream: {e}")))?;
    if out.len() > expected {
        return Err(IoError::format(
            path,
            format!("{field}: the stream holds more than the {expected} bytes the header gives"),
        ));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_are_checked_without_overflow_and_named() {
        let p = Path::new("v.mha");
        let l = DEFAULT_LIMITS;
        assert_eq!(
            l.volume(p, "DimSize", &[512, 512, 100], 2).unwrap(),
            Checked {
                count: 512 * 512 * 100,
                bytes: 512 * 512 * 200
            }
        );
        let e = l
            .volume(p, "DimSize", &[2305843009213693952, 4, 4], 2)
            .unwrap_err();
        assert!(matches!(e, IoError::Unsupported { .. }), "{e}");
        assert!(e.to_string().contains("DimSize"), "{e}");
        let e = l.volume(p, "DimSize", &[1024, 1024, 1024], 16).unwrap_err();
        assert!(e.to_string().contains("bytes"), "{e}");
        let e = l.image(p, "DimSize", &[100000, 100000], 1).unwrap_err();
        assert!(e.to_string().contains("pixels"), "{e}");
        assert!(l.volume(p, "sizes", &[0, 3, 3], 1).is_err());
    }

    #[test]
    fn a_stream_longer_than_promised_is_refused() {
        let data = vec![7u8; 100];
        assert_eq!(
            read_at_most(&data[..], 100, Path::new("a"), "x").unwrap(),
            data
        );
        let e = read_at_most(&data[..], 99, Path::new("a"), "data").unwrap_err();
        assert!(e.to_string().contains("more than the 99 bytes"), "{e}");
    }
}
