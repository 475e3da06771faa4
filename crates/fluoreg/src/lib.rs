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

//! ## The API, by group
//!
//! Every module is private; what a user needs is re-exported here (and the evaluation and
//! experiment tools live in [`eval`]).
//!
//! - **Registration**: [`register()`], [`check_inputs`], [`check_view_names`], [`View`],
//!   [`deprecated_method_keys`] (with [`RENAMED_METHOD_KEYS`]),
//!   [`IntensityModel`], [`RegistrationOptions`] (with [`DEFAULT_COARSE_SLAB_VOXELS`]) and its closed choices ([`OptimizerChoice`],
//!   [`MetricChoice`], [`RendererChoice`], [`MrfSolverChoice`], [`MrfUpdateRule`],
//!   [`MrfSchedule`]), [`Progress`] with [`IterationRecord`], and the result
//!   [`RegistrationResult`] with [`LevelSummary`], [`Termination`], [`SearchReport`],
//!   [`Confidence`] and [`Verdict`]. The cost itself: [`RegistrationObjective`] (an
//!   [`Objective`]), [`SearchGuard`], [`PixelSample`], [`Metric`] and [`PreparedMetric`].
//! - **Registration without a start**: [`register_global`] over a [`SearchRegion`] (with its
//!   [`Orientation`] and [`region_angles`]), the baseline [`register_multistart`],
//!   [`check_global_inputs`], [`REGION_EDGE`], and what they report: [`GlobalReport`], [`CandidateReport`],
//!   [`GlobalMethod`], [`pose_distance_mm`]; [`Start`] and [`register_from`] (the one dispatch of every front end) with
//!   [`StartSearch`] naming the three ways to start.
//! - **Volumes and images**: [`Volume`], [`Grid3`], [`Image2`], [`Mask`], [`VolumeValues`],
//!   [`HuToMu`], [`hu_to_mu`], [`downsample_volume`], the built-in [`head_phantom`].
//! - **Geometry**: [`CArm`] (and the reference C-arm, [`CArm::reference`]), [`Camera`],
//!   [`Pose`], [`PoseParams`], [`Placement`], [`Positioner`], [`PatientOrientation`],
//!   [`rotation_from_angles_deg`], [`angles_deg_from_rotation`], [`centred_on_origin`].
//! - **Rendering**: [`render`], [`render_batch`], [`render_batch_into`],
//!   [`render_spans_into`], the [`Renderer`] trait with [`RayMarcher`] and [`Siddon`],
//!   [`ViewRays`], [`RowSpan`], [`DrrValue`], [`DEFAULT_SLAB_VOXELS`].
//! - **Masks and regions**: [`Shutter`], [`shutter_mask`], [`find_exclusions`] with
//!   [`Exclusions`], [`RegionOfInterest`].
//! - **Realistic X-rays**: [`XraySimulator`], [`XraySettings`], [`SimulatedXray`],
//!   [`DisplayLut`].
//! - **Pictures**: [`edge_overlay`], [`quantile_window`], [`window_to_u8`].
//! - **Errors and limits**: [`Error`], [`Result`], [`Limits`], [`DEFAULT_LIMITS`],
//!   [`Checked`], [`check_spacing`], [`PLAUSIBLE_SPACING_MM`], [`reserve`].
//! - **The measures one by one**: [`metrics`] (each with its formula and source).
//! - **The MRF on its own**: [`mrf`] (models, solvers, one iteration, the staged schedule).
//! - [`closed_choice!`]: the declaration of a closed choice with one text form per variant,
//!   which fluoreg-io and the command line use for their own choices.

mod cancel;
mod choice;
mod confidence;
mod error;
pub mod eval;
mod geometry;
mod global;
mod grid;
mod limits;
mod metric;
mod optim;
mod phantom;
mod pyramid;
mod register;
mod render;
mod roi;
mod simulate;
mod track;
mod viz;
mod volume;
mod xray_mask;

/// The similarity measures one by one, each with its formula and source; [`MetricChoice`]
/// names and builds them.
pub mod metrics {
    pub use crate::metric::{
        bins_for_pixels, GradientDifference, GradientNcc, LocalNcc, MultiscaleNcc,
        MutualInformation, Ncc, PatternIntensity, Ssd,
    };
}

/// The MRF of Zikic et al. on its own: a pairwise model over the six parameters' labels, its
/// solvers (exact branch and bound, expansion moves, TRW-S, loopy BP, ICM) and one MRF
/// iteration of a registration ([`mrf::mrf_step`]), for studies of the method beside
/// [`register()`], which runs it level by level.
pub mod mrf {
    pub use crate::optim::mrf::{
        mrf_step, BeliefPropagation, ExactSolver, Expansion, Icm, MrfSolver, MrfStep, PairwiseMrf,
        Solution, StagedMrf, TrwS,
    };
}

pub use cancel::{check as check_cancelled, Cancel};
#[doc(hidden)]
pub use choice::one_of as __one_of;
pub use confidence::{Confidence, Verdict};
pub use error::{Error, Result};
pub use geometry::{
    angles_deg_from_rotation, centred_on_origin, check_pose_params, check_source_outside_ct,
    couch_correction, ct_coverage, rotation_from_angles_deg, CArm, Camera, CouchCorrection,
    PatientOrientation, PatientPosition, Placement, Pose, PoseParams, Positioner, MAX_ROTATION_DEG,
    REFERENCE_SDD_MM, REFERENCE_SID_MM,
};
pub use global::{
    check_global_inputs, pose_distance_mm, region_angles, register_from, register_global,
    register_multistart, CandidateReport, GlobalMethod, GlobalReport, Orientation, RegionAngles,
    SearchRegion, Start, StartSearch,
};
pub use grid::Grid3;
pub use limits::{
    check_spacing, reserve, Checked, Limits, DEFAULT_LIMITS, LIMIT_NAMES, PLAUSIBLE_SPACING_MM,
};
pub use metric::{Binning, Mask, Metric, MetricChoice, PreparedMetric};
pub use optim::mrf::{MrfOptions, MrfSchedule, MrfSolverChoice, MrfUpdateRule};
pub use optim::{IterationRecord, Objective, Termination};
pub use phantom::{head_phantom, PhantomOptions};
pub use pyramid::downsample_volume;
pub use register::{
    check_inputs, check_view_names, choose_intensity_model, deprecated_method_keys,
    detect_intensity_model, register, IntensityCues, IntensityDetection, IntensityModel,
    LevelSummary, OptimizerChoice, PixelSample, Progress, RegistrationObjective,
    RegistrationOptions, RegistrationResult, SearchGuard, SearchReport, View,
    DEFAULT_COARSE_SLAB_VOXELS, REGION_EDGE, RENAMED_METHOD_KEYS,
};
pub use render::{
    render, render_batch, render_batch_into, render_spans_into, DrrValue, RayMarcher, Renderer,
    RendererChoice, RowSpan, Siddon, ViewRays, DEFAULT_SLAB_VOXELS,
};
pub use roi::RegionOfInterest;
pub use simulate::{DisplayLut, SimulatedXray, XraySettings, XraySimulator};
pub use track::{
    BreathingMotion, FrameStatus, Prediction, SequenceMotion, TrackOptions, TrackedFrame, Tracker,
};
pub use viz::{edge_overlay, quantile_window, window_to_u8};
pub use volume::{hu_to_mu, HuToMu, Image2, Volume, VolumeValues};
pub use xray_mask::{find_exclusions, shutter_mask, Exclusions, Shutter};
