//! The soak: the simulated mission driven lap after lap (each lap a whole daemon run down the
//! corridor, under the virtual clock) for hours of robot time, with random faults injected from a
//! seed. It reports the resident memory at the start and the end, every channel's deepest queue
//! against its bound, every drop counter summed over the laps, collisions and panics, and how each
//! kind of drop is accounted for.

use std::fmt;

use crate::config::{Config, LinkKind};
use crate::runtime::chan::Policy;
use crate::runtime::stage::StopReason;
use crate::runtime::stats::ChannelSnapshot;
use crate::sim::faults::{FaultKind, FaultPlan, RandomFaults};

use super::{DaemonError, Inputs};

/// Memory of the process, from `/proc/self/status`, kB.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Memory {
    /// Peak resident set size so far (VmHWM), kB.
    pub peak_rss_kb: u64,
    /// Resident set size now (VmRSS), kB.
    pub rss_kb: u64,
}

impl Memory {
    /// The process's memory now; zeros where `/proc` is unavailable.
    pub fn now() -> Memory {
        let text = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
        let field = |name: &str| {
            text.lines()
                .find_map(|l| l.strip_prefix(name))
                .and_then(|v| v.split_whitespace().next())
                .and_then(|v| v.parse().ok())
                .unwrap_or(0)
        };
        Memory {
            peak_rss_kb: field("VmHWM:"),
            rss_kb: field("VmRSS:"),
        }
    }
}

/// What the soak found.
#[derive(Debug, Clone, PartialEq)]
pub struct SoakReport {
    /// The seed.
    pub seed: u64,
    /// Laps run.
    pub laps: u32,
    /// Robot (virtual) time driven, s.
    pub robot_time_s: f64,
    /// Distance driven (odometry), m.
    pub distance_m: f64,
    /// Memory before the first lap.
    pub memory_start: Memory,
    /// Memory after the first lap (warmed up).
    pub memory_first_lap: Memory,
    /// Memory after the last lap.
    pub memory_end: Memory,
    /// Every channel, its counts summed over the laps and its deepest queue over all laps.
    pub channels: Vec<ChannelSnapshot>,
    /// Every named counter, summed over the laps, in first-seen order.
    pub counters: Vec<(String, u64)>,
    /// Faults injected: kind, windows, total seconds.
    pub faults: Vec<(FaultKind, u64, f64)>,
    /// Control ticks run and telemetry rows written (equal: no row lost).
    pub ticks: u64,
    /// Telemetry rows written.
    pub telemetry_rows: u64,
    /// Laps that ended in a collision.
    pub collisions: u64,
    /// Stage panics.
    pub panics: u64,
    /// Laps that ended otherwise than by their duration, with the reason.
    pub abnormal: Vec<(u32, String)>,
    /// Laps whose last command to the robot was not a stop.
    pub unsafe_ends: u64,
}

impl SoakReport {
    /// A counter's total (0 if never seen).
    pub fn counter(&self, name: &str) -> u64 {
        self.counters
            .iter()
            .find(|(n, _)| n == name)
            .map_or(0, |(_, v)| *v)
    }

    /// The channel named `name`.
    pub fn channel(&self, name: &str) -> Option<&ChannelSnapshot> {
        self.channels.iter().find(|c| c.name == name)
    }

    /// Every queue stayed within its bound.
    pub fn queues_bounded(&self) -> bool {
        self.channels.iter().all(|c| c.max_depth <= c.capacity)
    }

    /// SIPs the robot sent that agvd neither decoded nor counted as a decoder drop: lost on a cut or
    /// silent line, discarded with a dead connection, or read while (re)synchronising.
    pub fn sips_lost_to_outages(&self) -> i64 {
        let sent = self.counter("robot.sips_sent") as i64;
        let got = self.counter("link.sips") as i64;
        sent - got - self.link_decoder_drops() as i64
    }

    /// Packets agvd's decoder dropped (checksum, truncated, bad count, short SIP).
    pub fn link_decoder_drops(&self) -> u64 {
        self.counter("link.dropped.bad_checksum")
            + self.counter("link.dropped.truncated")
            + self.counter("link.dropped.bad_count")
            + self.counter("link.dropped.bad_sips")
    }

    /// Whether the soak passed: no panic, no collision, every lap ended by its duration with a
    /// stop, every queue bounded, no command or telemetry row dropped, every tick written.
    pub fn passed(&self) -> bool {
        let lossless = self
            .channels
            .iter()
            .filter(|c| c.policy != Policy::LatestWins)
            .all(|c| c.dropped == 0);
        self.panics == 0
            && self.collisions == 0
            && self.abnormal.is_empty()
            && self.unsafe_ends == 0
            && self.queues_bounded()
            && lossless
            && self.ticks == self.telemetry_rows
    }
}

