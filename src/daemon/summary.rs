//! The end-of-run summary: distance driven, lateral error, how long each source was valid, drops and
//! the stop reason. Accumulated row by row by a telemetry sink wrapper, so it costs nothing per tick.

use std::fmt;
use std::sync::{Arc, Mutex};

use crate::pipeline::{RunReport, TelemetrySink};
use crate::pipeline::{SinkError, TelemetryRow};
use crate::runtime::stage::StopReason;
use crate::telemetry::recording::RecordingReport;

/// Running totals over the telemetry rows.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Totals {
    /// Rows seen.
    pub rows: u64,
    /// The tick period, s.
    pub tick_s: f64,
    /// Distance driven (odometry speed integrated over the ticks), m.
    pub distance_m: f64,
    /// Distance along the corridor from the simulator's truth, m (simulation only).
    pub true_distance_m: Option<f64>,
    /// Σ x̃² and max |x̃| of the true lateral offset (simulation) or the fused one (robot).
    pub sum_sq_lateral: f64,
    /// Rows with a lateral value.
    pub lateral_rows: u64,
    /// Max |x̃|, m.
    pub max_abs_lateral_m: f64,
    /// True when the lateral error is the simulator's truth, false when it is the fused estimate.
    pub lateral_is_truth: bool,
    /// Rows with a valid sonar estimate.
    pub sonar_rows: u64,
    /// Rows with a valid vision (lines) estimate.
    pub vision_rows: u64,
    /// Rows with a valid flow command.
    pub flow_rows: u64,
    /// Rows where control requested a stop.
    pub stop_rows: u64,
    /// Rows where the command was saturated.
    pub saturated_rows: u64,
    /// Rows with no sensing source (the robot stopped or recovering).
    pub blind_rows: u64,
    /// Rows where the blind recovery was turning the robot.
    pub recovering_rows: u64,
}

impl Totals {
    /// Adds one row.
    pub fn add(&mut self, r: &TelemetryRow) {
        self.rows += 1;
        if let Some(v) = r.speed_meas_m_s {
            self.distance_m += v.abs() * self.tick_s;
        }
        if let Some(y) = r.true_along_m {
            self.true_distance_m = Some(y);
        }
        let lateral = r.true_lateral_m.or(r.fused_lateral_m);
        self.lateral_is_truth |= r.true_lateral_m.is_some();
        if let Some(x) = lateral {
            self.sum_sq_lateral += x * x;
            self.lateral_rows += 1;
            self.max_abs_lateral_m = self.max_abs_lateral_m.max(x.abs());
        }
        self.sonar_rows += u64::from(r.sonar_lateral_m.is_some());
        self.vision_rows += u64::from(r.vision_lateral_m.is_some());
        self.flow_rows += u64::from(r.omega_flow_rad_s.is_some());
        self.stop_rows += u64::from(r.stop);
        self.saturated_rows += u64::from(r.saturated);
        self.blind_rows += u64::from(r.blind);
        self.recovering_rows += u64::from(r.recovering);
    }

    /// RMS of the lateral offset, m.
    pub fn rms_lateral_m(&self) -> Option<f64> {
        (self.lateral_rows > 0).then(|| (self.sum_sq_lateral / self.lateral_rows as f64).sqrt())
    }
}

/// A telemetry sink that keeps [`Totals`] and passes rows on.
pub struct SummarySink {
    inner: Box<dyn TelemetrySink>,
    totals: Arc<Mutex<Totals>>,
}

impl SummarySink {
    /// Wraps `inner`; the totals are shared with the caller.
    pub fn new(inner: Box<dyn TelemetrySink>, tick_s: f64) -> (SummarySink, Arc<Mutex<Totals>>) {
        let totals = Arc::new(Mutex::new(Totals {
            tick_s,
            ..Totals::default()
        }));
        (
            SummarySink {
                inner,
                totals: totals.clone(),
            },
            totals,
        )
    }
}

impl TelemetrySink for SummarySink {
    fn write(&mut self, row: &TelemetryRow) -> Result<(), SinkError> {
        self.totals
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .add(row);
        self.inner.write(row)
    }
    fn flush(&mut self) -> Result<(), SinkError> {
        self.inner.flush()
    }
}

/// What `agvd` prints at the end of a run.
#[derive(Debug, Clone)]
pub struct Summary {
    /// The graph's report.
    pub report: RunReport,
    /// Totals over the telemetry.
    pub totals: Totals,
    /// Every channel's and counter's figures.
    pub stats: String,
    /// Where telemetry went.
    pub telemetry: String,
    /// Files written after the run (figures).
    pub outputs: Vec<String>,
    /// How the recording went (`--record`).
    pub recording: Option<RecordingReport>,
}

/// The process exit status of a run (documented in the README): 0 ran as configured, 1 failed, 3
/// degraded (2 is a bad config or command line, before anything runs).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Ran as configured, to its duration, a signal or the end of its input: exit 0.
    Completed,
    /// Completed, but the robot link was lost (and restored) during the run, or the recording is
    /// incomplete (a write failed, messages were dropped): exit 3.
    Degraded,
    /// A stage failed (a connection never made included), the robot collided, control gave up (blind
    /// too long), the run ended with the robot blind, or with the link down (the final stop never
    /// reached the robot): exit 1.
    Failed,
}

