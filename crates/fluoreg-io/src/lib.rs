//! # fluoreg-io: files in and out for fluoreg
//!
//! The only crate of the workspace that touches the file system. Every write goes to a
//! temporary file in the destination's folder, is flushed to disk, and is then renamed into
//! place, so a crash or a full disk never leaves a half-written output; errors name the file.
//!
//! ```
//! use fluoreg::Image2;
//! let dir = tempfile::tempdir()?;
//! let path = dir.path().join("ramp.png");
//! let image = Image2::new(4, 2, vec![0.0f32, 1.0, 2.0, 3.0, 3.0, 2.0, 1.0, 0.0])?;
//! fluoreg_io::write_preview_png(&path, &image)?;
//! assert!(path.exists());
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

mod atomic;
mod bytes;
pub mod case;
mod dicom;
mod dicom_lengths;
mod dicom_write;
pub mod experiment;
mod formats;
mod header;
mod limits;
mod mha;
mod nifti;
mod nrrd;
mod output_set;
mod png;
pub mod report;
pub mod sequence;
mod viewer;
pub mod xray_header;

pub use atomic::{atomic_write, resolved_path, same_file};
pub use dicom::{
    has_dicom_marker, read_dicom_cine, read_dicom_image, read_dicom_series, DicomImage,
    DicomSeriesInfo,
};
pub use dicom_write::{write_xray_cine, write_xray_dicom, XrayModality};
pub use fluoreg::{Checked, Limits, DEFAULT_LIMITS};
pub use formats::{
    read_image, read_volume, read_volume_and_position, volume_format, write_tiff_f32,
    write_tiff_pages, StatedIntensity, VolumeFormat, XrayImage, INTENSITY_KEYWORD,
};
pub use mha::{read_mha_image, read_mha_volume, write_mha_image, write_mha_rgb, write_mha_volume};
pub use nifti::{read_nifti, write_nifti};
pub use nrrd::read_nrrd;
pub use output_set::{manifest_name, Committed, ManifestFile, OutputSet, OutputsManifest};
pub use png::{write_apng_rgb, write_png16, write_png_gray, write_png_rgb, write_preview_png};
pub use viewer::{
    itk_transform_text, write_itk_transform, write_nrrd_detector_image, write_nrrd_detector_rgb,
    write_nrrd_volume, DetectorPlacement,
};

use std::path::{Path, PathBuf};

/// A file operation that failed, with the file it concerned.
#[derive(Debug, thiserror::Error)]
pub enum IoError {
    /// The operating system refused or failed.
    // `error` is deliberately not `#[source]`: the message already holds it, and a chain
    // printer (anyhow's `{:#}`) would print the OS's words twice.
    #[error("{}: {}", path.display(), describe_io(error))]
    Io {
        /// The file.
        path: PathBuf,
        /// What the OS said.
        error: std::io::Error,
    },
    /// The file's contents are not what its format requires (the message names the field).
    #[error("{}: {message}", path.display())]
    Format {
        /// The file.
        path: PathBuf,
        /// The field and what was expected.
        message: String,
    },
    /// The file is valid but uses a feature fluoreg does not read (a data type, an encoding,
    /// a dimension count), named in the message.
    #[error("{}: {message}", path.display())]
    Unsupported {
        /// The file.
        path: PathBuf,
        /// The feature and what fluoreg reads instead.
        message: String,
    },
    /// A file named by another one (a case file's volume, image or mask) could not be used.
    // Not a `#[source]` either, for the same reason as `Io`.
    #[error("{}: {context}: {error}", path.display())]
    Named {
        /// The naming file (the case file).
        path: PathBuf,
        /// Where in it the name is, e.g. `[[view]] 2 image`.
        context: String,
        /// What went wrong with the named file.
        error: Box<IoError>,
    },
    /// A set of outputs could not be written or moved into its folder (the message says what
    /// the folder holds now).
    #[error("{}: {message}", path.display())]
    Outputs {
        /// The output folder.
        path: PathBuf,
        /// What went wrong, and which files were replaced.
        message: String,
    },
    /// The data could not be encoded in the file's format.
    #[error("{}: {message}", path.display())]
    Encode {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
}

impl IoError {
    /// The one constructor of a format error: the file, then the field and what was expected.
    pub fn format(path: &Path, message: impl Into<String>) -> Self {
        IoError::Format {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    /// A feature of a valid file that fluoreg does not read.
    pub fn unsupported(path: &Path, message: impl Into<String>) -> Self {
        IoError::Unsupported {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }

    pub(crate) fn io(path: &Path, error: std::io::Error) -> Self {
        IoError::Io {
            path: path.to_path_buf(),
            error,
        }
    }
}

/// An I/O error in words: the OS's message, or for errors without one (a stream that ends
/// early, a corrupt compressed stream) what happened, instead of `Kind(UnexpectedEof)`.
pub(crate) fn describe_io(e: &std::io::Error) -> String {
    match e.kind() {
        std::io::ErrorKind::UnexpectedEof => "the file ends early (truncated?)".into(),
        std::io::ErrorKind::InvalidInput | std::io::ErrorKind::InvalidData => {
            format!("corrupt data ({e})")
        }
        _ => e.to_string(),
    }
}

/// Write a JSON value, pretty-printed, atomically.
pub fn write_json<T: serde::Serialize + ?Sized>(path: &Path, value: &T) -> Result<(), IoError> {
    atomic_write(path, |w| {
        serde_json::to_writer_pretty(&mut *w, value).map_err(std::io::Error::other)?;
        w.write_all(b"\n")
    })
}

use std::io::Write as _;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_is_written_whole_and_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("r.json");
        let v = serde_json::json!({"a": [1, 2, 3], "b": {"c": 1.5}});
        write_json(&path, &v).unwrap();
        let back: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert_eq!(back, v);
        // Nothing but the output is left in the folder.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn errors_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no-such-folder").join("r.json");
        let e = write_json(&path, &serde_json::json!(1)).unwrap_err();
        assert!(e.to_string().contains("no-such-folder"), "{e}");
    }
}
