//! Integration tests of the `fluoreg` binary: real runs, checked through their outputs, one
//! module per topic.

mod bench;
mod common;
mod demo;
mod dicom_geometry;
mod experiment;
mod hostile;
mod realistic;
mod register;
mod track;
mod user_files;
