//! NIfTI-2 (540-byte header, 64-bit sizes, double-precision geometry), which the `nifti`
//! crate does not read: the header is parsed here.

use std::io::Read;
use std::path::Path;

use fluoreg::Volume;

use super::geometry::Geometry;
use super::volume_from;
use crate::bytes::Fields;
use crate::IoError;

/// The whole (decompressed) file when it is NIfTI-2, `None` for anything else (NIfTI-1 or not
/// NIfTI, left to the crate's reader and its errors).
pub(super) fn nifti2_bytes(path: &Path) -> Result<Option<Vec<u8>>, IoError> {
    let mut file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    let mut start = [0u8; 4];
    let n = file.read(&mut start).map_err(|e| IoError::io(path, e))?;
    let gz = n >= 2 && start[..2] == [0x1f, 0x8b];
    let mut bytes = Vec::new();
    let mut reader: Box<dyn Read> = if gz {
        Box::new(flate2::read::MultiGzDecoder::new(
            std::fs::File::open(path).map_err(|e| IoError::io(path, e))?,
        ))
    } else {
        Box::new(std::fs::File::open(path).map_err(|e| IoError::io(path, e))?)
    };
    let mut head = [0u8; 4];
    if reader.read_exact(&mut head).is_err() {
        return Ok(None);
    }
    if i32::from_le_bytes(head) != 540 && i32::from_be_bytes(head) != 540 {
        return Ok(None);
    }
    bytes.extend_from_slice(&head);
    bytes.resize(540, 0);
    reader.read_exact(&mut bytes[4..]).map_err(|e| {
        IoError::format(
            path,
            format!("NIfTI-2 header: unreadable ({e}; truncated?)"),
        )
    })?;
    // The sizes are checked against the limits before the data is read, and no more than
    // the header's data is inflated.
    let f = Fields {
        bytes: &bytes,
        big: i32::from_le_bytes(head) != 540,
    };
    let rank = f.i64(16).clamp(0, 7) as usize;
    let dims: Vec<usize> = (1..=rank)
        .map(|k| f.i64(16 + 8 * k).max(0) as usize)
        .collect();
    let element = (f.i16(14).max(0) as usize / 8).max(1);
    let data = crate::limits::volume_size(path, "dim", &dims, element)?;
    let offset = usize::try_from(f.i64(168).max(540)).unwrap_or(usize::MAX);
    let to_read = offset.saturating_add(data.bytes) - 540;
    let rest = crate::limits::read_at_most(reader, to_read, path, "NIfTI-2 data")?;
    bytes.extend_from_slice(&rest);
    Ok(Some(bytes))
}

/// Decodes the element at a byte offset of a NIfTI-2 file.
type Nifti2Decoder = fn(&Fields, usize) -> f64;

/// Bytes per element and decoder of a NIfTI-2 `datatype`.
fn nifti2_scalar(path: &Path, datatype: i16) -> Result<(usize, Nifti2Decoder), IoError> {
    Ok(match datatype {
        2 => (1, |f, at| f.bytes[at] as f64),
        256 => (1, |f, at| f.bytes[at] as i8 as f64),
        4 => (2, |f, at| f.i16(at) as f64),
        512 => (2, |f, at| f.u16(at) as f64),
        8 => (4, |f, at| f.i32(at) as f64),
        768 => (4, |f, at| f.u32(at) as f64),
        16 => (4, |f, at| f.f32(at) as f64),
        64 => (8, |f, at| f.f64(at)),
        other => {
            return Err(IoError::unsupported(
                path,
                format!("datatype: expected an integer or float scalar type (codes 2, 4, 8, 16, 64, 256, 512, 768), got {other}"),
            ))
        }
    })
}

/// A NIfTI-2 file (header at byte 0, data at `vox_offset`).
pub(super) fn read_nifti2(path: &Path, b: &[u8]) -> Result<Volume<f32>, IoError> {
    if b.len() < 540 {
        return Err(IoError::format(
            path,
            format!(
                "header: expected 540 bytes for NIfTI-2, the file has {}",
                b.len()
            ),
        ));
    }
    let big = i32::from_le_bytes(b[0..4].try_into().expect("4")) != 540;
    let f = Fields { bytes: b, big };
    let (i16_at, i64_at, f64_at) = (|at| f.i16(at), |at| f.i64(at), |at| f.f64(at));
    if &b[4..8] != b"n+2\0" {
        return Err(IoError::format(
            path,
            "magic: expected n+2 (single-file NIfTI-2); a detached .hdr/.img pair is not read",
        ));
    }
    let dim: Vec<i64> = (0..8).map(|k| i64_at(16 + 8 * k)).collect();
    let rank = dim[0];
    if !(3..=7).contains(&rank) || dim[4..=(rank as usize)].iter().any(|&d| d > 1) {
        return Err(IoError::format(
            path,
            format!(
                "dim: expected a 3D volume, got rank {rank} with sizes {:?}",
                &dim[1..]
            ),
        ));
    }
    if dim[1..4].iter().any(|&d| d < 1) {
        return Err(IoError::format(
            path,
            format!("dim: expected sizes >= 1, got {:?}", &dim[1..4]),
        ));
    }
    let dims = [dim[1] as usize, dim[2] as usize, dim[3] as usize];
    let datatype = i16_at(12);
    let (size, decode) = nifti2_scalar(path, datatype)?;
    let offset = i64_at(168);
    let count = crate::limits::volume_size(path, "dim", &dims, size)?.count;
    let end = (offset.max(0) as usize).checked_add(count * size);
    let Some(end) = end.filter(|&e| offset >= 540 && e <= b.len()) else {
        return Err(IoError::format(
            path,
            format!(
                "vox_offset {offset}: expected {} data bytes from there, the file has {} in all (truncated?)",
                count * size,
                b.len()
            ),
        ));
    };
    let (slope, inter) = (f64_at(176), f64_at(184));
    if !(slope.is_finite() && inter.is_finite()) {
        return Err(IoError::format(
            path,
            format!("scl_slope/scl_inter: expected finite values, got {slope} / {inter}"),
        ));
    }
    let (slope, inter) = if slope != 0.0 {
        (slope, inter)
    } else {
        (1.0, 0.0)
    };
    let data: Vec<f32> = (offset as usize..end)
        .step_by(size)
        .map(|at| (slope * decode(&f, at) + inter) as f32)
        .collect();
    volume_from(path, dims, &Geometry::of_nifti2(&f), data)
}
