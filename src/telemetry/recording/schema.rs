//! The recording's message schemas: protobuf, each described to readers by a `FileDescriptorSet` built
//! here (no `protoc` at build time), and the Rust types that encode and decode them.
//!
//! - `foxglove.CompressedImage` (with `google.protobuf.Timestamp`), the Foxglove well-known schema,
//!   field for field as Foxglove publishes it, so Foxglove's Image panel shows the camera;
//! - `agvd.RobotBytes`: the bytes of one read from or one write to the robot link;
//! - `agvd.Truth`: the simulator's ground truth;
//! - `agvd.Telemetry`: one control tick, one field per telemetry CSV column, named as the column and
//!   numbered in column order (proto2, so that an absent value, an empty CSV cell, is an absent field).

use prost::Message;
use prost_types::field_descriptor_proto::{Label, Type};
use prost_types::{DescriptorProto, FieldDescriptorProto, FileDescriptorProto, FileDescriptorSet};

use crate::pipeline::TelemetryRow;
use crate::pipeline::row::{COLUMNS, ProtoKind};

/// The schema and message encoding of every channel.
pub const ENCODING: &str = "protobuf";

/// A schema as MCAP and the Foxglove WebSocket protocol carry it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Schema {
    /// The fully qualified message name, e.g. `foxglove.RawImage`.
    pub name: &'static str,
    /// The serialized `FileDescriptorSet` that defines it (and what it depends on).
    pub data: Vec<u8>,
}

/// `google.protobuf.Timestamp`: seconds and nanoseconds (here of the run's clock, since its start).
#[derive(Clone, Copy, PartialEq, Eq, Message)]
pub struct Timestamp {
    /// Whole seconds.
    #[prost(int64, tag = "1")]
    pub seconds: i64,
    /// Nanoseconds within the second, in [0, 10⁹).
    #[prost(int32, tag = "2")]
    pub nanos: i32,
}

impl Timestamp {
    /// The timestamp of `ns` nanoseconds.
    pub fn from_nanos(ns: u64) -> Timestamp {
        Timestamp {
            seconds: i64::try_from(ns / 1_000_000_000).unwrap_or(i64::MAX),
            nanos: (ns % 1_000_000_000) as i32,
        }
    }
}

/// `foxglove.CompressedImage`: an encoded image. agvd writes its 8-bit grey frames as PNG, which is
/// lossless, so a replayed frame is the recorded one pixel for pixel.
#[derive(Clone, PartialEq, Message)]
pub struct CompressedImage {
    /// Capture time.
    #[prost(message, optional, tag = "1")]
    pub timestamp: Option<Timestamp>,
    /// The camera's frame of reference.
    #[prost(string, tag = "4")]
    pub frame_id: String,
    /// The encoded image.
    #[prost(bytes = "vec", tag = "2")]
    pub data: Vec<u8>,
    /// The encoding (`png`).
    #[prost(string, tag = "3")]
    pub format: String,
}

/// `agvd.RobotBytes`: the bytes of one read from, or one write to, the robot link (the message's log
/// time is the run clock's time of the read or write).
#[derive(Clone, PartialEq, Eq, Message)]
pub struct RobotBytes {
    /// The bytes, as read or written.
    #[prost(bytes = "vec", tag = "1")]
    pub data: Vec<u8>,
}

/// `agvd.Truth`: the simulator's ground truth at the message's log time.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct TruthMsg {
    /// True lateral offset x̃, m.
    #[prost(double, tag = "1")]
    pub lateral_m: f64,
    /// True heading θ, rad.
    #[prost(double, tag = "2")]
    pub heading_rad: f64,
    /// Distance along the corridor, m.
    #[prost(double, tag = "3")]
    pub along_m: f64,
}

pub(super) fn field(
    name: &str,
    number: i32,
    ty: Type,
    label: Label,
    type_name: Option<&str>,
) -> FieldDescriptorProto {
    FieldDescriptorProto {
        name: Some(name.to_string()),
        number: Some(number),
        label: Some(label as i32),
        r#type: Some(ty as i32),
        type_name: type_name.map(str::to_string),
        json_name: Some(name.to_string()),
        ..FieldDescriptorProto::default()
    }
}

pub(super) fn file(
    name: &str,
    package: &str,
    syntax: &str,
    messages: Vec<DescriptorProto>,
    dependency: Vec<String>,
) -> FileDescriptorProto {
    FileDescriptorProto {
        name: Some(name.to_string()),
        package: Some(package.to_string()),
        dependency,
        message_type: messages,
        syntax: Some(syntax.to_string()),
        ..FileDescriptorProto::default()
    }
}

pub(super) fn message(name: &str, fields: Vec<FieldDescriptorProto>) -> DescriptorProto {
    DescriptorProto {
        name: Some(name.to_string()),
        field: fields,
        ..DescriptorProto::default()
    }
}

pub(super) fn set(files: Vec<FileDescriptorProto>) -> Vec<u8> {
    FileDescriptorSet { file: files }.encode_to_vec()
}

