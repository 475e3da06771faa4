//! What MetaImage and NRRD share: `key SEPARATOR value` text headers, the scalar types they
//! name, and the data section (raw or deflated, then decoded to `f32` and checked finite).

use std::collections::HashMap;
use std::path::Path;
use std::str::FromStr;

use crate::bytes::Fields;
use crate::limits::read_at_most;
use crate::IoError;
use fluoreg::Checked;

/// Decodes one element from its bytes, given the byte order (`true`: big endian).
pub(crate) type Decoder = fn(&[u8], bool) -> f32;

/// A stored scalar type: its size and its decoder.
#[derive(Clone, Copy)]
pub(crate) struct Scalar {
    /// Bytes per element.
    pub size: usize,
    /// Element to `f32`.
    pub decode: Decoder,
}

/// The scalar types: MetaImage's name, NRRD's names, and the type.
const SCALARS: &[(&str, &[&str], Scalar)] = &[
    (
        "MET_CHAR",
        &["signed char", "int8", "int8_t"],
        Scalar {
            size: 1,
            decode: |b, _| b[0] as i8 as f32,
        },
    ),
    (
        "MET_UCHAR",
        &["uchar", "unsigned char", "uint8", "uint8_t"],
        Scalar {
            size: 1,
            decode: |b, _| b[0] as f32,
        },
    ),
    (
        "MET_SHORT",
        &[
            "short",
            "short int",
            "signed short",
            "signed short int",
            "int16",
            "int16_t",
        ],
        Scalar {
            size: 2,
            decode: |b, big| Fields { bytes: b, big }.i16(0) as f32,
        },
    ),
    (
        "MET_USHORT",
        &[
            "ushort",
            "unsigned short",
            "unsigned short int",
            "uint16",
            "uint16_t",
        ],
        Scalar {
            size: 2,
            decode: |b, big| Fields { bytes: b, big }.u16(0) as f32,
        },
    ),
    (
        "MET_INT",
        &["int", "signed int", "int32", "int32_t"],
        Scalar {
            size: 4,
            decode: |b, big| Fields { bytes: b, big }.i32(0) as f32,
        },
    ),
    (
        "MET_UINT",
        &["uint", "unsigned int", "uint32", "uint32_t"],
        Scalar {
            size: 4,
            decode: |b, big| Fields { bytes: b, big }.u32(0) as f32,
        },
    ),
    (
        "MET_LONG_LONG",
        &[
            "longlong",
            "long long",
            "long long int",
            "signed long long",
            "int64",
            "int64_t",
        ],
        Scalar {
            size: 8,
            decode: |b, big| Fields { bytes: b, big }.i64(0) as f32,
        },
    ),
    (
        "MET_ULONG_LONG",
        &[
            "ulonglong",
            "unsigned long long",
            "unsigned long long int",
            "uint64",
            "uint64_t",
        ],
        Scalar {
            size: 8,
            decode: |b, big| Fields { bytes: b, big }.u64(0) as f32,
        },
    ),
    (
        "MET_FLOAT",
        &["float"],
        Scalar {
            size: 4,
            decode: |b, big| Fields { bytes: b, big }.f32(0),
        },
    ),
    (
        "MET_DOUBLE",
        &["double"],
        Scalar {
            size: 8,
            decode: |b, big| Fields { bytes: b, big }.f64(0) as f32,
        },
    ),
];

/// The scalar type of a MetaImage `ElementType`.
pub(crate) fn metaimage_scalar(name: &str) -> Option<Scalar> {
    SCALARS.iter().find(|(m, _, _)| *m == name).map(|s| s.2)
}

/// The scalar type of an NRRD `type`.
pub(crate) fn nrrd_scalar(name: &str) -> Option<Scalar> {
    SCALARS
        .iter()
        .find(|(_, n, _)| n.contains(&name))
        .map(|s| s.2)
}

/// The fields of a text header, by key.
pub(crate) struct Header<'a> {
    /// The file, for errors.
    pub path: &'a Path,
    /// Key to value, both trimmed.
    pub fields: HashMap<String, String>,
}

/// At most 60 characters of `s`, for messages.
pub(crate) fn truncate(s: &str) -> String {
    s.chars().take(60).collect()
}

impl<'a> Header<'a> {
    /// A field, or an error naming it as missing.
    pub fn get(&self, key: &str) -> Result<&str, IoError> {
        self.fields
            .get(key)
            .map(String::as_str)
            .ok_or_else(|| IoError::format(self.path, format!("{key}: missing from the header")))
    }