impl Outcome {
    /// The exit status.
    pub fn exit_code(self) -> u8 {
        match self {
            Outcome::Completed => 0,
            Outcome::Failed => 1,
            Outcome::Degraded => 3,
        }
    }
}

impl Summary {
    /// True when the run ended by a failure (a stage error, a collision, a give-up, a robot never
    /// connected, blind or unreachable at the end), not by its duration, a signal or the end of its
    /// input.
    pub fn failed(&self) -> bool {
        let link = &self.report.link;
        !self.report.errors.is_empty()
            || matches!(
                self.report.reason,
                Some(
                    StopReason::StageFailed { .. } | StopReason::Halted(_) | StopReason::GaveUp(_)
                )
            )
            || link.connected_at.is_none()
            || link.down_at_end
            || self.report.ended_blind
    }

    /// How the run ended, for the exit status.
    pub fn outcome(&self) -> Outcome {
        if self.failed() {
            Outcome::Failed
        } else if self.report.link.degraded()
            || self.recording.as_ref().is_some_and(|r| !r.complete())
        {
            Outcome::Degraded
        } else {
            Outcome::Completed
        }
    }
}

impl fmt::Display for Summary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let t = &self.totals;
        let secs = |rows: u64| rows as f64 * t.tick_s;
        let pct = |rows: u64| {
            if t.rows == 0 {
                0.0
            } else {
                100.0 * rows as f64 / t.rows as f64
            }
        };
        writeln!(f, "agvd run summary")?;
        match &self.report.reason {
            Some(r) => writeln!(f, "  stopped by:        {r}")?,
            None => writeln!(f, "  stopped by:        all stages finished")?,
        }
        writeln!(
            f,
            "  ran for:           {:.1} s ({} ticks)",
            secs(t.rows),
            self.report.ticks
        )?;
        writeln!(f, "  distance driven:   {:.2} m (odometry)", t.distance_m)?;
        if let Some(d) = t.true_distance_m {
            writeln!(f, "  along corridor:    {d:.2} m (simulator truth)")?;
        }
        let which = if t.lateral_is_truth {
            "true"
        } else {
            "fused estimate"
        };
        match t.rms_lateral_m() {
            Some(rms) => writeln!(
                f,
                "  lateral |x̃|:       RMS {rms:.3} m, max {:.3} m ({which})",
                t.max_abs_lateral_m
            )?,
            None => writeln!(f, "  lateral |x̃|:       no value")?,
        }
        writeln!(
            f,
            "  sonar valid:       {:.1} s ({:.0} %)",
            secs(t.sonar_rows),
            pct(t.sonar_rows)
        )?;
        writeln!(
            f,
            "  vision valid:      {:.1} s ({:.0} %)",
            secs(t.vision_rows),
            pct(t.vision_rows)
        )?;
        writeln!(
            f,
            "  flow valid:        {:.1} s ({:.0} %)",
            secs(t.flow_rows),
            pct(t.flow_rows)
        )?;
        writeln!(
            f,
            "  stop requested:    {:.1} s; saturated: {:.1} s",
            secs(t.stop_rows),
            secs(t.saturated_rows)
        )?;
        writeln!(
            f,
            "  blind:             {:.1} s, recovering {:.1} s{}",
            secs(t.blind_rows),
            secs(t.recovering_rows),
            if self.report.ended_blind {
                "; ENDED BLIND"
            } else {
                ""
            }
        )?;
        let link = &self.report.link;
        match link.connected_at {
            None => writeln!(f, "  robot link:        NEVER CONNECTED")?,
            Some(_) if link.losses == 0 => writeln!(f, "  robot link:        up the whole run")?,
            Some(_) => writeln!(
                f,
                "  robot link:        DEGRADED: lost {} time{}, down {:.1} s in all{}",
                link.losses,
                if link.losses == 1 { "" } else { "s" },
                link.down.as_secs_f64(),
                if link.down_at_end {
                    "; DOWN AT THE END (the final stop did not reach the robot)"
                } else {
                    "; up at the end"
                }
            )?,
        }
        writeln!(
            f,
            "  collision:         {}",
            if crate::sim::world::is_collision(self.report.reason.as_ref()) {
                "YES"
            } else {
                "none"
            }
        )?;
        for (stage, error) in &self.report.errors {
            writeln!(f, "  stage error:       {stage}: {error}")?;
        }
        writeln!(
            f,
            "  telemetry:         {} ({} rows)",
            self.telemetry, self.report.telemetry_rows
        )?;
        for o in &self.outputs {
            writeln!(f, "  wrote:             {o}")?;
        }
        if let Some(r) = &self.recording {
            writeln!(f, "  recording:         {r}")?;
        }
        writeln!(
            f,
            "  channels and counters (drops are counted, never silent):"
        )?;
        for line in self.stats.lines() {
            writeln!(f, "    {line}")?;
        }
        Ok(())
    }
}
