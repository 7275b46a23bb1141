//! The recording format: one MCAP file per run (`--record FILE.mcap`) holding the run's raw inputs,
//! what it decided and how it was configured, readable by any MCAP tool (Foxglove, the `mcap` Python
//! package) and fed back by `agvd replay FILE.mcap`.
//!
//! This module owns the format: the channels ([`Topic`]), their protobuf schemas ([`schema`]), the
//! attachments and metadata ([`attachment`], [`METADATA_NAME`]), the writer ([`writer::Recorder`]),
//! the reader replay uses ([`reader::Recording`]) and the recovery of a cut file ([`recover()`]).
//!
//! | channel | schema | one message per | log time |
//! |---|---|---|---|
//! | `/agvd/robot/rx` | `agvd.RobotBytes` | read of the robot link (the bytes as read) | the read's return |
//! | `/agvd/robot/tx` | `agvd.RobotBytes` | write to the robot link (the bytes as written) | the write |
//! | `/agvd/camera/image` | `foxglove.CompressedImage` (PNG) | camera frame, sequence = frame number | delivery (publish time: capture) |
//! | `/agvd/sim/truth` | `agvd.Truth` | ground-truth sample (simulation) | its stamp |
//! | `/agvd/telemetry` | `agvd.Telemetry` | control tick, a field per CSV column | the tick |
//!
//! Attachments: `config.toml` (the resolved config, written first) and `telemetry.csv` (the run's
//! telemetry file, written last: a replay's CSV compares to it byte for byte). Metadata `agvd`:
//! `format` (this module's [`FORMAT_VERSION`]), the agvd version and the clock (`virtual`, `real`);
//! metadata `config` ([`CONFIG_METADATA_NAME`]): the resolved config again, one entry per key.
//! Every time is the run's clock in nanoseconds since the run started (virtual time in simulation).

pub mod foxglove;
pub mod log;
pub mod reader;
pub mod recover;
pub mod replay;
pub mod report;
pub mod scene;
pub mod schema;
pub mod tap;
pub mod ticks;
pub mod writer;

pub use reader::{ChunkError, FrameError, FrameStream, Recording, RecordingError};
pub use recover::{RecoverError, Recovered, recover};
pub use report::{RecordError, RecordingReport};
pub use writer::{Recorder, RecorderThread};

/// The name of the recording's metadata record.
pub const METADATA_NAME: &str = "agvd";

/// The name of the metadata record that holds the resolved config, one entry per key (dotted path
/// to its TOML value, `vision.camera.lambda_m` → `0.004`), so that a viewer lists it; the
/// [`attachment::CONFIG`] attachment holds the same config as one TOML file, which replay reads.
pub const CONFIG_METADATA_NAME: &str = "config";

/// The resolved config `toml_text` as [`CONFIG_METADATA_NAME`]'s entries: every leaf of the document
/// under its dotted path, its value as TOML writes it. Text that does not parse gives none.
pub fn config_metadata(toml_text: &str) -> std::collections::BTreeMap<String, String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut std::collections::BTreeMap<String, String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, v) in t {
                    let key = if prefix.is_empty() {
                        k.clone()
                    } else {
                        format!("{prefix}.{k}")
                    };
                    walk(&key, v, out);
                }
            }
            toml::Value::String(s) => {
                out.insert(prefix.to_string(), s.clone());
            }
            other => {
                out.insert(prefix.to_string(), other.to_string());
            }
        }
    }
    let mut out = std::collections::BTreeMap::new();
    if let Ok(doc) = toml_text.parse::<toml::Table>() {
        walk("", &toml::Value::Table(doc), &mut out);
    }
    out
}

/// The recording format's version, in the `agvd` metadata's `format` key.
pub const FORMAT_VERSION: &str = "1";

/// The attachments' names.
pub mod attachment {
    /// The recorded run's resolved config (TOML).
    pub const CONFIG: &str = "config.toml";
    /// The recorded run's telemetry CSV, as written.
    pub const TELEMETRY_CSV: &str = "telemetry.csv";
}

/// A channel of the recording.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Topic {
    /// The robot's bytes, as read.
    RobotRx = 0,
    /// The bytes written to the robot.
    RobotTx = 1,
    /// The camera frames.
    Camera = 2,
    /// The simulator's ground truth.
    Truth = 3,
    /// The per-tick telemetry.
    Telemetry = 4,
    /// The sonar stage's estimate at each tick.
    SonarEstimate = 5,
    /// The vision (lines) stage's estimate at each tick.
    VisionEstimate = 6,
    /// The optical-flow stage's estimate at each tick.
    FlowEstimate = 7,
    /// The fused estimate at each tick.
    FusedEstimate = 8,
    /// The commands at each tick.
    Command = 9,
    /// The sonar ranges of each SIP.
    SonarRanges = 10,
    /// The chosen lines and the vanishing point over each frame.
    Annotations = 11,
    /// The robot in the corridor.
    Transform = 12,
    /// agvd's log messages.
    Log = 13,
    /// The corridor's walls and the robot's body.
    Scene = 14,
}

impl Topic {
    /// Every channel, in the order the writer registers them.
    pub const ALL: [Topic; 15] = [
        Topic::RobotRx,
        Topic::RobotTx,
        Topic::Camera,
        Topic::Truth,
        Topic::Telemetry,
        Topic::SonarEstimate,
        Topic::VisionEstimate,
        Topic::FlowEstimate,
        Topic::FusedEstimate,
        Topic::Command,
        Topic::SonarRanges,
        Topic::Annotations,
        Topic::Transform,
        Topic::Log,
        Topic::Scene,
    ];

    /// The channel's topic name.
    pub fn name(self) -> &'static str {
        match self {
            Topic::RobotRx => "/agvd/robot/rx",
            Topic::RobotTx => "/agvd/robot/tx",
            Topic::Camera => "/agvd/camera/image",
            Topic::Truth => "/agvd/sim/truth",
            Topic::Telemetry => "/agvd/telemetry",
            Topic::SonarEstimate => "/agvd/estimate/sonar",
            Topic::VisionEstimate => "/agvd/estimate/vision",
            Topic::FlowEstimate => "/agvd/estimate/flow",
            Topic::FusedEstimate => "/agvd/estimate/fused",
            Topic::Command => "/agvd/command",
            Topic::SonarRanges => "/agvd/sonar/ranges",
            Topic::Annotations => "/agvd/camera/annotations",
            Topic::Transform => "/tf",
            Topic::Log => "/agvd/log",
            Topic::Scene => "/agvd/scene",
        }
    }

    /// The channel's schema.
    pub fn schema(self) -> schema::Schema {
        match self {
            Topic::RobotRx | Topic::RobotTx => schema::robot_bytes(),
            Topic::Camera => schema::compressed_image(),
            Topic::Truth => schema::truth(),
            Topic::Telemetry => schema::telemetry(),
            Topic::SonarEstimate
            | Topic::VisionEstimate
            | Topic::FlowEstimate
            | Topic::FusedEstimate => schema::estimate(),
            Topic::Command => schema::command(),
            Topic::SonarRanges => schema::sonar_ranges(),
            Topic::Annotations => foxglove::image_annotations(),
            Topic::Transform => foxglove::frame_transform(),
            Topic::Log => foxglove::log(),
            Topic::Scene => scene::scene_update(),
        }
    }

    /// The channel named `name`.
    pub fn from_name(name: &str) -> Option<Topic> {
        Topic::ALL.into_iter().find(|t| t.name() == name)
    }
}
