//! The table of robot sub-models: for each SYNC2 subclass agvd knows, the conversion factors, limits and
//! sonar ring it must use.
//!
//! Owns [`RobotModel`], the table [`MODELS`] and the look-up by subclass ([`find`], [`p2dx`],
//! [`known_names`]). A P2OS robot names its sub-model in the SYNC2 reply (name, class, subclass, e.g.
//! "AMRISim", "Pioneer", "p2de"); ARIA lower-cases the subclass and loads `params/<subclass>.p`. The
//! values here are facts taken from those parameter files in ARIA (`reedhedges/AriaCoda`, commit
//! `44dbf74cb6d5f91ec7837f19fde6d9f32247f854`); ARIA's built-in defaults (`src/ArRobotTypes.cpp`) agree
//! with them except for AngleConvFactor, below.
//!
//! Common to every row: VelConvFactor 1.0, Vel2Divisor 20, and a sonar "no echo" range of 5000 mm (not in
//! the parameter files; agvd's own limit). AngleConvFactor is 0.001534 rad per heading unit everywhere:
//! P2OS counts 4096 heading units per turn, and 2π/4096 = 0.0015339808, which is 0.001534 to four
//! significant figures, as in ARIA's built-in defaults and AMRISim. The `.p` files round it to 0.00153
//! (their own comment says "2PI/4096"), which would lose 0.94° per turn of heading.
//!
//! | Subclass | Aliases | DistConv (mm/unit) | RangeConv (mm/unit) | DiffConv | MaxVel (mm/s) | MaxRVel (°/s) | Radius (mm) | Width (mm) | Length (mm) | Sonar ring |
//! |---|---|---|---|---|---|---|---|---|---|---|
//! | `p2dx` | – | 0.84 | 0.268 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p2de` | – | 0.969 | 0.268 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p2ce` | – | 0.826 | 0.268 | 0.0057 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p2d8` | – | 0.485 | 1.0 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p2d8+` | – | 0.485 | 1.0 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p3dx` | – | 0.485 | 1.0 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p3dx-sh` | `p3dx-sh-lms1xx`, `p3dx-sh-lms500` | 1.0 | 1.0 | 0.0056 | 2200 | 500 | 250 | 425 | 511 | DX |
//! | `p2at` | – | 1.32 | 0.268 | 0.0034 | 1200 | 300 | 500 | 505 | 626 | AT |
//! | `p2at8` | – | 1.32 | 1.0 | 0.0034 | 1200 | 300 | 500 | 505 | 626 | AT |
//! | `p2at8+` | – | 0.465 | 1.0 | 0.0034 | 1200 | 300 | 500 | 505 | 626 | AT |
//! | `p3at` | – | 0.465 | 1.0 | 0.0034 | 1200 | 300 | 500 | 505 | 626 | AT |
//! | `p3at-sh` | `p3at-sh-lms1xx`, `p3at-sh-lms500` | 1.0 | 1.0 | 0.0034 | 1200 | 300 | 500 | 505 | 626 | AT |
//!
//! Sonar rings (16 transducers; 0–7 the front arc from left to right, 8–15 the rear arc from right to
//! left; 0/15 look left and 7/8 right, as the sonar estimate needs): "DX" is
//! [`P2DX_SONAR_RING`] (side pairs 226 mm apart, 136 mm off the axis); "AT" is the 2-AT/3-AT ring
//! (side transducers at x = 147 and −144 mm, 291 mm apart, 136 mm off the axis).
//!
//! The `-sh-lms1xx` / `-sh-lms500` files differ from their `-sh` file only in the laser they describe,
//! so they are aliases. Left out: `amigo` (8 sonars) and `pion1m` (7 sonars), whose rings have no
//! 16-transducer numbering and no rear side pair for the estimate, and the other Pioneer files
//! (`p2df`, `p2it`, PeopleBot, PowerBot, ...) not read for this table.

use super::robot::{P2DX_SONAR_RING, RobotParams, SONAR_COUNT, SonarPose, sp};

