//! Foxglove's well-known schemas that agvd publishes besides the camera image, field for field as
//! Foxglove defines them (proto3), so that Foxglove draws them: `foxglove.ImageAnnotations` (the
//! chosen floor–wall lines and the vanishing point over the camera), `foxglove.FrameTransform` (the
//! robot in the corridor) and `foxglove.Log` (agvd's log messages). Fields agvd never sets (the
//! annotations' metadata, the log's lineage) are left out of the descriptors; readers ignore them.

use prost::Message;
use prost_types::FileDescriptorProto;
use prost_types::field_descriptor_proto::{Label, Type};

use super::schema::{Schema, Timestamp, field, file, message, set, timestamp_file};

/// `foxglove.Point2`: image coordinates, pixels from the top-left corner.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Point2 {
    /// Right.
    #[prost(double, tag = "1")]
    pub x: f64,
    /// Down.
    #[prost(double, tag = "2")]
    pub y: f64,
}

/// `foxglove.Color`: RGBA in [0, 1].
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Color {
    /// Red.
    #[prost(double, tag = "1")]
    pub r: f64,
    /// Green.
    #[prost(double, tag = "2")]
    pub g: f64,
    /// Blue.
    #[prost(double, tag = "3")]
    pub b: f64,
    /// Alpha.
    #[prost(double, tag = "4")]
    pub a: f64,
}

/// `foxglove.CircleAnnotation`.
#[derive(Clone, PartialEq, Message)]
pub struct CircleAnnotation {
    /// The frame's capture time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Centre.
    #[prost(message, optional, tag = "2")]
    pub position: Option<Point2>,
    /// Diameter, px.
    #[prost(double, tag = "3")]
    pub diameter: f64,
    /// Line thickness, px.
    #[prost(double, tag = "4")]
    pub thickness: f64,
    /// Fill.
    #[prost(message, optional, tag = "5")]
    pub fill_color: Option<Color>,
    /// Outline.
    #[prost(message, optional, tag = "6")]
    pub outline_color: Option<Color>,
}

/// `foxglove.PointsAnnotation` type `LINE_LIST`: segments 0–1, 2–3, …
pub const LINE_LIST: i32 = 4;

/// `foxglove.PointsAnnotation`.
#[derive(Clone, PartialEq, Message)]
pub struct PointsAnnotation {
    /// The frame's capture time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// How the points are drawn ([`LINE_LIST`]).
    #[prost(int32, tag = "2")]
    pub r#type: i32,
    /// The points.
    #[prost(message, repeated, tag = "3")]
    pub points: Vec<Point2>,
    /// Line colour.
    #[prost(message, optional, tag = "4")]
    pub outline_color: Option<Color>,
    /// Thickness, px.
    #[prost(double, tag = "7")]
    pub thickness: f64,
}

/// `foxglove.TextAnnotation`.
#[derive(Clone, PartialEq, Message)]
pub struct TextAnnotation {
    /// The frame's capture time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Bottom-left of the text, px.
    #[prost(message, optional, tag = "2")]
    pub position: Option<Point2>,
    /// The text.
    #[prost(string, tag = "3")]
    pub text: String,
    /// Font size, px.
    #[prost(double, tag = "4")]
    pub font_size: f64,
    /// Text colour.
    #[prost(message, optional, tag = "5")]
    pub text_color: Option<Color>,
    /// Background colour.
    #[prost(message, optional, tag = "6")]
    pub background_color: Option<Color>,
}

/// `foxglove.ImageAnnotations`.
#[derive(Clone, PartialEq, Message)]
pub struct ImageAnnotations {
    /// Circles (the vanishing point).
    #[prost(message, repeated, tag = "1")]
    pub circles: Vec<CircleAnnotation>,
    /// Lines (the floor–wall lines).
    #[prost(message, repeated, tag = "2")]
    pub points: Vec<PointsAnnotation>,
    /// Texts (the frame's outcome).
    #[prost(message, repeated, tag = "3")]
    pub texts: Vec<TextAnnotation>,
}

