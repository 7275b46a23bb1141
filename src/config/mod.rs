//! The daemon's configuration: TOML sections, their defaults (the paper's and the robot's values),
//! loading with `--set` overrides, and one [`Config::validate`] that checks every range and relation.
//!
//! Every error names the file, the dotted key, the line and column where the TOML gives them, the bad
//! value and what is allowed. Unknown keys are errors everywhere (`deny_unknown_fields`).

mod error;
pub mod locate;
pub mod plausible;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml_edit::Document;

pub use error::{ConfigError, Origin};

use crate::check::{Checker, Violation};

/// The embedded default configuration: the simulated corridor mission (`config/sim.toml`).
pub const SIM_TOML: &str = include_str!("../../config/sim.toml");
/// The pseudo-path under which the embedded default is reported.
pub const EMBEDDED_NAME: &str = "<embedded config/sim.toml>";

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    /// The run: tick, seed, duration, estimate ages.
    pub run: RunConfig,
    /// Which controllers drive the robot, and its forward speed.
    pub control: ControlConfig,
    /// How agvd reaches the robot.
    pub link: LinkConfig,
    /// Where frames come from.
    pub camera: CameraConfig,
    /// Where telemetry goes.
    pub telemetry: TelemetryConfig,
    /// The robot: its sub-model (`auto`: as it names itself) and any conversion factor or limit that
    /// overrides the model's.
    pub robot: crate::p2os::robot::RobotConfig,
    /// The sonar posture estimate: corridor width, reading age, validity limits.
    pub sonar: crate::sonar::SonarParams,
    /// The vision pipeline: camera model (the paper's α, λ, γ, h, image size, principal point),
    /// perspective lines and optical flow.
    pub vision: crate::vision::VisionParams,
    /// Stage 1 fusion: variance damping λ, process noise, variance floors.
    pub fusion: crate::fusion::FusionParams,
    /// The controllers: identified dynamics (k, a, b), posture and flow gains and saturation
    /// constants, the odometry rate estimator, stage 2 command fusion, speed scaling and ω limits.
    pub controllers: crate::control::ControllerParams,
    /// The simulated world (link.kind = "sim"): corridor, start pose, sonar model, odometry noise.
    pub world: crate::sim::world::WorldConfig,
    /// The safety envelope: the command slew limits and the blind stop.
    pub safety: SafetyConfig,
    /// Simulation only: faults injected into the sonar ring, the camera and the serial link
    /// (default: none).
    pub faults: crate::sim::faults::FaultsConfig,
}

/// The safety envelope around the controllers' commands (`[safety]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// The commanded forward speed changes by at most this much per second when speeding up, mm/s²
    /// (the P2DX firmware's TransAccel: 300); in (0, 5000].
    pub trans_accel_mm_s2: f64,
    /// ... and when slowing down, mm/s² (TransDecel: 300); in (0, 5000]. A stop is never limited.
    pub trans_decel_mm_s2: f64,
    /// The commanded rotational velocity changes by at most this much per second when speeding up,
    /// deg/s² (RotAccel: 100); in (0, 2000].
    pub rot_accel_deg_s2: f64,
    /// ... and when slowing down, deg/s² (RotDecel: 100); in (0, 2000].
    pub rot_decel_deg_s2: f64,
    /// The longest time step the limiter allows for one change, ms (a command after a long gap moves
    /// no further than after this one); in [10, 2000]. Default 200 (one control tick).
    pub max_step_ms: u64,
    /// With every sensing source the mode uses absent (sonar, vision, flow), the robot is stopped
    /// at once (instead of coasting on the fused state's prediction) and drives on when one returns.
    pub blind_stop: bool,
    /// What a blind robot does after the stop: turn back toward the corridor by odometry, sweep, and
    /// give up (exit 1) after a while.
    pub recovery: crate::control::RecoveryParams,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            trans_accel_mm_s2: 300.0,
            trans_decel_mm_s2: 300.0,
            rot_accel_deg_s2: 100.0,
            rot_decel_deg_s2: 100.0,
            max_step_ms: 200,
            blind_stop: true,
            recovery: crate::control::RecoveryParams::default(),
        }
    }
}

