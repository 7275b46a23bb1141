//! Fault injection for simulation: the `[faults]` config section, the run's fault plan (scheduled
//! windows for tests, random ones for the soak, all deterministic from `run.seed`), and the wrappers
//! that inject the faults at the hardware boundary without touching the stage logic: around the sonar
//! ring ([`SonarFaults`]), the camera ([`FaultyCamera`]) and the serial byte stream ([`FaultyTransport`]).
//!
//! Each wrapper counts what it did in the run's counters (`faults.*`), so a test or the soak can match
//! every drop the daemon reports against the faults that caused it.

use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

use rand::RngExt;
use rand_distr::Exp1;
use serde::{Deserialize, Serialize};

use crate::check::Checker;
use crate::clock::{Clock, Time};
use crate::p2os::transport::{Transport, TransportError};
use crate::pipeline::{Camera, CameraFault};
use crate::runtime::stats::Stats;
use crate::sim::random::{SimRng, seeded};
use crate::vision::{Frame, GrayImage};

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

    fn is_camera(self) -> bool {
        matches!(
            self,
            FaultKind::CameraBlack
                | FaultKind::CameraFrozen
                | FaultKind::CameraPlain
                | FaultKind::CameraGone
        )
    }

    fn is_link(self) -> bool {
        matches!(
            self,
            FaultKind::LinkBitFlips
                | FaultKind::LinkGarbage
                | FaultKind::LinkTruncate
                | FaultKind::LinkCut
                | FaultKind::LinkSilent
        )
    }

    fn is_sonar(self) -> bool {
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
    fn to_robot(self) -> bool {
        self != Direction::FromRobot
    }
    fn toward_agvd(self) -> bool {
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

/// One fault window of the plan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Window {
    /// What goes wrong.
    pub kind: FaultKind,
    /// Start, since the plan's origin.
    pub start: Duration,
    /// End (exclusive), since the plan's origin.
    pub end: Duration,
}

/// The run's faults: every window, scheduled and random, fixed before the run starts.
#[derive(Debug, Clone)]
pub struct FaultPlan {
    origin: Time,
    windows: Vec<Window>,
    config: FaultsConfig,
    seed: u64,
}

/// The horizon of random faults when the run has no duration.
const OPEN_HORIZON: Duration = Duration::from_secs(24 * 3600);

impl FaultPlan {
    /// The plan of `cfg` for a run starting at `origin` and lasting `horizon` (None: open-ended, random
    /// faults drawn for 24 h); random windows are drawn from `seed`.
    pub fn new(
        cfg: &FaultsConfig,
        seed: u64,
        origin: Time,
        horizon: Option<Duration>,
    ) -> FaultPlan {
        let mut windows: Vec<Window> = cfg
            .scheduled
            .iter()
            .filter(|f| f.start_s.is_finite() && f.duration_s.is_finite() && f.duration_s > 0.0)
            .map(|f| {
                let start = Duration::from_secs_f64(f.start_s.max(0.0));
                Window {
                    kind: f.kind,
                    start,
                    end: start + Duration::from_secs_f64(f.duration_s),
                }
            })
            .collect();
        let r = &cfg.random;
        if r.per_hour > 0.0 && r.per_hour.is_finite() {
            let kinds: &[FaultKind] = if r.kinds.is_empty() {
                &FaultKind::ALL
            } else {
                &r.kinds
            };
            let horizon_s = horizon.unwrap_or(OPEN_HORIZON).as_secs_f64();
            let mean_gap_s = 3600.0 / r.per_hour;
            let mut rng = seeded(seed ^ 0x4641_554C_5453);
            for &kind in kinds {
                let mut t = 0.0;
                loop {
                    t += mean_gap_s * rng.sample::<f64, _>(Exp1);
                    if t >= horizon_s {
                        break;
                    }
                    let d = (r.mean_duration_s * rng.sample::<f64, _>(Exp1)).max(0.2);
                    let start = Duration::from_secs_f64(t);
                    windows.push(Window {
                        kind,
                        start,
                        end: start + Duration::from_secs_f64(d),
                    });
                }
            }
        }
        windows.sort_by_key(|w| (w.start, w.end, w.kind as u8));
        FaultPlan {
            origin,
            windows,
            config: cfg.clone(),
            seed,
        }
    }

    /// Every window, by start time.
    pub fn windows(&self) -> &[Window] {
        &self.windows
    }

    /// Whether a fault of `kind` is active at `now`.
    pub fn active(&self, kind: FaultKind, now: Time) -> bool {
        let t = now.saturating_since(self.origin);
        self.windows
            .iter()
            .take_while(|w| w.start <= t)
            .any(|w| w.kind == kind && t < w.end)
    }

    /// Whether the plan has any fault of a kind matching `pred`.
    fn any(&self, pred: fn(FaultKind) -> bool) -> bool {
        self.windows.iter().any(|w| pred(w.kind))
    }

    /// Whether the plan touches the camera.
    pub fn has_camera_faults(&self) -> bool {
        self.any(FaultKind::is_camera)
    }

    /// Whether the plan touches the serial link.
    pub fn has_link_faults(&self) -> bool {
        self.any(FaultKind::is_link)
    }

    /// Whether the plan touches the sonar ring.
    pub fn has_sonar_faults(&self) -> bool {
        self.any(FaultKind::is_sonar)
    }

    /// The section the plan was made from.
    pub fn config(&self) -> &FaultsConfig {
        &self.config
    }

    fn rng(&self, salt: u64) -> SimRng {
        seeded(self.seed ^ salt)
    }
}

/// The sonar faults, applied to each firing of the simulated ring.
pub struct SonarFaults {
    plan: Arc<FaultPlan>,
    rng: SimRng,
    stuck: Option<f64>,
    was_stuck: bool,
    dropped: Arc<AtomicU64>,
    stuck_readings: Arc<AtomicU64>,
}

impl SonarFaults {
    /// The sonar side of `plan`; counts `faults.sonar.dropped` and `faults.sonar.stuck`.
    pub fn new(plan: Arc<FaultPlan>, stats: &Stats) -> SonarFaults {
        SonarFaults {
            rng: plan.rng(0x0053_4F4E_4152),
            plan,
            stuck: None,
            was_stuck: false,
            dropped: stats.counter("faults.sonar.dropped"),
            stuck_readings: stats.counter("faults.sonar.stuck"),
        }
    }

    /// What transducer `i` reports at `now` when the world gave `range` (mm, `None`: no echo).
    pub fn apply(&mut self, now: Time, i: usize, range: Option<f64>) -> Option<f64> {
        let p = &self.plan.config.sonar;
        let mut out = range;
        if i == p.stuck_transducer as usize {
            let stuck = self.plan.active(FaultKind::SonarStuck, now);
            if stuck {
                if !self.was_stuck {
                    self.stuck = range;
                }
                self.stuck_readings.fetch_add(1, Ordering::Relaxed);
                out = self.stuck;
            }
            self.was_stuck = stuck;
        }
        if self.plan.active(FaultKind::SonarDropout, now)
            && self.rng.random::<f64>() < p.dropout_probability
        {
            self.dropped.fetch_add(1, Ordering::Relaxed);
            out = None;
        }
        out
    }
}

/// A camera with the plan's camera faults injected. When the plan has camera faults the wrapper also
/// watches its output for black and frozen frames ([`crate::vision::FaultMonitor`]), as a V4L2 camera
/// does, so that an injected black or frozen picture is reported as a camera fault.
pub struct FaultyCamera {
    inner: Box<dyn Camera>,
    plan: Arc<FaultPlan>,
    monitor: crate::vision::FaultMonitor,
    last: Option<Arc<GrayImage>>,
    rng: SimRng,
    seq: u64,
    injected: Arc<AtomicU64>,
    reopens: Arc<AtomicU64>,
}

impl FaultyCamera {
    /// Wraps `inner`; `monitor` gives the black and frozen thresholds (`[vision.faults]`). Counts
    /// `faults.camera.frames` (frames altered or withheld) and `faults.camera.reopens` (reopens that
    /// succeeded).
    pub fn new(
        inner: Box<dyn Camera>,
        plan: Arc<FaultPlan>,
        monitor: &crate::vision::FaultParams,
        stats: &Stats,
    ) -> FaultyCamera {
        FaultyCamera {
            inner,
            rng: plan.rng(0x4341_4D45_5241),
            plan,
            monitor: crate::vision::FaultMonitor::new(monitor),
            last: None,
            seq: 0,
            injected: stats.counter("faults.camera.frames"),
            reopens: stats.counter("faults.camera.reopens"),
        }
    }

    fn blank(&mut self, like: &GrayImage, level: Option<u8>) -> Result<GrayImage, CameraFault> {
        let (w, h) = (like.width(), like.height());
        let data = match level {
            Some(v) => vec![v; w * h],
            // A featureless grey field with faint sensor noise (never twice the same).
            None => (0..w * h)
                .map(|_| 128 + self.rng.random_range(0..3u8))
                .collect(),
        };
        GrayImage::new(w, h, data).map_err(|e| CameraFault::Failed(format!("injected frame: {e}")))
    }
}

impl Camera for FaultyCamera {
    fn grab(&mut self, now: Time) -> Result<Frame, CameraFault> {
        if self.plan.active(FaultKind::CameraGone, now) {
            self.injected.fetch_add(1, Ordering::Relaxed);
            return Err(CameraFault::Failed(
                "injected fault: the camera disappeared".to_string(),
            ));
        }
        let mut frame = self.inner.grab(now)?;
        let plan = self.plan.clone();
        let image = if plan.active(FaultKind::CameraFrozen, now) {
            self.last.clone()
        } else if plan.active(FaultKind::CameraBlack, now) {
            Some(Arc::new(self.blank(&frame.image, Some(0))?))
        } else if plan.active(FaultKind::CameraPlain, now) {
            Some(Arc::new(self.blank(&frame.image, None)?))
        } else {
            None
        };
        match image {
            Some(img) => {
                self.injected.fetch_add(1, Ordering::Relaxed);
                frame.image = img;
            }
            None => self.last = Some(frame.image.clone()),
        }
        frame.seq = self.seq;
        self.seq += 1;
        self.monitor
            .check(&frame.image)
            .map_err(|e| CameraFault::Failed(format!("camera (fault monitor): {e}")))?;
        Ok(frame)
    }

    fn reopen(&mut self, now: Time) -> Result<(), CameraFault> {
        if self.plan.active(FaultKind::CameraGone, now) {
            return Err(CameraFault::Failed(
                "injected fault: no camera to reopen".to_string(),
            ));
        }
        self.inner.reopen(now)?;
        // The monitor keeps the last picture: a camera still delivering the frozen frame after the
        // reopen is caught at its first frame, not after `frozen_after` more.
        self.reopens.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }
}

/// The serial stream with the plan's link faults injected, around agvd's end of the simulated robot's
/// byte pipe. Counts `faults.link.bits_flipped`, `faults.link.garbage_bytes`,
/// `faults.link.truncated_bytes`, `faults.link.cut_bytes` (bytes lost to a cut or silent line) and
/// `faults.link.reconnects` (fresh connections the robot saw).
pub struct FaultyTransport {
    inner: Box<dyn Transport>,
    plan: Arc<FaultPlan>,
    clock: Clock,
    rng: SimRng,
    epoch: Arc<AtomicU64>,
    cut: bool,
    scratch: Vec<u8>,
    flipped: Arc<AtomicU64>,
    garbage: Arc<AtomicU64>,
    truncated: Arc<AtomicU64>,
    lost: Arc<AtomicU64>,
    reconnects: Arc<AtomicU64>,
}

impl FaultyTransport {
    /// Wraps `inner`; `epoch` is bumped whenever a reopen after a cut succeeds, so that the simulated
    /// robot can drop its connection state (it sees a fresh connection).
    pub fn new(
        inner: Box<dyn Transport>,
        plan: Arc<FaultPlan>,
        clock: &Clock,
        stats: &Stats,
        epoch: Arc<AtomicU64>,
    ) -> FaultyTransport {
        FaultyTransport {
            inner,
            rng: plan.rng(0x4C49_4E4B),
            plan,
            clock: clock.clone(),
            epoch,
            cut: false,
            scratch: Vec::with_capacity(1024),
            flipped: stats.counter("faults.link.bits_flipped"),
            garbage: stats.counter("faults.link.garbage_bytes"),
            truncated: stats.counter("faults.link.truncated_bytes"),
            lost: stats.counter("faults.link.cut_bytes"),
            reconnects: stats.counter("faults.link.reconnects"),
        }
    }

    fn closed(&self) -> TransportError {
        TransportError::closed(format!("{} (injected cut)", self.inner.describe()))
    }

    /// Reads and throws away whatever the robot has sent: on a dead line its bytes go nowhere (and
    /// the simulated robot is never held up by a line nobody reads).
    fn discard(&mut self) {
        let mut sink = [0u8; 512];
        while let Ok(n) = self.inner.read(&mut sink, Duration::ZERO) {
            if n == 0 {
                break;
            }
            self.lost.fetch_add(n as u64, Ordering::Relaxed);
        }
    }

    /// Corrupts `scratch` in place as the active faults say; returns nothing, counts everything.
    fn corrupt(&mut self, now: Time) {
        let l = &self.plan.config.link;
        let (ber, gp, gmax, tp) = (
            l.bit_error_rate,
            l.garbage_probability,
            l.garbage_max_bytes,
            l.truncate_probability,
        );
        if self.plan.active(FaultKind::LinkBitFlips, now) && ber > 0.0 {
            let mut n = 0;
            for b in self.scratch.iter_mut() {
                for bit in 0..8 {
                    if self.rng.random::<f64>() < ber {
                        *b ^= 1 << bit;
                        n += 1;
                    }
                }
            }
            self.flipped.fetch_add(n, Ordering::Relaxed);
        }
        if self.plan.active(FaultKind::LinkTruncate, now)
            && !self.scratch.is_empty()
            && self.rng.random::<f64>() < tp
        {
            let keep = self.rng.random_range(0..self.scratch.len());
            self.truncated
                .fetch_add((self.scratch.len() - keep) as u64, Ordering::Relaxed);
            self.scratch.truncate(keep);
        }
        if self.plan.active(FaultKind::LinkGarbage, now) && self.rng.random::<f64>() < gp {
            let n = self.rng.random_range(1..=gmax.max(1) as usize);
            let at = self.rng.random_range(0..=self.scratch.len());
            for k in 0..n {
                let b: u8 = self.rng.random();
                self.scratch.insert(at + k, b);
            }
            self.garbage.fetch_add(n as u64, Ordering::Relaxed);
        }
    }

    fn line_down(&mut self, now: Time) -> Option<bool> {
        if self.plan.active(FaultKind::LinkCut, now) {
            self.cut = true;
            return Some(true);
        }
        if self.plan.active(FaultKind::LinkSilent, now) {
            return Some(false);
        }
        None
    }
}

impl Transport for FaultyTransport {
    fn read(&mut self, buf: &mut [u8], timeout: Duration) -> Result<usize, TransportError> {
        let now = self.clock.now();
        match self.line_down(now) {
            Some(true) => {
                self.discard();
                return Err(self.closed());
            }
            Some(false) => {
                // Whatever the robot sent is lost on the silent line.
                let n = self.inner.read(buf, Duration::ZERO)?;
                self.lost.fetch_add(n as u64, Ordering::Relaxed);
                if !timeout.is_zero() {
                    self.clock.sleep(timeout);
                }
                return Ok(0);
            }
            None => {}
        }
        if self.cut {
            self.discard();
            return Err(self.closed());
        }
        let corrupting = self.plan.config.link.direction.toward_agvd()
            && [
                FaultKind::LinkBitFlips,
                FaultKind::LinkGarbage,
                FaultKind::LinkTruncate,
            ]
            .iter()
            .any(|&k| self.plan.active(k, now));
        if !corrupting {
            return self.inner.read(buf, timeout);
        }
        // Leave room for inserted garbage within `buf`.
        let room = buf.len().saturating_sub(usize::from(u8::MAX)).max(1);
        let take = room.min(buf.len());
        let n = self.inner.read(&mut buf[..take], timeout)?;
        self.scratch.clear();
        self.scratch.extend_from_slice(&buf[..n]);
        if n > 0 {
            self.corrupt(now);
        }
        let m = self.scratch.len().min(buf.len());
        buf[..m].copy_from_slice(&self.scratch[..m]);
        Ok(m)
    }

    fn write_all(&mut self, bytes: &[u8]) -> Result<(), TransportError> {
        let now = self.clock.now();
        match self.line_down(now) {
            Some(true) => {
                self.discard();
                return Err(self.closed());
            }
            Some(false) => {
                self.discard();
                self.lost.fetch_add(bytes.len() as u64, Ordering::Relaxed);
                return Ok(());
            }
            None => {}
        }
        if self.cut {
            self.discard();
            return Err(self.closed());
        }
        if !self.plan.config.link.direction.to_robot() {
            return self.inner.write_all(bytes);
        }
        self.scratch.clear();
        self.scratch.extend_from_slice(bytes);
        self.corrupt(now);
        let out = std::mem::take(&mut self.scratch);
        let r = self.inner.write_all(&out);
        self.scratch = out;
        r
    }

    fn reopen(&mut self) -> Result<(), TransportError> {
        let now = self.clock.now();
        self.discard();
        if self.plan.active(FaultKind::LinkCut, now) {
            return Err(TransportError::Reopen {
                endpoint: self.inner.describe().to_string(),
                reason: "injected cut: the line is down",
            });
        }
        // A fresh connection: whatever was in flight on the old one is gone (discarded above), and the
        // robot starts over.
        self.cut = false;
        self.epoch.fetch_add(1, Ordering::AcqRel);
        self.reconnects.fetch_add(1, Ordering::Relaxed);
        Ok(())
    }

    fn close(&mut self) {
        // The pipe itself stays up (closing it would end the simulated robot): like a serial port
        // closed by the link, it fails until the link reopens it, and the robot then sees a fresh
        // connection.
        self.cut = true;
    }

    fn describe(&self) -> &str {
        self.inner.describe()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plan(kind: FaultKind, start_s: f64, duration_s: f64) -> FaultsConfig {
        FaultsConfig {
            scheduled: vec![ScheduledFault {
                kind,
                start_s,
                duration_s,
            }],
            ..FaultsConfig::default()
        }
    }

    #[test]
    fn scheduled_windows_are_half_open_and_random_ones_are_seeded() {
        let p = FaultPlan::new(
            &plan(FaultKind::SonarDropout, 2.0, 1.5),
            1,
            Time::from_millis(1000),
            None,
        );
        assert!(!p.active(FaultKind::SonarDropout, Time::from_millis(2999)));
        assert!(p.active(FaultKind::SonarDropout, Time::from_millis(3000)));
        assert!(p.active(FaultKind::SonarDropout, Time::from_millis(4499)));
        assert!(!p.active(FaultKind::SonarDropout, Time::from_millis(4500)));
        assert!(!p.active(FaultKind::CameraBlack, Time::from_millis(3500)));
        let cfg = FaultsConfig {
            random: RandomFaults {
                per_hour: 60.0,
                ..RandomFaults::default()
            },
            ..FaultsConfig::default()
        };
        let h = Some(Duration::from_secs(3600));
        let a = FaultPlan::new(&cfg, 7, Time::ZERO, h);
        let b = FaultPlan::new(&cfg, 7, Time::ZERO, h);
        let c = FaultPlan::new(&cfg, 8, Time::ZERO, h);
        assert_eq!(a.windows(), b.windows());
        assert_ne!(a.windows(), c.windows());
        // 11 kinds at 60 per hour each: 660 expected; Poisson sd ≈ 26.
        let n = a.windows().len() as f64;
        assert!((n - 660.0).abs() < 5.0 * 26.0, "{n}");
        assert!(
            a.windows()
                .iter()
                .all(|w| w.start < Duration::from_secs(3600))
        );
    }

    #[test]
    fn bad_values_name_their_keys() {
        let mut cfg = plan(FaultKind::LinkCut, -1.0, 0.0);
        cfg.link.bit_error_rate = 0.5;
        cfg.sonar.stuck_transducer = 16;
        let mut c = Checker::default();
        cfg.check("faults", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(
            keys,
            [
                "faults.scheduled.0.start_s",
                "faults.scheduled.0.duration_s",
                "faults.link.bit_error_rate",
                "faults.sonar.stuck_transducer"
            ]
        );
        let mut c = Checker::default();
        FaultsConfig::default().check("faults", &mut c);
        assert!(c.violations.is_empty());
    }

    #[test]
    fn a_stuck_transducer_repeats_its_reading_and_a_dropout_silences_all() {
        let stats = Stats::new();
        let mut cfg = plan(FaultKind::SonarStuck, 1.0, 1.0);
        cfg.scheduled.push(ScheduledFault {
            kind: FaultKind::SonarDropout,
            start_s: 3.0,
            duration_s: 1.0,
        });
        let p = Arc::new(FaultPlan::new(&cfg, 1, Time::ZERO, None));
        let mut s = SonarFaults::new(p, &stats);
        let t = Time::from_millis;
        assert_eq!(s.apply(t(500), 0, Some(800.0)), Some(800.0));
        assert_eq!(s.apply(t(1000), 0, Some(810.0)), Some(810.0));
        assert_eq!(s.apply(t(1100), 0, Some(900.0)), Some(810.0));
        assert_eq!(s.apply(t(1100), 7, Some(900.0)), Some(900.0));
        assert_eq!(s.apply(t(2000), 0, Some(950.0)), Some(950.0));
        assert_eq!(s.apply(t(3500), 7, Some(900.0)), None);
        assert_eq!(stats.get("faults.sonar.stuck"), 2);
        assert_eq!(stats.get("faults.sonar.dropped"), 1);
    }
}