/// `foxglove.Vector3`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Vector3 {
    /// x.
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y.
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z.
    #[prost(double, tag = "3")]
    pub z: f64,
}

/// `foxglove.Quaternion`.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct Quaternion {
    /// x.
    #[prost(double, tag = "1")]
    pub x: f64,
    /// y.
    #[prost(double, tag = "2")]
    pub y: f64,
    /// z.
    #[prost(double, tag = "3")]
    pub z: f64,
    /// w.
    #[prost(double, tag = "4")]
    pub w: f64,
}

impl Quaternion {
    /// A rotation by `yaw` rad about z.
    pub fn yaw(yaw: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw / 2.0).sin(),
            w: (yaw / 2.0).cos(),
        }
    }
}

/// `foxglove.FrameTransform`.
#[derive(Clone, PartialEq, Message)]
pub struct FrameTransform {
    /// Time of the pose.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// The parent frame (`corridor`).
    #[prost(string, tag = "2")]
    pub parent_frame_id: String,
    /// The child frame (`robot`, `robot_estimate`).
    #[prost(string, tag = "3")]
    pub child_frame_id: String,
    /// The child's origin in the parent, m.
    #[prost(message, optional, tag = "4")]
    pub translation: Option<Vector3>,
    /// The child's orientation in the parent.
    #[prost(message, optional, tag = "5")]
    pub rotation: Option<Quaternion>,
}

/// `foxglove.Log` levels.
pub mod level {
    /// DEBUG (and TRACE).
    pub const DEBUG: i32 = 1;
    /// INFO.
    pub const INFO: i32 = 2;
    /// WARNING.
    pub const WARNING: i32 = 3;
    /// ERROR.
    pub const ERROR: i32 = 4;
}

/// `foxglove.Log`.
#[derive(Clone, PartialEq, Message)]
pub struct Log {
    /// When it was logged (the run's clock).
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// Level ([`level`]).
    #[prost(int32, tag = "2")]
    pub level: i32,
    /// The message and its fields.
    #[prost(string, tag = "3")]
    pub message: String,
    /// The logging module and stage.
    #[prost(string, tag = "4")]
    pub name: String,
    /// Source file.
    #[prost(string, tag = "5")]
    pub file: String,
    /// Source line.
    #[prost(fixed32, tag = "6")]
    pub line: u32,
}

use Label::{Optional as O, Repeated as R};

/// `foxglove/<name>.proto`: one message `foxglove.<name>` with `fields`, importing `imports`.
pub(super) fn foxglove_file(
    name: &str,
    fields: Vec<prost_types::FieldDescriptorProto>,
    imports: &[&str],
) -> FileDescriptorProto {
    file(
        &format!("foxglove/{name}.proto"),
        "foxglove",
        "proto3",
        vec![message(name, fields)],
        imports.iter().map(|s| s.to_string()).collect(),
    )
}

/// A message of doubles only, numbered in order (`Point2`, `Vector3`, `Quaternion`, `Color`).
fn doubles(name: &str, names: &[&str]) -> FileDescriptorProto {
    let fields = names
        .iter()
        .zip(1..)
        .map(|(n, i)| field(n, i, Type::Double, O, None))
        .collect();
    foxglove_file(name, fields, &[])
}

fn point2() -> FileDescriptorProto {
    doubles("Point2", &["x", "y"])
}

/// `foxglove.Color`.
pub(super) fn color() -> FileDescriptorProto {
    doubles("Color", &["r", "g", "b", "a"])
}

/// `foxglove.Vector3`.
pub(super) fn vector3() -> FileDescriptorProto {
    doubles("Vector3", &["x", "y", "z"])
}

/// `foxglove.Quaternion`.
pub(super) fn quaternion() -> FileDescriptorProto {
    doubles("Quaternion", &["x", "y", "z", "w"])
}

/// The timestamp's type and file, as a message field and an import name them.
pub(super) const TS: &str = ".google.protobuf.Timestamp";
pub(super) const TS_FILE: &str = "google/protobuf/timestamp.proto";