impl SafetyConfig {
    /// Pushes a violation for every bad field, keys under `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within(
            &k("trans_accel_mm_s2"),
            self.trans_accel_mm_s2,
            1e-3,
            5000.0,
        );
        c.within(
            &k("trans_decel_mm_s2"),
            self.trans_decel_mm_s2,
            1e-3,
            5000.0,
        );
        c.within(&k("rot_accel_deg_s2"), self.rot_accel_deg_s2, 1e-3, 2000.0);
        c.within(&k("rot_decel_deg_s2"), self.rot_decel_deg_s2, 1e-3, 2000.0);
        c.within_u64(&k("max_step_ms"), self.max_step_ms, 10, 2000);
        self.recovery.check(&k("recovery"), c);
    }
}

/// The run's timing and reproducibility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunConfig {
    /// The control tick, in milliseconds (the paper: 200). In [10, 2000].
    pub tick_ms: u64,
    /// An estimate older than this, in milliseconds, counts as absent. ≥ tick_ms, ≤ 10000.
    pub max_estimate_age_ms: u64,
    /// Stop after this many seconds (0: run until stopped). ≥ 0.
    pub duration_s: f64,
    /// Seed of every random process in simulation (noise, textures).
    pub seed: u64,
    /// Simulation only: run at real time instead of as fast as possible.
    pub realtime: bool,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            tick_ms: 200,
            max_estimate_age_ms: 600,
            duration_s: 0.0,
            seed: 1,
            realtime: false,
        }
    }
}

pub use crate::control::ControlMode;

/// The control section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// The controller set.
    pub mode: ControlMode,
    /// Forward speed v, m/s (the paper: 0.2). In (0, 1].
    pub forward_speed_m_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        ControlConfig {
            mode: ControlMode::Fused,
            forward_speed_m_s: 0.2,
        }
    }
}

/// The kind of robot link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum LinkKind {
    /// A serial port (the real robot).
    Serial,
    /// TCP (`host:port`), as MobileSim and AMRISim expose a simulated Pioneer on 8101.
    Tcp,
    /// The built-in simulated robot, in process.
    #[default]
    Sim,
}

/// How agvd reaches the robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkConfig {
    /// serial, tcp or sim.
    pub kind: LinkKind,
    /// Serial device path (kind = serial); must exist.
    pub serial_port: PathBuf,
    /// Serial baud rate: one of 9600, 19200, 38400, 57600, 115200 (P2DX default 9600).
    pub baud: u32,
    /// TCP address `host:port` (kind = tcp).
    pub tcp_address: String,
    /// At start, no robot completing the P2OS handshake within this many seconds is a failure: agvd
    /// exits 1 naming the port and what it heard. In [0.5, 600]. Default 10. (A link lost later is
    /// reconnected for as long as the run lasts.)
    pub connect_timeout_s: f64,
    /// The link's timing: sync timeouts and retries, keep-alive, loss detection, reconnect backoff.
    pub timing: crate::p2os::link::LinkParams,
}

impl Default for LinkConfig {
    fn default() -> Self {
        LinkConfig {
            kind: LinkKind::Sim,
            serial_port: PathBuf::from("/dev/ttyS0"),
            baud: 9600,
            tcp_address: "127.0.0.1:8101".to_string(),
            connect_timeout_s: 10.0,
            timing: crate::p2os::link::LinkParams::default(),
        }
    }
}

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum CameraSourceKind {
    /// A V4L2 camera (`device`).
    V4l2,
    /// A video file (`path`).
    Video,
    /// A directory of images, in name order (`path`): recorded fixtures.
    Images,
    /// The corridor renderer (simulation).
    #[default]
    Sim,
    /// No camera: sonar-only operation.
    None,
}

/// The camera section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CameraConfig {
    /// The frame source.
    pub source: CameraSourceKind,
    /// V4L2 device path (source = v4l2).
    pub device: PathBuf,
    /// Video file or image directory (source = video or images).
    pub path: PathBuf,
    /// Frames per second requested (the paper processes an image every 200 ms: 5). In (0, 60].
    pub fps: f64,
    /// When the camera cannot be opened at start, run on sonar alone instead of exiting with an error.
    pub allow_missing: bool,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            source: CameraSourceKind::Sim,
            device: PathBuf::from("/dev/video0"),
            path: PathBuf::new(),
            fps: 5.0,
            allow_missing: false,
        }
    }
}

/// Where telemetry goes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TelemetryConfig {
    /// CSV file written every tick. `--telemetry` overrides it.
    pub csv: PathBuf,
    /// After the run, write the paper-style figures (SVG) of the telemetry into this directory
    /// (empty: no figures). `--figures` overrides it.
    pub figures: PathBuf,
    /// The figures' size and scales.
    pub plot: crate::telemetry::PlotParams,
}