/// One robot sub-model: what ARIA's `params/<name>.p` says about it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// The SYNC2 subclass, lower-case, as ARIA names the parameter file (e.g. "p2dx").
    pub name: &'static str,
    /// Other subclass strings that mean the same robot (their files agree in every value used here);
    /// may be empty.
    pub aliases: &'static [&'static str],
    /// Human description, e.g. "Pioneer 2-DX, P2OS, classic sonar board".
    pub description: &'static str,
    /// Where the values come from, e.g. "ARIA params/p2dx.p (AriaCoda 44dbf74)".
    pub source: &'static str,
    /// Conversion factors and limits.
    pub params: RobotParams,
    /// The sonar ring, indexed by sonar number.
    pub sonar: [SonarPose; SONAR_COUNT],
}

/// 2π/4096 to four significant figures: radians per P2OS heading unit.
const ANGLE_CONV: f64 = 0.001534;

/// The 2-DX / 3-DX body and limits (p2dx.p); rows override the conversion factors.
const DX_BODY: RobotParams = RobotParams {
    angle_conv_factor: ANGLE_CONV,
    dist_conv_factor: 0.84,
    vel_conv_factor: 1.0,
    range_conv_factor: 0.268,
    diff_conv_factor: 0.0056,
    vel2_divisor: 20.0,
    max_velocity_mm_s: 2200.0,
    max_rot_velocity_deg_s: 500.0,
    robot_radius_mm: 250.0,
    robot_width_mm: 425.0,
    robot_length_mm: 511.0,
    sonar_max_range_mm: 5000.0,
};

/// The 2-AT / 3-AT body and limits (p2at.p); rows override the conversion factors.
const AT_BODY: RobotParams = RobotParams {
    angle_conv_factor: ANGLE_CONV,
    dist_conv_factor: 1.32,
    vel_conv_factor: 1.0,
    range_conv_factor: 0.268,
    diff_conv_factor: 0.0034,
    vel2_divisor: 20.0,
    max_velocity_mm_s: 1200.0,
    max_rot_velocity_deg_s: 300.0,
    robot_radius_mm: 500.0,
    robot_width_mm: 505.0,
    robot_length_mm: 626.0,
    sonar_max_range_mm: 5000.0,
};

/// A body with its three model-specific conversion factors (mm per odometry unit, mm per sonar unit,
/// angular velocity factor).
const fn conv(body: RobotParams, dist: f64, range: f64, diff: f64) -> RobotParams {
    RobotParams {
        dist_conv_factor: dist,
        range_conv_factor: range,
        diff_conv_factor: diff,
        ..body
    }
}

/// The Pioneer 2-AT / 3-AT sonar ring (p2at.p, p2at8.p, p2at8+.p, p3at.p, p3at-sh.p), by sonar number.
const AT_SONAR_RING: [SonarPose; SONAR_COUNT] = [
    sp(147.0, 136.0, 90.0),
    sp(193.0, 119.0, 50.0),
    sp(227.0, 79.0, 30.0),
    sp(245.0, 27.0, 10.0),
    sp(245.0, -27.0, -10.0),
    sp(227.0, -79.0, -30.0),
    sp(193.0, -119.0, -50.0),
    sp(147.0, -136.0, -90.0),
    sp(-144.0, -136.0, -90.0),
    sp(-189.0, -119.0, -130.0),
    sp(-223.0, -79.0, -150.0),
    sp(-241.0, -27.0, -170.0),
    sp(-241.0, 27.0, 170.0),
    sp(-223.0, 79.0, 150.0),
    sp(-189.0, 119.0, 130.0),
    sp(-144.0, 136.0, 90.0),
];

