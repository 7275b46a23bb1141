//! Vision: camera model, frame sources, Lucas–Kanade lateral flow and the perspective lines. A leaf
//! domain: it imports nothing of the simulator (the corridor scene and its renderer live in `sim`).
//!
//! The pieces, in pipeline order:
//! - [`image`]: [`GrayImage`], the frame buffer passed between threads, and [`Frame`] (a stamped image);
//!   `imagefile` checks image files (truncation, corruption, size) before OpenCV decodes them.
//! - [`camera`]: the pinhole camera on the robot ([`CameraParams`], [`CameraModel`], [`RobotPose`]), with
//!   optional Brown–Conrady lens distortion ([`Distortion`]); [`undistort`]: the [`Undistorter`] that
//!   turns a distorted frame into the pinhole frame the line and flow stages assume.
//! - [`source`]: the [`FrameSource`] trait (V4L2 camera, video file, image directory) and fault checks.
//! - [`flow`]: lateral optical flow in two symmetric windows and the flow-based rotation estimate ω_f.
//! - [`vanishing`]: the corridor's vanishing point by consensus of every segment in the frame.
//! - [`lines`]: the floor–wall perspective lines, vanishing point and the posture estimate (θ₂, x̃₂).
//! - [`params`]: [`VisionParams`], every parameter.
//! - [`mod@inspect`]: one-shot analysis of image files for `agvd inspect`; [`eval`]: the vanishing point
//!   against photographs with ground truth (`agvd eval-vp`).

pub mod camera;
pub mod error;
pub mod eval;
pub mod flow;
pub mod image;
mod imagefile;
pub mod inspect;
pub mod lines;
pub mod params;
pub mod resample;
pub mod segments;
pub mod source;
pub mod undistort;
pub mod vanishing;

pub use camera::{CameraModel, CameraParams, Distortion, RobotPose};
pub use error::VisionError;
pub use flow::{FlowEstimate, FlowParams, FlowStatus, FlowTracker, WindowFlow};
pub use image::{DEFAULT_MAX_IMAGE_PIXELS, Frame, GrayImage};
pub use inspect::{InspectReport, inspect};
pub use lines::{FloorLines, LineDetector, LineEstimate, LineMeasurement, LineParams, LineStatus};
pub use params::VisionParams;
pub use source::{FaultMonitor, FaultParams, FrameSource, ImageDir, V4l2Camera, VideoFile};
pub use undistort::Undistorter;
pub use vanishing::{VanishingParams, VanishingPointFinder, VanishingResult, VanishingStatus};
