//! The `[faults]` config section: the fault kinds, scheduled and random faults, and how the serial
//! stream and the sonar ring fail, with their validation.

use serde::{Deserialize, Serialize};

use crate::check::Checker;

/// What goes wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// Sonar firings return no echo (with probability `sonar.dropout_probability` each).
    SonarDropout,
    /// Transducer `sonar.stuck_transducer` keeps reporting the range it read when the fault began.
    SonarStuck,
    /// The camera delivers black frames.
    CameraBlack,
    /// The camera delivers the same image again and again.
    CameraFrozen,
    /// The camera sees a featureless grey field (a fogged lens), whatever the lighting.
    CameraPlain,
    /// The camera disappears (grabs and reopens fail) and comes back when the window ends.
    CameraGone,
    /// Bits of the serial stream flip at `link.bit_error_rate` per bit.
    LinkBitFlips,
    /// Random bytes are inserted into the serial stream (`link.garbage_probability` per transfer).
    LinkGarbage,
    /// Transfers lose their tail (`link.truncate_probability` per transfer).
    LinkTruncate,
    /// The link is cut: reads, writes and reopens fail; when the window ends the robot sees a fresh
    /// connection (as after a reset or a reconnected cable).
    LinkCut,
    /// The line goes silent: bytes vanish both ways without an error (loss found by the silence).
    LinkSilent,
}

impl FaultKind {
    /// Every kind, in a fixed order.
    pub const ALL: [FaultKind; 11] = [
        FaultKind::SonarDropout,
        FaultKind::SonarStuck,
        FaultKind::CameraBlack,
        FaultKind::CameraFrozen,
        FaultKind::CameraPlain,
        FaultKind::CameraGone,
        FaultKind::LinkBitFlips,
        FaultKind::LinkGarbage,
        FaultKind::LinkTruncate,
        FaultKind::LinkCut,
        FaultKind::LinkSilent,
    ];

    /// The kind's name as in the config.
    pub fn as_str(self) -> &'static str {
        match self {
            FaultKind::SonarDropout => "sonar-dropout",
            FaultKind::SonarStuck => "sonar-stuck",
            FaultKind::CameraBlack => "camera-black",
            FaultKind::CameraFrozen => "camera-frozen",
            FaultKind::CameraPlain => "camera-plain",
            FaultKind::CameraGone => "camera-gone",
            FaultKind::LinkBitFlips => "link-bit-flips",
            FaultKind::LinkGarbage => "link-garbage",
            FaultKind::LinkTruncate => "link-truncate",
            FaultKind::LinkCut => "link-cut",
            FaultKind::LinkSilent => "link-silent",
        }
    }

    pub(super) fn is_camera(self) -> bool {
        matches!(
            self,
            FaultKind::CameraBlack
                | FaultKind::CameraFrozen
                | FaultKind::CameraPlain
                | FaultKind::CameraGone
        )
    }

    pub(super) fn is_link(self) -> bool {
        matches!(
            self,
            FaultKind::LinkBitFlips
                | FaultKind::LinkGarbage
                | FaultKind::LinkTruncate
                | FaultKind::LinkCut
                | FaultKind::LinkSilent
        )
    }

    pub(super) fn is_sonar(self) -> bool {
        matches!(self, FaultKind::SonarDropout | FaultKind::SonarStuck)
    }
}

/// One scheduled fault.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledFault {
    /// What goes wrong.
    pub kind: FaultKind,
    /// When it starts, s after the run's start; ≥ 0.
    pub start_s: f64,
    /// How long it lasts, s; > 0.
    pub duration_s: f64,
}

/// Random faults (the soak): each listed kind starts as a Poisson process.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RandomFaults {
    /// Mean onsets per hour of robot time of each kind in `kinds`; in [0, 3600]. Default 0 (none).
    pub per_hour: f64,
    /// Mean duration of a random fault, s (exponentially distributed, at least 0.2 s); in (0, 600].
    /// Default 5.
    pub mean_duration_s: f64,
    /// The kinds drawn (empty: every kind).
    pub kinds: Vec<FaultKind>,
}

impl Default for RandomFaults {
    fn default() -> Self {
        RandomFaults {
            per_hour: 0.0,
            mean_duration_s: 5.0,
            kinds: Vec::new(),
        }
    }
}