impl fmt::Display for SoakReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let h = self.robot_time_s / 3600.0;
        writeln!(
            f,
            "soak: {} laps, {:.2} h of robot time, {:.0} m driven, seed {}: {}",
            self.laps,
            h,
            self.distance_m,
            self.seed,
            if self.passed() { "PASSED" } else { "FAILED" }
        )?;
        let m = |x: &Memory| format!("peak RSS {} kB, RSS {} kB", x.peak_rss_kb, x.rss_kb);
        writeln!(f, "memory at start:       {}", m(&self.memory_start))?;
        writeln!(f, "memory after lap 1:    {}", m(&self.memory_first_lap))?;
        writeln!(f, "memory at end:         {}", m(&self.memory_end))?;
        writeln!(
            f,
            "panics: {}   collisions: {}   abnormal laps: {}   laps not ending on a stop: {}",
            self.panics,
            self.collisions,
            self.abnormal.len(),
            self.unsafe_ends
        )?;
        for (lap, why) in &self.abnormal {
            writeln!(f, "  lap {lap}: {why}")?;
        }
        writeln!(
            f,
            "ticks {} = telemetry rows {} ({})",
            self.ticks,
            self.telemetry_rows,
            if self.ticks == self.telemetry_rows {
                "no row lost"
            } else {
                "ROWS LOST"
            }
        )?;
        writeln!(f, "faults injected (kind, windows, seconds):")?;
        for (k, n, s) in &self.faults {
            writeln!(f, "  {:<16} {:>5} {:>9.1}", k.as_str(), n, s)?;
        }
        writeln!(
            f,
            "{:<16} {:>4} {:<13} {:>10} {:>9} {:>10} {:>9}",
            "channel", "cap", "policy", "sent", "dropped", "superseded", "max depth"
        )?;
        for c in &self.channels {
            writeln!(
                f,
                "{:<16} {:>4} {:<13} {:>10} {:>9} {:>10} {:>9}",
                c.name,
                c.capacity,
                c.policy.name(),
                c.sent,
                c.dropped,
                c.superseded,
                c.max_depth
            )?;
        }
        writeln!(
            f,
            "every queue within its bound: {}",
            if self.queues_bounded() { "yes" } else { "NO" }
        )?;
        writeln!(f, "counters (sum over laps):")?;
        for (n, v) in &self.counters {
            writeln!(f, "  {n:<36} {v:>10}")?;
        }
        writeln!(f, "where every drop went:")?;
        let latest: u64 = self
            .channels
            .iter()
            .filter(|c| c.policy == Policy::LatestWins)
            .map(|c| c.dropped)
            .sum();
        writeln!(
            f,
            "  {latest} messages replaced by a newer one in latest-wins queues (frames, estimates, robot samples, truth)"
        )?;
        let sup = self.channel("commands").map_or(0, |c| c.superseded);
        writeln!(
            f,
            "  {sup} commands superseded by a newer one (none dropped); {} stale commands stopped by the watchdog, {} refused by the port",
            self.counter("link.stale_commands"),
            self.counter("link.stale_refused")
        )?;
        writeln!(
            f,
            "  SIPs: {} sent by the robot = {} decoded + {} dropped by agvd's decoder ({} bits flipped, {} garbage and {} truncated bytes injected) + {} lost to {} link outages",
            self.counter("robot.sips_sent"),
            self.counter("link.sips"),
            self.link_decoder_drops(),
            self.counter("faults.link.bits_flipped"),
            self.counter("faults.link.garbage_bytes"),
            self.counter("faults.link.truncated_bytes"),
            self.sips_lost_to_outages(),
            self.counter("link.lost")
        )?;
        writeln!(
            f,
            "  {} command packets dropped by the robot's decoder (corruption toward the robot); {} commands dropped while the link was down",
            self.counter("robot.dropped.packets"),
            self.counter("link.commands_dropped")
        )?;
        writeln!(
            f,
            "  {} sonar firings silenced and {} stuck readings injected; {} camera frames altered or withheld, {} camera faults, {} reopens",
            self.counter("faults.sonar.dropped"),
            self.counter("faults.sonar.stuck"),
            self.counter("faults.camera.frames"),
            self.counter("camera.faults"),
            self.counter("faults.camera.reopens")
        )
    }
}

/// The default random faults of a soak: every kind, 6 onsets per hour each, 5 s mean duration.
fn soak_faults() -> RandomFaults {
    RandomFaults {
        per_hour: 6.0,
        mean_duration_s: 5.0,
        kinds: Vec::new(),
    }
}