/// `google/protobuf/timestamp.proto`, which the Foxglove schemas import.
pub(super) fn timestamp_file() -> FileDescriptorProto {
    use Label::Optional as O;
    file(
        "google/protobuf/timestamp.proto",
        "google.protobuf",
        "proto3",
        vec![message(
            "Timestamp",
            vec![
                field("seconds", 1, Type::Int64, O, None),
                field("nanos", 2, Type::Int32, O, None),
            ],
        )],
        vec![],
    )
}

/// The schema of `foxglove.CompressedImage`.
pub fn compressed_image() -> Schema {
    use Label::Optional as O;
    let image = file(
        "foxglove/CompressedImage.proto",
        "foxglove",
        "proto3",
        vec![message(
            "CompressedImage",
            vec![
                field(
                    "timestamp",
                    1,
                    Type::Message,
                    O,
                    Some(".google.protobuf.Timestamp"),
                ),
                field("frame_id", 4, Type::String, O, None),
                field("data", 2, Type::Bytes, O, None),
                field("format", 3, Type::String, O, None),
            ],
        )],
        vec!["google/protobuf/timestamp.proto".to_string()],
    );
    Schema {
        name: "foxglove.CompressedImage",
        data: set(vec![timestamp_file(), image]),
    }
}

/// The schema of `agvd.RobotBytes`.
pub fn robot_bytes() -> Schema {
    Schema {
        name: "agvd.RobotBytes",
        data: set(vec![file(
            "agvd/RobotBytes.proto",
            "agvd",
            "proto3",
            vec![message(
                "RobotBytes",
                vec![field("data", 1, Type::Bytes, Label::Optional, None)],
            )],
            vec![],
        )]),
    }
}

/// The schema of `agvd.Truth`.
pub fn truth() -> Schema {
    let f = |n, i| field(n, i, Type::Double, Label::Optional, None);
    Schema {
        name: "agvd.Truth",
        data: set(vec![file(
            "agvd/Truth.proto",
            "agvd",
            "proto3",
            vec![message(
                "Truth",
                vec![f("lateral_m", 1), f("heading_rad", 2), f("along_m", 3)],
            )],
            vec![],
        )]),
    }
}

/// The schema of `agvd.Telemetry`: field `i + 1` is CSV column `i`, of the same name.
pub fn telemetry() -> Schema {
    let fields = COLUMNS
        .iter()
        .zip(TelemetryRow::PROTO_KINDS)
        .enumerate()
        .map(|(i, (name, kind))| {
            let ty = match kind {
                ProtoKind::Double => Type::Double,
                ProtoKind::Uint64 => Type::Uint64,
                ProtoKind::Bool => Type::Bool,
            };
            field(name, i as i32 + 1, ty, Label::Optional, None)
        })
        .collect();
    Schema {
        name: "agvd.Telemetry",
        data: set(vec![file(
            "agvd/Telemetry.proto",
            "agvd",
            "proto2",
            vec![message("Telemetry", fields)],
            vec![],
        )]),
    }
}

/// `agvd.Estimate`: one stage's estimate as a control tick used it (absent fields: no valid value).
#[derive(Clone, Copy, PartialEq, Message)]
pub struct EstimateMsg {
    /// Lateral offset x̃, m.
    #[prost(double, optional, tag = "1")]
    pub lateral_m: Option<f64>,
    /// Heading θ, rad.
    #[prost(double, optional, tag = "2")]
    pub heading_rad: Option<f64>,
    /// Variance of x̃, m².
    #[prost(double, optional, tag = "3")]
    pub lateral_var_m2: Option<f64>,
    /// Variance of θ, rad².
    #[prost(double, optional, tag = "4")]
    pub heading_var_rad2: Option<f64>,
    /// Whether the estimate was fresh at the tick.
    #[prost(bool, optional, tag = "5")]
    pub fresh: Option<bool>,
    /// Its age at the tick, ms.
    #[prost(double, optional, tag = "6")]
    pub age_ms: Option<f64>,
    /// The camera's pitch from the vanishing point, rad (vision).
    #[prost(double, optional, tag = "7")]
    pub pitch_rad: Option<f64>,
    /// Flow in window 1, sensor m/s (flow).
    #[prost(double, optional, tag = "8")]
    pub flow_left_m_s: Option<f64>,
    /// Flow in window 2, sensor m/s (flow).
    #[prost(double, optional, tag = "9")]
    pub flow_right_m_s: Option<f64>,
}