    /// A field, if present.
    pub fn opt(&self, key: &str) -> Option<&str> {
        self.fields.get(key).map(String::as_str)
    }

    /// `n` whitespace-separated numbers of a field, if present.
    pub fn numbers<T: FromStr>(&self, key: &str, n: usize) -> Result<Option<Vec<T>>, IoError> {
        let Some(text) = self.opt(key) else {
            return Ok(None);
        };
        let v: Vec<T> = text
            .split_whitespace()
            .map(|v| v.parse::<T>())
            .collect::<Result<_, _>>()
            .map_err(|_| {
                let message = format!("{key}: expected {n} numbers, got `{}`", truncate(text));
                IoError::format(self.path, message)
            })?;
        if v.len() != n {
            let message = format!("{key}: expected {n} numbers, got {}", v.len());
            return Err(IoError::format(self.path, message));
        }
        Ok(Some(v))
    }
}

/// The line of `bytes` that starts at `at` (without `\r\n`) and where the next one starts;
/// `None` at the end. Fails on a line that is not text.
pub(crate) fn next_line<'b>(
    path: &Path,
    bytes: &'b [u8],
    at: usize,
) -> Result<Option<(&'b str, usize)>, IoError> {
    if at >= bytes.len() {
        return Ok(None);
    }
    let end = bytes[at..]
        .iter()
        .position(|&b| b == b'\n')
        .map_or(bytes.len(), |p| at + p);
    let line = std::str::from_utf8(&bytes[at..end])
        .map_err(|_| IoError::format(path, "header: expected text lines"))?;
    Ok(Some((line.trim_end_matches('\r'), end + 1)))
}

/// How the data section is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Encoding {
    /// As is.
    Raw,
    /// A zlib stream (MetaImage's `CompressedData`).
    Zlib,
    /// One or more gzip members (NRRD's `gzip`).
    Gzip,
}

/// The data section decoded: `stored` (raw or deflated, `path` names its file) must hold
/// exactly `size.bytes` bytes of `scalar`; the values must be finite (`index` names the
/// element of a bad one).
pub(crate) fn decode_data(
    path: &Path,
    stored: &[u8],
    encoding: Encoding,
    size: Checked,
    scalar: Scalar,
    big: bool,
    index: impl Fn(usize) -> String,
) -> Result<Vec<f32>, IoError> {
    let inflated;
    let raw: &[u8] = match encoding {
        Encoding::Raw => stored,
        Encoding::Zlib => {
            let stream = flate2::read::ZlibDecoder::new(stored);
            inflated = read_at_most(stream, size.bytes, path, "CompressedData")?;
            &inflated
        }
        Encoding::Gzip => {
            let stream = flate2::read::MultiGzDecoder::new(stored);
            inflated = read_at_most(stream, size.bytes, path, "encoding gzip")?;
            &inflated
        }
    };
    if raw.len() != size.bytes {
        let message = format!(
            "{} elements of {} bytes: expected {} data bytes, found {}",
            size.count,
            scalar.size,
            size.bytes,
            raw.len()
        );
        return Err(IoError::format(path, message));
    }
    let mut data: Vec<f32> = Vec::new();
    crate::limits::reserve(path, &mut data, size.count, "the decoded data")?;
    data.extend(
        raw.chunks_exact(scalar.size)
            .map(|b| (scalar.decode)(b, big)),
    );
    if let Some(n) = data.iter().position(|v| !v.is_finite()) {
        let message = format!("{}: expected a finite value, got {}", index(n), data[n]);
        return Err(IoError::format(path, message));
    }
    Ok(data)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_formats_name_the_same_scalar_types() {
        for (meta, nrrd, s) in SCALARS {
            assert_eq!(metaimage_scalar(meta).unwrap().size, s.size);
            for name in *nrrd {
                let t = nrrd_scalar(name).unwrap();
                assert_eq!(t.size, s.size, "{name}");
                let bytes = vec![0u8; t.size];
                assert_eq!((t.decode)(&bytes, false), 0.0);
            }
        }
        let short = nrrd_scalar("short").unwrap();
        assert_eq!((short.decode)(&[0xff, 0xfe], false), -257.0);
        assert_eq!((short.decode)(&[0xff, 0xfe], true), -2.0);
        assert!(metaimage_scalar("MET_FLOAT_ARRAY").is_none() && nrrd_scalar("block").is_none());
    }
}