impl Default for TelemetryConfig {
    fn default() -> Self {
        TelemetryConfig {
            csv: PathBuf::from("agvd-telemetry.csv"),
            figures: PathBuf::new(),
            plot: crate::telemetry::PlotParams::default(),
        }
    }
}

impl Config {
    /// Checks every range and relation; returns every violation found, not only the first.
    pub fn violations(&self) -> Vec<Violation> {
        let mut c = Checker::default();
        let r = &self.run;
        c.within_u64("run.tick_ms", r.tick_ms, 10, 2000);
        c.check(
            r.max_estimate_age_ms >= r.tick_ms && r.max_estimate_age_ms <= 10_000,
            "run.max_estimate_age_ms",
            r.max_estimate_age_ms,
            &format!("must be within [run.tick_ms = {}, 10000]", r.tick_ms),
        );
        c.non_negative("run.duration_s", r.duration_s);
        c.within(
            "control.forward_speed_m_s",
            self.control.forward_speed_m_s,
            1e-3,
            1.0,
        );
        let l = &self.link;
        c.within("link.connect_timeout_s", l.connect_timeout_s, 0.5, 600.0);
        c.check(
            [9600, 19200, 38400, 57600, 115200].contains(&l.baud),
            "link.baud",
            l.baud,
            "must be one of 9600, 19200, 38400, 57600, 115200",
        );
        match l.kind {
            LinkKind::Serial => c.check(
                l.serial_port.exists(),
                "link.serial_port",
                format!("\"{}\"", l.serial_port.display()),
                "the serial device does not exist (is the robot's cable plugged in? see README: serial permissions)",
            ),
            LinkKind::Tcp => c.check(
                l.tcp_address.rsplit_once(':').is_some_and(|(h, p)| !h.is_empty() && p.parse::<u16>().is_ok()),
                "link.tcp_address",
                format!("\"{}\"", l.tcp_address),
                "must be host:port",
            ),
            LinkKind::Sim => {}
        }
        let cam = &self.camera;
        c.check(
            cam.fps.is_finite() && cam.fps > 0.0 && cam.fps <= 60.0,
            "camera.fps",
            cam.fps,
            "must be within (0, 60]",
        );
        match cam.source {
            CameraSourceKind::Video | CameraSourceKind::Images => c.check(
                cam.path.exists(),
                "camera.path",
                format!("\"{}\"", cam.path.display()),
                "the video file or image directory does not exist",
            ),
            CameraSourceKind::Sim => c.check(
                l.kind == LinkKind::Sim,
                "camera.source",
                "\"sim\"",
                "the rendered camera needs the simulated robot (link.kind = \"sim\")",
            ),
            CameraSourceKind::V4l2 | CameraSourceKind::None => {}
        }
        if cam.source == CameraSourceKind::None {
            c.check(
                matches!(self.control.mode, ControlMode::SonarPosture),
                "control.mode",
                format!("{:?}", self.control.mode),
                "without a camera (camera.source = \"none\") only \"sonar-posture\" can run",
            );
        }
        self.link.timing.check("link.timing", &mut c);
        c.check(
            !self.telemetry.csv.as_os_str().is_empty(),
            "telemetry.csv",
            "\"\"",
            "must name a file (the run always writes its telemetry)",
        );
        self.telemetry.plot.check("telemetry.plot", &mut c);
        self.robot.check("robot", &mut c);
        self.vision.check("vision", &mut c);
        self.fusion.check("fusion", &mut c);
        self.controllers.check("controllers", &mut c);
        self.sonar.check("sonar", &mut c);
        self.safety.check("safety", &mut c);
        self.faults.check("faults", &mut c);
        c.check(
            self.faults.is_empty() || l.kind == LinkKind::Sim,
            "faults",
            "(section)",
            "faults are injected only into the simulated robot (link.kind = \"sim\")",
        );
        plausible::check(self, &mut c);
        if l.kind == LinkKind::Sim {
            self.world.check("world", &mut c);
            c.check(
                (self.sonar.corridor_width_m - self.world.corridor.width_m).abs() < 1e-9,
                "sonar.corridor_width_m",
                self.sonar.corridor_width_m,
                &format!(
                    "must equal the simulated corridor's width (world.corridor.width_m = {})",
                    self.world.corridor.width_m
                ),
            );
        }
        c.violations
    }

    /// `Ok` when [`Config::violations`] finds nothing.
    pub fn validate(&self) -> Result<(), Vec<Violation>> {
        let v = self.violations();
        if v.is_empty() { Ok(()) } else { Err(v) }
    }