/// `agvd.Command`: what a control tick decided and what the odometry measured.
#[derive(Clone, Copy, PartialEq, Message)]
pub struct CommandMsg {
    /// The flow controller's ω_R1, rad/s.
    #[prost(double, optional, tag = "1")]
    pub omega_flow_rad_s: Option<f64>,
    /// The posture controller's ω_R2, rad/s.
    #[prost(double, optional, tag = "2")]
    pub omega_posture_rad_s: Option<f64>,
    /// The flow controller's weight.
    #[prost(double, optional, tag = "3")]
    pub weight_flow: Option<f64>,
    /// The posture controller's weight.
    #[prost(double, optional, tag = "4")]
    pub weight_posture: Option<f64>,
    /// The fused ω sent, rad/s.
    #[prost(double, optional, tag = "5")]
    pub omega_cmd_rad_s: Option<f64>,
    /// The forward speed sent, m/s.
    #[prost(double, optional, tag = "6")]
    pub speed_cmd_m_s: Option<f64>,
    /// Measured ω, rad/s.
    #[prost(double, optional, tag = "7")]
    pub omega_meas_rad_s: Option<f64>,
    /// Measured forward speed, m/s.
    #[prost(double, optional, tag = "8")]
    pub speed_meas_m_s: Option<f64>,
    /// Saturated to the robot's limits.
    #[prost(bool, tag = "9")]
    pub saturated: bool,
    /// A stop was requested.
    #[prost(bool, tag = "10")]
    pub stop: bool,
    /// No sensing source was valid.
    #[prost(bool, tag = "11")]
    pub blind: bool,
    /// The blind recovery was turning.
    #[prost(bool, tag = "12")]
    pub recovering: bool,
}

/// `agvd.SonarRanges`: the 16 transducers' latest ranges when a SIP arrived.
#[derive(Clone, PartialEq, Message)]
pub struct SonarRanges {
    /// Range of transducer `i`, m; NaN: no echo, or no reading yet.
    #[prost(double, repeated, tag = "1")]
    pub range_m: Vec<f64>,
}

fn proto2_message(name: &'static str, fields: Vec<(&str, Type, Label)>) -> Schema {
    let fields = fields
        .into_iter()
        .enumerate()
        .map(|(i, (n, ty, label))| field(n, i as i32 + 1, ty, label, None))
        .collect();
    let short = name.trim_start_matches("agvd.");
    Schema {
        name,
        data: set(vec![file(
            &format!("agvd/{short}.proto"),
            "agvd",
            "proto2",
            vec![message(short, fields)],
            vec![],
        )]),
    }
}

/// The schema of `agvd.Estimate`.
pub fn estimate() -> Schema {
    use Label::Optional as O;
    use Type::{Bool, Double};
    proto2_message(
        "agvd.Estimate",
        vec![
            ("lateral_m", Double, O),
            ("heading_rad", Double, O),
            ("lateral_var_m2", Double, O),
            ("heading_var_rad2", Double, O),
            ("fresh", Bool, O),
            ("age_ms", Double, O),
            ("pitch_rad", Double, O),
            ("flow_left_m_s", Double, O),
            ("flow_right_m_s", Double, O),
        ],
    )
}

/// The schema of `agvd.Command`.
pub fn command() -> Schema {
    use Label::Optional as O;
    use Type::{Bool, Double};
    proto2_message(
        "agvd.Command",
        vec![
            ("omega_flow_rad_s", Double, O),
            ("omega_posture_rad_s", Double, O),
            ("weight_flow", Double, O),
            ("weight_posture", Double, O),
            ("omega_cmd_rad_s", Double, O),
            ("speed_cmd_m_s", Double, O),
            ("omega_meas_rad_s", Double, O),
            ("speed_meas_m_s", Double, O),
            ("saturated", Bool, O),
            ("stop", Bool, O),
            ("blind", Bool, O),
            ("recovering", Bool, O),
        ],
    )
}

/// The schema of `agvd.SonarRanges` (the ranges packed, as prost writes a repeated double).
pub fn sonar_ranges() -> Schema {
    let mut s = proto2_message(
        "agvd.SonarRanges",
        vec![("range_m", Type::Double, Label::Repeated)],
    );
    let mut set_ = FileDescriptorSet::decode(s.data.as_slice()).unwrap_or_default();
    if let Some(f) = set_
        .file
        .first_mut()
        .and_then(|f| f.message_type.first_mut())
        .and_then(|m| m.field.first_mut())
    {
        f.options = Some(prost_types::FieldOptions {
            packed: Some(true),
            ..Default::default()
        });
    }
    s.data = set_.encode_to_vec();
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn descriptors_decode_and_name_their_message() {
        for s in [compressed_image(), robot_bytes(), truth(), telemetry()] {
            let set = FileDescriptorSet::decode(s.data.as_slice()).unwrap();
            let last = set.file.last().unwrap();
            let full = format!("{}.{}", last.package(), last.message_type[0].name());
            assert_eq!(full, s.name);
        }
        let t = FileDescriptorSet::decode(telemetry().data.as_slice()).unwrap();
        let fields = &t.file[0].message_type[0].field;
        assert_eq!(fields.len(), COLUMNS.len());
        assert_eq!(fields[0].name(), "time_s");
        assert_eq!(fields[1].r#type(), Type::Uint64);
    }

    #[test]
    fn timestamps_split_seconds_and_nanos() {
        assert_eq!(
            Timestamp::from_nanos(3_250_000_001),
            Timestamp {
                seconds: 3,
                nanos: 250_000_001
            }
        );
    }
}
