//! Geometry: rigid poses, pinhole cameras, and rays.
//!
//! Every transform is named `a_from_b`: it maps coordinates in frame `b` to frame `a`.

pub mod camera;
pub mod couch;
pub mod placement;
pub mod pose;
pub mod positioner;
pub mod ray;
pub mod sight;

pub use camera::{CArm, Camera, REFERENCE_SDD_MM, REFERENCE_SID_MM};
pub use couch::{couch_correction, CouchCorrection, PatientPosition};
pub use placement::{centred_on_origin, Placement};
pub use pose::{
    angles_deg_from_rotation, check_pose_params, rotation_from_angles_deg, Pose, PoseParams,
    MAX_ROTATION_DEG,
};
pub use positioner::{PatientOrientation, Positioner};
pub use ray::clip_to_box;
pub use sight::{check_source_outside_ct, ct_coverage};