/// The schema of `foxglove.ImageAnnotations` (with Circle-, Points- and TextAnnotation).
pub fn image_annotations() -> Schema {
    let m = |n: &str, i, ty: &str, l| field(n, i, Type::Message, l, Some(ty));
    let d = |n: &str, i| field(n, i, Type::Double, O, None);
    let circle = foxglove_file(
        "CircleAnnotation",
        vec![
            m("timestamp", 1, TS, O),
            m("position", 2, ".foxglove.Point2", O),
            d("diameter", 3),
            d("thickness", 4),
            m("fill_color", 5, ".foxglove.Color", O),
            m("outline_color", 6, ".foxglove.Color", O),
        ],
        &[TS_FILE, "foxglove/Point2.proto", "foxglove/Color.proto"],
    );
    let points = foxglove_file(
        "PointsAnnotation",
        vec![
            m("timestamp", 1, TS, O),
            field("type", 2, Type::Int32, O, None),
            m("points", 3, ".foxglove.Point2", R),
            m("outline_color", 4, ".foxglove.Color", O),
            m("outline_colors", 5, ".foxglove.Color", R),
            m("fill_color", 6, ".foxglove.Color", O),
            d("thickness", 7),
        ],
        &[TS_FILE, "foxglove/Point2.proto", "foxglove/Color.proto"],
    );
    let text = foxglove_file(
        "TextAnnotation",
        vec![
            m("timestamp", 1, TS, O),
            m("position", 2, ".foxglove.Point2", O),
            field("text", 3, Type::String, O, None),
            d("font_size", 4),
            m("text_color", 5, ".foxglove.Color", O),
            m("background_color", 6, ".foxglove.Color", O),
        ],
        &[TS_FILE, "foxglove/Point2.proto", "foxglove/Color.proto"],
    );
    let top = foxglove_file(
        "ImageAnnotations",
        vec![
            m("circles", 1, ".foxglove.CircleAnnotation", R),
            m("points", 2, ".foxglove.PointsAnnotation", R),
            m("texts", 3, ".foxglove.TextAnnotation", R),
        ],
        &[
            "foxglove/CircleAnnotation.proto",
            "foxglove/PointsAnnotation.proto",
            "foxglove/TextAnnotation.proto",
        ],
    );
    Schema {
        name: "foxglove.ImageAnnotations",
        data: set(vec![
            timestamp_file(),
            point2(),
            color(),
            circle,
            points,
            text,
            top,
        ]),
    }
}

/// The schema of `foxglove.FrameTransform`.
pub fn frame_transform() -> Schema {
    let m = |n: &str, i, ty: &str| field(n, i, Type::Message, O, Some(ty));
    let top = foxglove_file(
        "FrameTransform",
        vec![
            m("timestamp", 1, TS),
            field("parent_frame_id", 2, Type::String, O, None),
            field("child_frame_id", 3, Type::String, O, None),
            m("translation", 4, ".foxglove.Vector3"),
            m("rotation", 5, ".foxglove.Quaternion"),
        ],
        &[
            TS_FILE,
            "foxglove/Vector3.proto",
            "foxglove/Quaternion.proto",
        ],
    );
    Schema {
        name: "foxglove.FrameTransform",
        data: set(vec![timestamp_file(), vector3(), quaternion(), top]),
    }
}

/// The schema of `foxglove.Log` (the level as its enum's int32 values).
pub fn log() -> Schema {
    let top = foxglove_file(
        "Log",
        vec![
            field("timestamp", 1, Type::Message, O, Some(TS)),
            field("level", 2, Type::Int32, O, None),
            field("message", 3, Type::String, O, None),
            field("name", 4, Type::String, O, None),
            field("file", 5, Type::String, O, None),
            field("line", 6, Type::Fixed32, O, None),
        ],
        &[TS_FILE],
    );
    Schema {
        name: "foxglove.Log",
        data: set(vec![timestamp_file(), top]),
    }
}
