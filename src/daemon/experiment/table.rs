//! The experiment's results as text: the per-run table, the sweep's table of one row per variant,
//! and the [`Targets`] every row must meet.

use std::fmt::Write as _;

use crate::config::ControlMode;

use super::{MODES, Point, RunResult};

/// What every row of a sweep must meet.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Targets {
    /// Largest RMS |x̃| after 10 m, while moving, of any run of the row, m.
    pub max_rms_m: f64,
}

impl Targets {
    /// Why the runs `rs` miss the targets (empty: they meet them): any collision, any run that ended
    /// blind or gave up, any run's RMS above the bound (or not measured: the robot never drove 10 m).
    pub fn misses(&self, rs: &[&RunResult]) -> Vec<String> {
        let mut why = Vec::new();
        let count = |f: &dyn Fn(&RunResult) -> bool| rs.iter().filter(|r| f(r)).count();
        let collided = count(&|r| r.collided);
        if collided > 0 {
            why.push(format!("{collided} collided"));
        }
        let blind = count(&|r| r.ended_blind || r.gave_up);
        if blind > 0 {
            why.push(format!("{blind} ended blind"));
        }
        let over = count(&|r| r.rms_m.is_nan() || r.rms_m > self.max_rms_m);
        if over > 0 {
            let bound = format!("{:.2}", 1000.0 * self.max_rms_m);
            let bound = bound.trim_end_matches('0').trim_end_matches('.');
            why.push(format!("{over} with RMS over {bound} mm"));
        }
        why
    }
}

fn mm(v: Option<f64>) -> String {
    v.filter(|x| x.is_finite())
        .map_or("–".to_string(), |x| format!("{:.1}", 1000.0 * x))
}