/// Why a soak could not run.
#[derive(Debug, thiserror::Error)]
pub enum SoakError {
    /// The soak drives the simulated robot only.
    #[error("the soak needs the simulated robot (link.kind = \"sim\")")]
    NotSimulated,
    /// The robot time asked for is out of range.
    #[error("robot hours must be within (0, 1000], not {0}")]
    RobotHours(f64),
    /// The corridor leaves less than a metre to drive after the start and the end's margin.
    #[error("the corridor is too short for a soak lap")]
    CorridorTooShort,
    /// A lap's run could not start.
    #[error("soak lap {lap}: {source}")]
    Lap {
        /// The lap, from 0.
        lap: u32,
        /// Why its run could not start.
        #[source]
        source: DaemonError,
    },
}

/// Runs the simulated mission of `base` (link.kind must be "sim") lap after lap, each lap down the
/// corridor from the start pose with seed `seed + lap`, until `robot_hours` of robot time have been
/// driven, with random faults (`base.faults.random` when it has a rate, else every kind at 6 per
/// hour). Telemetry of each lap goes to `base.telemetry.csv` (overwritten); no figures.
pub fn soak(base: &Config, robot_hours: f64, seed: u64) -> Result<SoakReport, SoakError> {
    if base.link.kind != LinkKind::Sim {
        return Err(SoakError::NotSimulated);
    }
    if !(robot_hours.is_finite() && robot_hours > 0.0 && robot_hours <= 1000.0) {
        return Err(SoakError::RobotHours(robot_hours));
    }
    let w = &base.world;
    let speed = base.control.forward_speed_m_s;
    let room = w.corridor.length_m - w.start_along_m - 3.0;
    if room <= 1.0 {
        return Err(SoakError::CorridorTooShort);
    }
    let lap_s = (room / speed).clamp(10.0, 1800.0).floor();
    let total_s = robot_hours * 3600.0;
    let laps = (total_s / lap_s).ceil() as u32;
    let mut cfg = base.clone();
    cfg.run.duration_s = lap_s;
    cfg.telemetry.figures = std::path::PathBuf::new();
    if cfg.faults.random.per_hour == 0.0 {
        cfg.faults.random = soak_faults();
    }
    let mut report = SoakReport {
        seed,
        laps,
        robot_time_s: 0.0,
        distance_m: 0.0,
        memory_start: Memory::now(),
        memory_first_lap: Memory::default(),
        memory_end: Memory::default(),
        channels: Vec::new(),
        counters: Vec::new(),
        faults: FaultKind::ALL.iter().map(|&k| (k, 0, 0.0)).collect(),
        ticks: 0,
        telemetry_rows: 0,
        collisions: 0,
        panics: 0,
        abnormal: Vec::new(),
        unsafe_ends: 0,
    };
    for lap in 0..laps {
        cfg.run.seed = seed.wrapping_add(u64::from(lap));
        let plan = FaultPlan::new(
            &cfg.faults,
            cfg.run.seed,
            crate::clock::Time::ZERO,
            Some(std::time::Duration::from_secs_f64(lap_s)),
        );
        for wdw in plan.windows() {
            if let Some(e) = report.faults.iter_mut().find(|e| e.0 == wdw.kind) {
                e.1 += 1;
                e.2 += (wdw.end - wdw.start).as_secs_f64();
            }
        }
        let (summary, stats) = super::run_with_stats(&cfg, Inputs::Live)
            .map_err(|source| SoakError::Lap { lap, source })?;
        let r = &summary.report;
        report.robot_time_s += r.ended_at.as_secs_f64();
        report.distance_m += summary.totals.distance_m;
        report.ticks += r.ticks;
        report.telemetry_rows += r.telemetry_rows;
        report.panics += r
            .errors
            .iter()
            .filter(|(_, e)| e.contains("panicked"))
            .count() as u64;
        match &r.reason {
            Some(StopReason::Duration) => {}
            Some(StopReason::Halted(why)) if why == crate::sim::world::COLLISION => {
                report.collisions += 1;
                report.abnormal.push((lap, "collision".to_string()));
            }
            other => report
                .abnormal
                .push((lap, format!("{other:?} {:?}", r.errors))),
        }
        if !r.last_command.is_some_and(|c| c.is_stop()) {
            report.unsafe_ends += 1;
        }
        for c in stats.channels() {
            match report.channels.iter_mut().find(|t| t.name == c.name) {
                Some(t) => {
                    t.sent += c.sent;
                    t.dropped += c.dropped;
                    t.superseded += c.superseded;
                    t.max_depth = t.max_depth.max(c.max_depth);
                }
                None => report.channels.push(c),
            }
        }
        for (n, v) in stats.counters() {
            match report.counters.iter_mut().find(|(m, _)| *m == n) {
                Some(e) => e.1 += v,
                None => report.counters.push((n, v)),
            }
        }
        if lap == 0 {
            report.memory_first_lap = Memory::now();
        }
        tracing::info!(
            lap,
            of = laps,
            robot_h = report.robot_time_s / 3600.0,
            "soak lap done"
        );
    }
    report.memory_end = Memory::now();
    Ok(report)
}