/// Which way a link corruption acts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Direction {
    /// Both ways.
    #[default]
    Both,
    /// Commands from agvd to the robot only.
    ToRobot,
    /// SIPs from the robot to agvd only.
    FromRobot,
}

impl Direction {
    pub(super) fn to_robot(self) -> bool {
        self != Direction::FromRobot
    }
    pub(super) fn toward_agvd(self) -> bool {
        self != Direction::ToRobot
    }
}

/// How the serial stream is corrupted while a link fault is active.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkFaultParams {
    /// Which way bit flips, garbage and truncation act.
    pub direction: Direction,
    /// Probability that each bit flips (`link-bit-flips`); in [0, 0.1]. Default 1e-3.
    pub bit_error_rate: f64,
    /// Probability that a transfer (one read or write) gets garbage inserted (`link-garbage`); in
    /// [0, 1]. Default 0.2.
    pub garbage_probability: f64,
    /// Most garbage bytes inserted at once; in [1, 255]. Default 16.
    pub garbage_max_bytes: u32,
    /// Probability that a transfer loses its tail (`link-truncate`); in [0, 1]. Default 0.2.
    pub truncate_probability: f64,
}

impl Default for LinkFaultParams {
    fn default() -> Self {
        LinkFaultParams {
            direction: Direction::Both,
            bit_error_rate: 1e-3,
            garbage_probability: 0.2,
            garbage_max_bytes: 16,
            truncate_probability: 0.2,
        }
    }
}

/// How the sonar ring fails.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SonarFaultParams {
    /// Probability that a firing returns nothing during `sonar-dropout`; in [0, 1]. Default 1.
    pub dropout_probability: f64,
    /// The transducer that sticks during `sonar-stuck`, 0–15. Default 0 (front left, one of the
    /// lateral pair the posture estimate uses).
    pub stuck_transducer: u32,
}

impl Default for SonarFaultParams {
    fn default() -> Self {
        SonarFaultParams {
            dropout_probability: 1.0,
            stuck_transducer: 0,
        }
    }
}

/// The `[faults]` config section. The default injects nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct FaultsConfig {
    /// Faults at fixed times (`[[faults.scheduled]]`).
    pub scheduled: Vec<ScheduledFault>,
    /// Random faults.
    pub random: RandomFaults,
    /// Link corruption rates.
    pub link: LinkFaultParams,
    /// Sonar fault details.
    pub sonar: SonarFaultParams,
}

impl FaultsConfig {
    /// Pushes a violation for every bad field, keys under `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        for (i, f) in self.scheduled.iter().enumerate() {
            let k = format!("{prefix}.scheduled.{i}");
            c.check(
                f.start_s.is_finite() && f.start_s >= 0.0,
                &format!("{k}.start_s"),
                f.start_s,
                "must be ≥ 0",
            );
            c.positive(&format!("{k}.duration_s"), f.duration_s);
        }
        let r = &self.random;
        c.within(
            &format!("{prefix}.random.per_hour"),
            r.per_hour,
            0.0,
            3600.0,
        );
        c.check(
            r.mean_duration_s.is_finite() && r.mean_duration_s > 0.0 && r.mean_duration_s <= 600.0,
            &format!("{prefix}.random.mean_duration_s"),
            r.mean_duration_s,
            "must be within (0, 600]",
        );
        let l = &self.link;
        c.within(
            &format!("{prefix}.link.bit_error_rate"),
            l.bit_error_rate,
            0.0,
            0.1,
        );
        c.within(
            &format!("{prefix}.link.garbage_probability"),
            l.garbage_probability,
            0.0,
            1.0,
        );
        c.within_u64(
            &format!("{prefix}.link.garbage_max_bytes"),
            u64::from(l.garbage_max_bytes),
            1,
            255,
        );
        c.within(
            &format!("{prefix}.link.truncate_probability"),
            l.truncate_probability,
            0.0,
            1.0,
        );
        c.within(
            &format!("{prefix}.sonar.dropout_probability"),
            self.sonar.dropout_probability,
            0.0,
            1.0,
        );
        c.within_u64(
            &format!("{prefix}.sonar.stuck_transducer"),
            u64::from(self.sonar.stuck_transducer),
            0,
            15,
        );
    }

    /// True when the section injects nothing.
    pub fn is_empty(&self) -> bool {
        self.scheduled.is_empty() && self.random.per_hour == 0.0
    }
}