/// Every model agvd knows, p2dx first.
pub const MODELS: &[RobotModel] = &[
    RobotModel {
        name: "p2dx",
        aliases: &[],
        description: "Pioneer 2-DX, P2OS, classic sonar board (0.268 mm range units)",
        source: "ARIA params/p2dx.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.84, 0.268, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p2de",
        aliases: &[],
        description: "Pioneer 2-DXe: a 2-DX with longer odometry units (AMRISim's capture model)",
        source: "ARIA params/p2de.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.969, 0.268, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p2ce",
        aliases: &[],
        description: "Pioneer 2-CE, classic sonar board",
        source: "ARIA params/p2ce.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.826, 0.268, 0.0057),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p2d8",
        aliases: &[],
        description: "Pioneer 2-DX8, sonar ranges in mm",
        source: "ARIA params/p2d8.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.485, 1.0, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p2d8+",
        aliases: &[],
        description: "Pioneer 2-DX8 Plus, sonar ranges in mm",
        source: "ARIA params/p2d8+.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.485, 1.0, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p3dx",
        aliases: &[],
        description: "Pioneer 3-DX, sonar ranges in mm",
        source: "ARIA params/p3dx.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 0.485, 1.0, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p3dx-sh",
        aliases: &["p3dx-sh-lms1xx", "p3dx-sh-lms500"],
        description: "Pioneer 3-DX, SH controller: odometry and sonar in mm",
        source: "ARIA params/p3dx-sh.p, p3dx-sh-lms1xx.p, p3dx-sh-lms500.p (AriaCoda 44dbf74)",
        params: conv(DX_BODY, 1.0, 1.0, 0.0056),
        sonar: P2DX_SONAR_RING,
    },
    RobotModel {
        name: "p2at",
        aliases: &[],
        description: "Pioneer 2-AT (four-wheel skid steer), classic sonar board",
        source: "ARIA params/p2at.p (AriaCoda 44dbf74)",
        params: conv(AT_BODY, 1.32, 0.268, 0.0034),
        sonar: AT_SONAR_RING,
    },
    RobotModel {
        name: "p2at8",
        aliases: &[],
        description: "Pioneer 2-AT8, sonar ranges in mm",
        source: "ARIA params/p2at8.p (AriaCoda 44dbf74)",
        params: conv(AT_BODY, 1.32, 1.0, 0.0034),
        sonar: AT_SONAR_RING,
    },
    RobotModel {
        name: "p2at8+",
        aliases: &[],
        description: "Pioneer 2-AT8 Plus, sonar ranges in mm",
        source: "ARIA params/p2at8+.p (AriaCoda 44dbf74)",
        params: conv(AT_BODY, 0.465, 1.0, 0.0034),
        sonar: AT_SONAR_RING,
    },
    RobotModel {
        name: "p3at",
        aliases: &[],
        description: "Pioneer 3-AT, sonar ranges in mm",
        source: "ARIA params/p3at.p (AriaCoda 44dbf74)",
        params: conv(AT_BODY, 0.465, 1.0, 0.0034),
        sonar: AT_SONAR_RING,
    },
    RobotModel {
        name: "p3at-sh",
        aliases: &["p3at-sh-lms1xx", "p3at-sh-lms500"],
        description: "Pioneer 3-AT, SH controller: odometry and sonar in mm",
        source: "ARIA params/p3at-sh.p, p3at-sh-lms1xx.p, p3at-sh-lms500.p (AriaCoda 44dbf74)",
        params: conv(AT_BODY, 1.0, 1.0, 0.0034),
        sonar: AT_SONAR_RING,
    },
];

/// The model a SYNC2 subclass names: case-insensitive (ARIA lower-cases the subtype), surrounding
/// whitespace ignored, aliases included. None if unknown.
pub fn find(subclass: &str) -> Option<&'static RobotModel> {
    let s = subclass.trim();
    MODELS.iter().find(|m| {
        m.name.eq_ignore_ascii_case(s) || m.aliases.iter().any(|a| a.eq_ignore_ascii_case(s))
    })
}

/// The P2DX (the default when nothing else is known).
pub fn p2dx() -> &'static RobotModel {
    &MODELS[0]
}