fn mean_of(rs: &[&RunResult], f: &dyn Fn(&RunResult) -> Option<f64>) -> Option<f64> {
    let v: Vec<f64> = rs
        .iter()
        .filter_map(|r| f(r))
        .filter(|x| x.is_finite())
        .collect();
    (!rs.is_empty() && v.len() == rs.len()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

fn worst_of(rs: &[&RunResult], f: &dyn Fn(&RunResult) -> Option<f64>) -> Option<f64> {
    if rs.iter().any(|r| f(r).is_none_or(f64::is_nan)) {
        return None;
    }
    rs.iter().filter_map(|r| f(r)).reduce(f64::max)
}

/// The sweep as a Markdown table: a row per point and mode, the runs' mean RMS and the worst, and
/// whether the row meets `targets`. The second value is false when any row misses them.
pub fn sweep_table(
    points: &[Point],
    results: &[(usize, RunResult)],
    modes: &[ControlMode],
    targets: &Targets,
) -> (String, bool) {
    let mut s = String::new();
    let mut all_met = true;
    let _ = writeln!(
        s,
        "| overrides | controllers | runs | collisions | ended blind | covered (m) | RMS \\|x̃\\| moving, after 10 m (mm) | worst run's RMS (mm) | max \\|x̃\\| (mm) | stopped (s) | flow weight | targets |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|---|");
    for (i, p) in points.iter().enumerate() {
        for &mode in modes {
            let rs: Vec<&RunResult> = results
                .iter()
                .filter(|(j, r)| *j == i && r.mode == mode)
                .map(|(_, r)| r)
                .collect();
            if rs.is_empty() {
                continue;
            }
            let n = rs.len() as f64;
            let misses = targets.misses(&rs);
            all_met &= misses.is_empty();
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {:.1} | {} | {} | {} | {:.1} | {} | {} |",
                if p.label.is_empty() {
                    "(base)"
                } else {
                    &p.label
                },
                mode.as_str(),
                rs.len(),
                rs.iter().filter(|r| r.collided).count(),
                rs.iter().filter(|r| r.ended_blind || r.gave_up).count(),
                rs.iter().map(|r| r.covered_m).sum::<f64>() / n,
                mm(mean_of(&rs, &|r| Some(r.rms_m))),
                mm(worst_of(&rs, &|r| Some(r.rms_m))),
                mm(worst_of(&rs, &|r| Some(r.max_m))),
                rs.iter().map(|r| r.stopped_s).sum::<f64>() / n,
                mean_of(&rs, &|r| r.flow_weight).map_or("–".to_string(), |w| format!("{w:.3}")),
                if misses.is_empty() {
                    "met".to_string()
                } else {
                    format!("MISSED: {}", misses.join(", "))
                },
            );
        }
    }
    (s, all_met)
}

/// The results as a Markdown table: per mode, the mean over seeds (and the worst maximum), then each
/// run. Errors count only while the robot moves; the time it stood still is its own column.
pub fn table(results: &[RunResult]) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "| controllers | runs | collisions | ended blind | covered (m) | RMS \\|x̃\\| moving, after 10 m (mm) | max \\|x̃\\| moving, after 10 m (mm) | RMS textured half (mm) | RMS plain half (mm) | max plain half (mm) | stopped (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for mode in MODES {
        let rs: Vec<&RunResult> = results.iter().filter(|r| r.mode == mode).collect();
        if rs.is_empty() {
            continue;
        }
        let n = rs.len() as f64;
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {:.1} |",
            mode.as_str(),
            rs.len(),
            rs.iter().filter(|r| r.collided).count(),
            rs.iter().filter(|r| r.ended_blind || r.gave_up).count(),
            rs.iter().map(|r| r.covered_m).sum::<f64>() / n,
            mm(mean_of(&rs, &|r| Some(r.rms_m))),
            mm(worst_of(&rs, &|r| Some(r.max_m))),
            mm(mean_of(&rs, &|r| r.rms_first_half_m)),
            mm(mean_of(&rs, &|r| r.rms_second_half_m)),
            mm(worst_of(&rs, &|r| r.max_second_half_m)),
            rs.iter().map(|r| r.stopped_s).sum::<f64>() / n,
        );
    }
    let _ = writeln!(s);
    let _ = writeln!(
        s,
        "| controllers | seed | collided | ended blind | covered (m) | RMS moving, after 10 m (mm) | max moving, after 10 m (mm) | RMS textured (mm) | RMS plain (mm) | max plain (mm) | stopped (s) |"
    );
    let _ = writeln!(s, "|---|---|---|---|---|---|---|---|---|---|---|");
    for r in results {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {:.1} |",
            r.mode.as_str(),
            r.seed,
            if r.collided { "yes" } else { "no" },
            if r.ended_blind || r.gave_up {
                "yes"
            } else {
                "no"
            },
            r.covered_m,
            mm(Some(r.rms_m)),
            mm(Some(r.max_m)),
            mm(r.rms_first_half_m),
            mm(r.rms_second_half_m),
            mm(r.max_second_half_m),
            r.stopped_s,
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(rms_m: f64, collided: bool, ended_blind: bool) -> RunResult {
        RunResult {
            mode: ControlMode::Fused,
            seed: 1,
            collided,
            covered_m: 28.0,
            rms_m,
            max_m: rms_m * 3.0,
            rms_first_half_m: Some(rms_m),
            rms_second_half_m: Some(rms_m),
            max_second_half_m: Some(rms_m * 3.0),
            stopped_s: 0.0,
            flow_weight: None,
            ended_blind,
            gave_up: false,
        }
    }

    #[test]
    fn targets_name_every_miss() {
        let t = Targets { max_rms_m: 0.02 };
        let good = result(0.019, false, false);
        assert!(t.misses(&[&good]).is_empty());
        let far = result(0.021, false, false);
        let crash = result(0.005, true, false);
        let blind = result(0.005, false, true);
        let never = result(f64::NAN, false, false);
        assert_eq!(
            t.misses(&[&good, &far, &crash, &blind, &never]),
            ["1 collided", "1 ended blind", "2 with RMS over 20 mm"]
        );
    }
}