    /// True when the run uses the virtual clock: a simulated robot not asked to run at real time.
    pub fn uses_virtual_clock(&self) -> bool {
        self.link.kind == LinkKind::Sim && !self.run.realtime
    }

    /// The resolved configuration as TOML.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# cannot serialise the config: {e}\n"))
    }
}

/// Loads `path` (or the embedded default when `None`), applies `sets`, parses and validates.
/// Returns every error found; parse errors stop before validation.
pub fn load(path: Option<&Path>, sets: &[String]) -> Result<Config, Vec<ConfigError>> {
    let (name, text) = match path {
        None => (PathBuf::from(EMBEDDED_NAME), SIM_TOML.to_string()),
        Some(p) => match std::fs::read_to_string(p) {
            Ok(t) => (p.to_path_buf(), t),
            Err(e) => {
                return Err(vec![ConfigError::Read {
                    path: p.to_path_buf(),
                    reason: e.to_string(),
                }]);
            }
        },
    };
    from_text(&name, &text, sets)
}

/// Parses `text` (reported as `name`) with `KEY=VALUE` overrides, then validates.
pub fn from_text(name: &Path, text: &str, sets: &[String]) -> Result<Config, Vec<ConfigError>> {
    from_text_ignoring(name, text, sets, &[])
}

/// The keys whose rules depend on the machine (devices and files that must exist), not on the config:
/// a replay checks everything else.
pub const MACHINE_KEYS: &[&str] = &["link.serial_port", "camera.device", "camera.path"];

/// [`from_text`], but the rules of the keys in `ignore` are not checked.
pub fn from_text_ignoring(
    name: &Path,
    text: &str,
    sets: &[String],
    ignore: &[&str],
) -> Result<Config, Vec<ConfigError>> {
    let mut pairs = Vec::with_capacity(sets.len());
    for s in sets {
        match s.split_once('=') {
            Some((k, v)) if !k.trim().is_empty() => {
                pairs.push((k.trim().to_string(), v.trim().to_string()))
            }
            _ => {
                return Err(vec![ConfigError::BadOverride {
                    arg: s.clone(),
                    reason: locate::OverrideError::NotKeyValue,
                }]);
            }
        }
    }
    let file_origin = |line, column| Origin::File {
        path: name.to_path_buf(),
        line,
        column,
    };
    let orig = match Document::parse(text) {
        Ok(d) => d,
        Err(e) => {
            let (line, column) = e.span().map(|s| locate::line_col(text, s.start)).unzip();
            return Err(vec![ConfigError::Parse {
                origin: file_origin(line, column),
                key: None,
                message: e.message().to_string(),
            }]);
        }
    };
    let locate_key = |key: &str| -> Origin {
        if pairs
            .iter()
            .any(|(k, _)| k == key || key.starts_with(&format!("{k}.")))
        {
            return Origin::CommandLine;
        }
        let (line, column) = locate::span_of(&orig, key)
            .map(|s| locate::line_col(text, s.start))
            .unzip();
        file_origin(line, column)
    };
    let merged = locate::apply_overrides(text, &pairs).map_err(|reason| {
        vec![ConfigError::BadOverride {
            arg: sets.join(" "),
            reason,
        }]
    })?;
    let config: Config = match toml::from_str(&merged) {
        Ok(c) => c,
        Err(e) => {
            let merged_doc = Document::parse(merged.as_str()).ok();
            let key = e
                .span()
                .and_then(|s| merged_doc.as_ref().and_then(|d| locate::key_at(d, s.start)));
            let origin = match &key {
                Some(k) => match locate_key(k) {
                    Origin::File { line: None, .. } => {
                        let (line, column) =
                            e.span().map(|s| locate::line_col(&merged, s.start)).unzip();
                        file_origin(line, column)
                    }
                    o => o,
                },
                None => {
                    let (line, column) =
                        e.span().map(|s| locate::line_col(&merged, s.start)).unzip();
                    file_origin(line, column)
                }
            };
            return Err(vec![ConfigError::Parse {
                origin,
                key,
                message: e.message().to_string(),
            }]);
        }
    };
    let mut violations = config.violations();
    violations.retain(|v| !ignore.contains(&v.key.as_str()));
    if violations.is_empty() {
        return Ok(config);
    }
    Err(violations
        .into_iter()
        .map(|v| ConfigError::Invalid {
            origin: locate_key(&v.key),
            key: v.key,
            value: v.value,
            rule: v.rule,
        })
        .collect())
}
