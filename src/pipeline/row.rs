//! The per-tick record of everything the daemon saw and decided ([`TelemetryRow`]): the message the
//! control stage sends to the telemetry stage, with its CSV cells and its protobuf encoding.
//!
//! The column names are a public contract (other tools read them): each carries its unit, an invalid or
//! absent value (`None`) is an empty cell and nothing else is, a non-finite number is written `NaN`,
//! `inf` or `-inf` (never an empty cell: a non-finite value is a fault to see, not an absent one), and
//! numbers are written in Rust's shortest round-trip form so that a deterministic run gives
//! byte-identical files.

/// Declares [`TelemetryRow`] and its column list from one table, so names and values cannot drift.
macro_rules! telemetry_row {
    ($( $(#[$doc:meta])* $field:ident : $ty:ty => $col:literal ),* $(,)?) => {
        /// One control tick's record. `None` is written as an empty cell, a non-finite number as `NaN`,
        /// `inf` or `-inf`.
        #[derive(Debug, Clone, Copy, PartialEq, Default)]
        pub struct TelemetryRow {
            $( $(#[$doc])* pub $field: $ty, )*
        }

        /// The CSV header's column names, in order.
        pub const COLUMNS: &[&str] = &[$($col),*];

        impl TelemetryRow {
            /// The protobuf kind of each column, in column order (the `agvd.Telemetry` schema).
            pub const PROTO_KINDS: &[ProtoKind] = &[$(<$ty as ProtoField>::KIND),*];

            /// Appends the row as an `agvd.Telemetry` protobuf message: column `i` is field `i + 1`,
            /// an absent value (`None`) is an absent field, a non-finite number is kept as it is.
            pub fn encode_protobuf(&self, out: &mut Vec<u8>) {
                let mut tag = 0u32;
                $(
                    tag += 1;
                    ProtoField::encode(&self.$field, tag, out);
                )*
                let _ = tag;
            }

            /// The row's cells, in column order, into `record` (cleared first).
            pub fn to_record(&self, record: &mut ::csv::StringRecord) {
                record.clear();
                let mut cell = String::with_capacity(24);
                $(
                    cell.clear();
                    Cell::write(&self.$field, &mut cell);
                    record.push_field(&cell);
                )*
            }
        }
    };
}

/// A value that can be written as one CSV cell.
trait Cell {
    fn write(&self, out: &mut String);
}

impl Cell for f64 {
    /// The shortest round-trip form; Rust writes the non-finite values `NaN`, `inf` and `-inf`.
    fn write(&self, out: &mut String) {
        use std::fmt::Write;
        let _ = write!(out, "{self}");
    }
}

impl Cell for u64 {
    fn write(&self, out: &mut String) {
        use std::fmt::Write;
        let _ = write!(out, "{self}");
    }
}

impl Cell for bool {
    fn write(&self, out: &mut String) {
        out.push(if *self { '1' } else { '0' });
    }
}

impl<T: Cell> Cell for Option<T> {
    fn write(&self, out: &mut String) {
        if let Some(v) = self {
            v.write(out);
        }
    }
}

/// The protobuf type of a telemetry column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProtoKind {
    /// `double` (a number, present or absent).
    Double,
    /// `uint64` (the tick number).
    Uint64,
    /// `bool` (a flag).
    Bool,
}

/// A value that can be written as one protobuf field of `agvd.Telemetry`.
trait ProtoField {
    const KIND: ProtoKind;
    fn encode(&self, tag: u32, out: &mut Vec<u8>);
}

impl ProtoField for f64 {
    const KIND: ProtoKind = ProtoKind::Double;
    fn encode(&self, tag: u32, out: &mut Vec<u8>) {
        prost::encoding::double::encode(tag, self, out);
    }
}

impl ProtoField for u64 {
    const KIND: ProtoKind = ProtoKind::Uint64;
    fn encode(&self, tag: u32, out: &mut Vec<u8>) {
        prost::encoding::uint64::encode(tag, self, out);
    }
}

impl ProtoField for bool {
    const KIND: ProtoKind = ProtoKind::Bool;
    fn encode(&self, tag: u32, out: &mut Vec<u8>) {
        prost::encoding::bool::encode(tag, self, out);
    }
}

impl<T: ProtoField> ProtoField for Option<T> {
    const KIND: ProtoKind = T::KIND;
    fn encode(&self, tag: u32, out: &mut Vec<u8>) {
        if let Some(v) = self {
            v.encode(tag, out);
        }
    }
}

telemetry_row! {
    /// Tick time, s since the run started.
    time_s: f64 => "time_s",
    /// Tick number.
    tick: u64 => "tick",
    /// True lateral offset x̃ (simulation only), m.
    true_lateral_m: Option<f64> => "true_lateral_m",
    /// True heading θ (simulation only), rad.
    true_heading_rad: Option<f64> => "true_heading_rad",
    /// Distance driven along the corridor (simulation only), m.
    true_along_m: Option<f64> => "true_along_m",
    /// Sonar lateral estimate x̃₁, m (empty when invalid or stale).
    sonar_lateral_m: Option<f64> => "sonar_lateral_m",
    /// Sonar heading estimate θ₁, rad.
    sonar_heading_rad: Option<f64> => "sonar_heading_rad",
    /// Running variance of x̃₁, m².
    sonar_lateral_var_m2: Option<f64> => "sonar_lateral_var_m2",
    /// Running variance of θ₁, rad².
    sonar_heading_var_rad2: Option<f64> => "sonar_heading_var_rad2",
    /// Vision (perspective lines) lateral estimate x̃₂, m.
    vision_lateral_m: Option<f64> => "vision_lateral_m",
    /// Vision heading estimate θ₂, rad.
    vision_heading_rad: Option<f64> => "vision_heading_rad",
    /// Running variance of x̃₂, m² (empty when the frame gave the heading alone).
    vision_lateral_var_m2: Option<f64> => "vision_lateral_var_m2",
    /// Running variance of θ₂, rad².
    vision_heading_var_rad2: Option<f64> => "vision_heading_var_rad2",
    /// The camera's pitch γ̂ from the newest frame's vanishing point, rad (negative down).
    vision_pitch_rad: Option<f64> => "vision_pitch_rad",
    /// Flow in window 1, sensor m/s.
    flow_left_m_s: Option<f64> => "flow_left_m_s",
    /// Flow in window 2, sensor m/s.
    flow_right_m_s: Option<f64> => "flow_right_m_s",
    /// Fused lateral offset x̂, m.
    fused_lateral_m: Option<f64> => "fused_lateral_m",
    /// Fused heading θ̂, rad.
    fused_heading_rad: Option<f64> => "fused_heading_rad",
    /// Fused covariance, lateral, m².
    fused_lateral_var_m2: Option<f64> => "fused_lateral_var_m2",
    /// Fused covariance, heading, rad².
    fused_heading_var_rad2: Option<f64> => "fused_heading_var_rad2",
    /// Flow controller's command ω_R1, rad/s (paper sign).
    omega_flow_rad_s: Option<f64> => "omega_flow_rad_s",
    /// Running variance of ω_R1, rad²/s².
    omega_flow_var: Option<f64> => "omega_flow_var_rad2_s2",
    /// Posture controller's command ω_R2, rad/s.
    omega_posture_rad_s: Option<f64> => "omega_posture_rad_s",
    /// Running variance of ω_R2, rad²/s².
    omega_posture_var: Option<f64> => "omega_posture_var_rad2_s2",
    /// The flow controller's weight in the fused command, in [0, 1].
    weight_flow: Option<f64> => "weight_flow",
    /// The posture controller's weight in the fused command, in [0, 1].
    weight_posture: Option<f64> => "weight_posture",
    /// Fused command ω sent to the robot, rad/s.
    omega_cmd_rad_s: Option<f64> => "omega_cmd_rad_s",
    /// Forward speed command, m/s.
    speed_cmd_m_s: Option<f64> => "speed_cmd_m_s",
    /// Measured ω from odometry, rad/s.
    omega_meas_rad_s: Option<f64> => "omega_meas_rad_s",
    /// Measured forward speed from odometry, m/s.
    speed_meas_m_s: Option<f64> => "speed_meas_m_s",
    /// The command was saturated to the robot's limits.
    saturated: bool => "saturated",
    /// Control requested a stop (no valid source, link down, shutdown).
    stop: bool => "stop",
    /// The sonar estimate was fresh this tick.
    sonar_fresh: bool => "sonar_fresh",
    /// The vision estimate was fresh this tick.
    vision_fresh: bool => "vision_fresh",
    /// The flow estimate was fresh this tick.
    flow_fresh: bool => "flow_fresh",
    /// Age of the newest sonar estimate at the tick (tick time − the readings' mean time), ms.
    sonar_age_ms: Option<f64> => "sonar_age_ms",
    /// Age of the newest vision estimate at the tick (tick time − the frame's capture), ms.
    vision_age_ms: Option<f64> => "vision_age_ms",
    /// Age of the newest flow estimate at the tick (tick time − the frame's capture), ms.
    flow_age_ms: Option<f64> => "flow_age_ms",
    /// A sonar estimate not fused before was fused this tick.
    sonar_new: bool => "sonar_new",
    /// A vision estimate not fused before was fused this tick.
    vision_new: bool => "vision_new",
    /// A flow estimate not used before was used this tick.
    flow_new: bool => "flow_new",
    /// No sensing source the mode uses was valid: the robot stopped or recovering.
    blind: bool => "blind",
    /// The blind recovery was turning the robot.
    recovering: bool => "recovering",
}

impl TelemetryRow {
    /// The CSV header line, without the line end.
    pub fn header() -> String {
        COLUMNS.join(",")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn header_and_cells_line_up() {
        let row = TelemetryRow {
            time_s: 0.2,
            tick: 1,
            true_lateral_m: Some(-0.25),
            sonar_lateral_m: Some(f64::NAN),
            saturated: true,
            ..TelemetryRow::default()
        };
        let mut record = ::csv::StringRecord::new();
        row.to_record(&mut record);
        let cells: Vec<&str> = record.iter().collect();
        assert_eq!(cells.len(), COLUMNS.len());
        assert_eq!(&cells[..6], ["0.2", "1", "-0.25", "", "", "NaN"]);
        let sat = COLUMNS.iter().position(|c| *c == "saturated").unwrap();
        assert_eq!(cells[sat], "1");
        for required in [
            "time_s",
            "true_lateral_m",
            "true_heading_rad",
            "sonar_lateral_m",
            "sonar_heading_rad",
            "vision_lateral_m",
            "vision_heading_rad",
            "fused_lateral_m",
            "fused_heading_rad",
            "omega_flow_rad_s",
            "omega_posture_rad_s",
            "omega_cmd_rad_s",
            "speed_cmd_m_s",
        ] {
            assert!(COLUMNS.contains(&required), "missing column {required}");
        }
    }

    #[test]
    fn non_finite_numbers_are_written_and_only_none_is_empty() {
        let row = TelemetryRow {
            time_s: 1.4,
            tick: 7,
            sonar_lateral_m: Some(f64::NAN),
            sonar_heading_rad: Some(f64::INFINITY),
            sonar_lateral_var_m2: Some(f64::NEG_INFINITY),
            sonar_heading_var_rad2: None,
            vision_lateral_m: Some(-0.0125),
            ..TelemetryRow::default()
        };
        let mut record = ::csv::StringRecord::new();
        row.to_record(&mut record);
        let cells: Vec<&str> = record.iter().collect();
        let cell = |name: &str| cells[COLUMNS.iter().position(|c| *c == name).unwrap()];
        assert_eq!(cell("time_s"), "1.4");
        assert_eq!(cell("tick"), "7");
        assert_eq!(cell("sonar_lateral_m"), "NaN");
        assert_eq!(cell("sonar_heading_rad"), "inf");
        assert_eq!(cell("sonar_lateral_var_m2"), "-inf");
        assert_eq!(cell("sonar_heading_var_rad2"), "");
        assert_eq!(cell("vision_lateral_m"), "-0.0125");
        // Every other optional number is absent, so empty.
        assert_eq!(cell("fused_lateral_m"), "");
        // What is written reads back as the same number.
        assert!(cell("sonar_lateral_m").parse::<f64>().unwrap().is_nan());
        assert_eq!(cell("sonar_heading_rad").parse::<f64>(), Ok(f64::INFINITY));
        assert_eq!(
            cell("sonar_lateral_var_m2").parse::<f64>(),
            Ok(f64::NEG_INFINITY)
        );
    }
}