/// The known names, for error messages ("p2dx, p2de, ..."): every string [`find`] accepts, each model's
/// name followed by its aliases.
pub fn known_names() -> String {
    MODELS
        .iter()
        .flat_map(|m| std::iter::once(&m.name).chain(m.aliases))
        .copied()
        .collect::<Vec<_>>()
        .join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::clock::Time;
    use crate::p2os::packet::StreamDecoder;
    use crate::p2os::sip::{RobotPacket, sonar_range_mm};
    use std::f64::consts::PI;

    #[test]
    fn every_model_turns_once_in_4096_heading_units() {
        for m in MODELS {
            let turn = m.params.angle_conv_factor * 4096.0;
            assert!(
                ((turn - 2.0 * PI) / (2.0 * PI)).abs() < 1e-4,
                "{}: 4096 units = {turn} rad",
                m.name
            );
        }
        // The parameter files' rounded 0.00153 would not pass.
        assert!(((0.00153 * 4096.0 - 2.0 * PI) / (2.0 * PI)).abs() > 1e-3);
    }

    #[test]
    fn every_ring_is_mirror_symmetric_with_lateral_side_pairs() {
        // The mirror image (y → −y) of transducer i: the front arc 0..=7 and the rear arc 8..=15 are each
        // numbered from one side to the other.
        let mirror = |i: usize| if i < 8 { 7 - i } else { 23 - i };
        for m in MODELS {
            let r = &m.sonar;
            for (i, s) in r.iter().enumerate() {
                let j = mirror(i);
                assert_eq!(mirror(j), i);
                assert_ne!(i, j);
                let t = r[j];
                assert_eq!(
                    (t.x_mm, t.y_mm, t.heading_deg),
                    (s.x_mm, -s.y_mm, -s.heading_deg),
                    "{}: sonar {i} vs {j}",
                    m.name
                );
            }
            // 0/15 look left, 7/8 right, each pair's front transducer ahead of its rear one.
            for (front, rear, heading) in [(0, 15, 90.0), (7, 8, -90.0)] {
                assert_eq!(r[front].heading_deg, heading, "{}", m.name);
                assert_eq!(r[rear].heading_deg, heading, "{}", m.name);
                assert!(r[front].x_mm > r[rear].x_mm, "{}", m.name);
                assert_eq!(r[front].y_mm, r[rear].y_mm, "{}", m.name);
                assert_eq!(r[front].y_mm.signum(), heading.signum(), "{}", m.name);
            }
            // The front arc is ahead of the rear arc, and the ring stays within the body's length.
            assert!(r[..8].iter().all(|s| s.x_mm > 0.0) && r[8..].iter().all(|s| s.x_mm < 0.0));
            let half_len = m.params.robot_length_mm / 2.0 + 50.0;
            assert!(
                r.iter()
                    .all(|s| s.x_mm.abs() < half_len && s.y_mm.abs() < half_len)
            );
        }
    }

    #[test]
    fn p2dx_and_p2de_convert_the_amrisim_capture() {
        // AMRISim, model p2de, standing centred in a corridor with its walls 1 m (left) and 0.98 m
        // (right) from the robot: the first SIP's sonar 0 reads 0x0C98, sonar 7 0x0C4D.
        let bytes = include_bytes!("../../fixtures/p2os/amrisim-idle-sips.bin");
        let mut d = StreamDecoder::default();
        let first = d.decode(Time::ZERO, bytes).next().unwrap();
        let RobotPacket::Sip(sip) = RobotPacket::decode(&first).unwrap() else {
            panic!("not a SIP")
        };
        let r = sip.sonar.as_slice();
        assert_eq!((r[0].number, r[0].range_raw), (0, 0x0C98));
        assert_eq!((r[7].number, r[7].range_raw), (7, 3149));
        for m in [find("p2de").unwrap(), p2dx()] {
            let s0 = sonar_range_mm(&r[0], &m.params);
            let s7 = sonar_range_mm(&r[7], &m.params);
            assert_eq!((s0.round(), s7.round()), (864.0, 844.0), "{}", m.name);
            // The walls seen from the transducers: 1000 mm less the transducer's 136 mm offset.
            assert!((s0 - (1000.0 - m.sonar[0].y_mm)).abs() < 0.5, "{}", m.name);
            assert!((s7 - (980.0 + m.sonar[7].y_mm)).abs() < 0.5, "{}", m.name);
        }
        // The p2de is the 2-DX with a longer odometry unit: 0.969 mm against 0.84 (the p2dx's unit is
        // 13 % shorter, the p2de's 15 % longer), everything else as the p2dx (and as agvd's p2de()).
        let de = find("p2de").unwrap();
        assert_eq!(de.params.dist_conv_factor, 0.969);
        assert!((1.0 - 0.84 / de.params.dist_conv_factor - 0.133).abs() < 0.001);
        assert!((de.params.dist_conv_factor / 0.84 - 1.154).abs() < 0.001);
        assert_eq!(de.params, RobotParams::p2de());
        assert_eq!(de.sonar, p2dx().sonar);
    }

    #[test]
    fn find_is_case_insensitive_and_knows_the_aliases() {
        assert_eq!(find("P2DX").unwrap().name, "p2dx");
        assert_eq!(find(" p2de ").unwrap().name, "p2de");
        assert_eq!(find("\tP3DX-SH-LMS1XX\n").unwrap().name, "p3dx-sh");
        assert_eq!(find("p3at-sh-lms500").unwrap().name, "p3at-sh");
        assert_eq!(find("P2D8+").unwrap().name, "p2d8+");
        for unknown in [
            "", "p2", "p2dx8", "amigo", "pion1m", "Pioneer", "AMRISim", "p2 dx",
        ] {
            assert_eq!(find(unknown), None, "{unknown:?}");
        }
        // Names are unique across names and aliases, lower-case and trimmed, and every one is found.
        let names = known_names();
        let all: Vec<&str> = names.split(", ").collect();
        let count: usize = MODELS.iter().map(|m| 1 + m.aliases.len()).sum();
        assert_eq!(all.len(), count);
        let mut sorted = all.clone();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), all.len(), "duplicate name in {all:?}");
        for n in &all {
            assert_eq!(*n, n.trim().to_ascii_lowercase());
            assert!(find(n).is_some(), "{n}");
        }
        assert!(names.starts_with("p2dx, p2de, "));
    }

    #[test]
    fn p2dx_is_the_default() {
        assert_eq!(p2dx().name, "p2dx");
        assert_eq!(find("p2dx"), Some(p2dx()));
        assert_eq!(p2dx().params, RobotParams::default());
        assert_eq!(p2dx().sonar, P2DX_SONAR_RING);
    }

    #[test]
    fn every_model_passes_the_config_checks_and_names_its_file() {
        for m in MODELS {
            let mut c = crate::check::Checker::default();
            m.params.check("robot", &mut c);
            assert!(c.violations.is_empty(), "{}: {:?}", m.name, c.violations);
            assert!(
                m.source.contains(&format!("params/{}.p", m.name)),
                "{}",
                m.name
            );
            assert!(!m.description.is_empty());
        }
    }

    #[test]
    fn the_module_doc_table_matches_the_rows() {
        let src = include_str!("model.rs");
        let rows: Vec<Vec<&str>> = src
            .lines()
            .filter_map(|l| l.strip_prefix("//! | `"))
            .map(|l| l.split('|').map(|c| c.trim().trim_matches('`')).collect())
            .collect();
        assert_eq!(rows.len(), MODELS.len());
        for (row, m) in rows.iter().zip(MODELS) {
            assert_eq!(row[0], m.name);
            let aliases: Vec<&str> = m.aliases.to_vec();
            let doc_aliases: Vec<&str> = match row[1] {
                "–" => vec![],
                s => s.split(", ").map(|a| a.trim_matches('`')).collect(),
            };
            assert_eq!(doc_aliases, aliases, "{}", m.name);
            let p = &m.params;
            let want = [
                p.dist_conv_factor,
                p.range_conv_factor,
                p.diff_conv_factor,
                p.max_velocity_mm_s,
                p.max_rot_velocity_deg_s,
                p.robot_radius_mm,
                p.robot_width_mm,
                p.robot_length_mm,
            ];
            for (k, w) in want.iter().enumerate() {
                assert_eq!(
                    row[2 + k].parse::<f64>().unwrap(),
                    *w,
                    "{} column {}",
                    m.name,
                    2 + k
                );
            }
            let ring = match row[10] {
                "DX" => P2DX_SONAR_RING,
                "AT" => AT_SONAR_RING,
                other => panic!("ring {other}"),
            };
            assert_eq!(m.sonar, ring, "{}", m.name);
        }
    }
}
