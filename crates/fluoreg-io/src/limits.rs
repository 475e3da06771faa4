//! The readers' side of [`fluoreg::limits`]: sizes read from a header are checked against the
//! limits in force before any voxel or pixel buffer exists, with the file named, and a
//! compressed stream is inflated no further than the size the header promised.

use std::io::Read;
use std::path::Path;

use fluoreg::{Checked, Limits};

use crate::IoError;

/// A limit's refusal as a reader's error: the file, then the field and the bound.
fn in_file(path: &Path, e: fluoreg::Error) -> IoError {
    match e {
        fluoreg::Error::TooLarge { .. } => IoError::unsupported(path, e.to_string()),
        e => IoError::format(path, e.to_string()),
    }
}

/// The voxel and byte counts of a volume of `dims` elements of `element_size` bytes read from
/// `path`, under the limits in force.
pub(crate) fn volume_size(
    path: &Path,
    field: &str,
    dims: &[usize],
    element_size: usize,
) -> Result<Checked, IoError> {
    Limits::current()
        .volume(field, dims, element_size)
        .map_err(|e| in_file(path, e))
}

/// The same for a 2D image (the frames of a multi-frame file as a third size).
pub(crate) fn image_size(
    path: &Path,
    field: &str,
    dims: &[usize],
    element_size: usize,
) -> Result<Checked, IoError> {
    Limits::current()
        .image(field, dims, element_size)
        .map_err(|e| in_file(path, e))
}

/// Reserve room for `additional` more elements of the data of `path`, or an error when the
/// memory cannot be had.
pub(crate) fn reserve<T>(
    path: &Path,
    v: &mut Vec<T>,
    additional: usize,
    what: &str,
) -> Result<(), IoError> {
    fluoreg::reserve(v, additional, what).map_err(|e| in_file(path, e))
}

/// The metadata of `path` when it is a regular file; an error naming what it is otherwise (a
/// FIFO or a device would block a reader or never end; a folder is not a file).
pub(crate) fn regular_file(path: &Path) -> Result<std::fs::Metadata, IoError> {
    let meta = std::fs::metadata(path).map_err(|e| IoError::io(path, e))?;
    if !meta.is_file() {
        let what = if meta.is_dir() {
            "a folder"
        } else {
            "a FIFO, device or socket"
        };
        return Err(IoError::format(
            path,
            format!("expected a file, found {what}"),
        ));
    }
    Ok(meta)
}

/// The bytes of the regular file `path` (not a folder, FIFO or device: those could hang or
/// never end), refused before reading when it holds more than the `bytes` limit allows or the
/// memory cannot be had.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, IoError> {
    let meta = regular_file(path)?;
    let max = Limits::current().max_bytes;
    if meta.len() > max.saturating_add(1 << 20) {
        return Err(IoError::unsupported(
            path,
            format!(
                "{} bytes is more than the {max} bytes fluoreg reads (the limit `bytes`)",
                meta.len()
            ),
        ));
    }
    let len = usize::try_from(meta.len())
        .map_err(|_| IoError::unsupported(path, "too large for this machine's address space"))?;
    let mut bytes = Vec::new();
    reserve(path, &mut bytes, len, "the file's bytes")?;
    let file = std::fs::File::open(path).map_err(|e| IoError::io(path, e))?;
    // At most what the metadata promised (plus one byte to see a file that grew meanwhile).
    file.take(len as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| IoError::io(path, e))?;
    Ok(bytes)
}

/// The largest text file fluoreg reads (a case file, an experiment's manifest): 16 MiB, far
/// above any real one, so that a wrong path to a big binary file is refused at once.
pub(crate) const MAX_TEXT_BYTES: u64 = 16 << 20;

/// The text of the regular file `path` (UTF-8, at most [`MAX_TEXT_BYTES`]).
pub(crate) fn read_text(path: &Path) -> Result<String, IoError> {
    let meta = regular_file(path)?;
    if meta.len() > MAX_TEXT_BYTES {
        return Err(IoError::format(
            path,
            format!(
                "expected a text file of at most {MAX_TEXT_BYTES} bytes, found {} bytes",
                meta.len()
            ),
        ));
    }
    String::from_utf8(read_file(path)?)
        .map_err(|e| IoError::format(path, format!("expected UTF-8 text: {e}")))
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
    // holds, so a short stream behind a large header costs only its own size. Growth is
    // fallible: memory that is not there is an error, not an abort.
    let mut out: Vec<u8> = Vec::new();
    let mut stream = stream.take(expected as u64 + 1);
    let mut chunk = vec![0u8; 1 << 16];
    loop {
        let n = match stream.read(&mut chunk) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => {
                return Err(IoError::format(
                    path,
                    format!("{field}: unreadable stream: {}", crate::describe_io(&e)),
                ))
            }
        };
        if out.len() + n > out.capacity() {
            let grow = (out.capacity().max(n)).min(expected + 1 - out.len());
            reserve(path, &mut out, grow.max(n), field)?;
        }
        out.extend_from_slice(&chunk[..n]);
    }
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
    fn sizes_are_named_with_the_file() {
        let p = Path::new("v.mha");
        let e = volume_size(p, "DimSize", &[2305843009213693952, 4, 4], 2).unwrap_err();
        assert!(matches!(e, IoError::Unsupported { .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("v.mha") && e.contains("DimSize"), "{e}");
        let e = image_size(p, "DimSize", &[0, 3], 1).unwrap_err();
        assert!(matches!(e, IoError::Format { .. }), "{e}");
    }

    #[test]
    fn a_stream_longer_than_promised_is_refused() {
        let data: Vec<u8> = (0..200_000u32).map(|i| (i % 251) as u8).collect();
        assert_eq!(
            read_at_most(&data[..], data.len(), Path::new("a"), "x").unwrap(),
            data
        );
        let e = read_at_most(&data[..], 99, Path::new("a"), "data").unwrap_err();
        assert!(e.to_string().contains("more than the 99 bytes"), "{e}");
    }

    #[cfg(unix)]
    #[test]
    fn a_fifo_or_a_folder_is_refused_without_reading() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("v.mha");
        let made = std::process::Command::new("mkfifo").arg(&fifo).status();
        assert!(made.is_ok_and(|s| s.success()), "mkfifo");
        // Reading a FIFO with no writer would block for ever; this returns at once.
        let e = read_file(&fifo).unwrap_err().to_string();
        assert!(e.contains("v.mha") && e.contains("FIFO"), "{e}");
        let e = read_file(dir.path()).unwrap_err().to_string();
        assert!(e.contains("a folder"), "{e}");
    }
}
