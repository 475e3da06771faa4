//! # fluoreg: intensity-based 2D/3D registration
//!
//! fluoreg finds the rigid pose of a CT volume for which simulated radiographs (DRRs) of it
//! match one or more calibrated X-ray images. Its signature optimiser is the Markov random
//! field method of Zikic et al. (SPIE Medical Imaging 2010), compared in the same framework
//! with the Nelder-Mead simplex.
//!
//! The flow: a [`Volume`] of attenuation coefficients (1/mm) in its CT frame, [`View`]s with a
//! [`Camera`] and a target image each, an initial [`Pose`] (`world_from_ct` from six
//! parameters), and [`register()`] with [`RegistrationOptions`]. Frames and units are stated
//! everywhere: mm and degrees at the boundary, `a_from_b` names for transforms.
//!
//! This crate does no file or terminal I/O; `fluoreg-io` reads and writes files and
//! `fluoreg-cli` is the command-line tool.
//!
//! ```
//! use fluoreg::{head_phantom, render, CArm, DrrValue, PhantomOptions, Pose, RayMarcher};
//!
//! // A small phantom (32^3 voxels of 6 mm) and an AP view of it.
//! let volume = head_phantom(&PhantomOptions { seed: 1, dims: [32; 3], voxel_mm: 6.0 })?;
//! let camera = CArm::reference(32, 32, 8.0).camera()?;
//! let pose = Pose::new([0.0; 6], volume.grid.centre_in_ct());
//! let renderer = RayMarcher::new(&volume, None)?;
//! let drr = render(&renderer, &camera, &pose.world_from_ct(), DrrValue::LineIntegral);
//! assert!(drr.get(16, 16) > 1.0); // through the head: about 170 mm of tissue at ~0.02 / mm
//! # Ok::<(), fluoreg::Error>(())
//! ```

pub mod choice;
pub mod confidence;
pub mod error;
pub mod eval;
pub mod geometry;
pub mod grid;
pub mod limits;
pub mod metric;
pub mod optim;
pub mod phantom;
pub mod pyramid;
pub mod register;
pub mod render;
pub mod roi;
pub mod simulate;
pub mod viz;
pub mod volume;
pub mod xray_mask;

pub use error::{Error, Result};
pub use geometry::{
    CArm, Camera, PatientOrientation, Placement, Pose, PoseParams, Positioner, REFERENCE_SDD_MM,
    REFERENCE_SID_MM,
};
pub use grid::Grid3;
pub use limits::{Limits, DEFAULT_LIMITS};
pub use metric::MetricChoice;
pub use phantom::{head_phantom, PhantomOptions};
pub use register::{
    register, OptimizerChoice, Progress, RegistrationObjective, RegistrationOptions,
    RegistrationResult, View,
};
pub use render::{render, render_batch, DrrValue, RayMarcher, Renderer, RendererChoice, Siddon};
pub use volume::{hu_to_mu, HuToMu, Image2, Volume, VolumeValues};
