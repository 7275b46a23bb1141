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

use crate::telemetry::{COLUMNS, ProtoKind, TelemetryRow};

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
pub struct Truth {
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
