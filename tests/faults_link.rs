//! Serial link faults (issue 7, rows 4 and 5): corrupted bytes (bit flips at 1e-3, inserted
//! garbage, truncated packets) are dropped and counted and control continues on the rest; a link
//! cut or gone silent is detected within 1 s, the robot is stopped on reconnect before any motion,
//! and the link reconnects with backoff.

mod faults_common;
use faults_common::{Run, config, run};

fn window(kind: &str, start: f64, duration: f64, direction: &str) -> String {
    format!(
        "[[faults.scheduled]]\nkind = \"{kind}\"\nstart_s = {start}\nduration_s = {duration}\n\
         [faults.link]\ndirection = \"{direction}\"\n"
    )
}

/// Control went on: the robot kept driving through the window, sonar valid on most rows.
fn assert_control_continued(r: &Run, lo: f64, hi: f64) {
    r.assert_clean_end();
    r.assert_command_bounded();
    let rows = r.rows(lo, hi);
    let stop = r.flag("stop");
    let sonar = r.col("sonar_lateral_m");
    let stopped = rows.iter().filter(|&&i| stop[i]).count();
    let valid = rows.iter().filter(|&&i| sonar[i].is_some()).count();
    assert!(
        stopped * 20 <= rows.len(),
        "{stopped} of {} rows stopped",
        rows.len()
    );
    assert!(
        valid * 10 >= rows.len() * 8,
        "sonar valid on {valid} of {} rows",
        rows.len()
    );
    let along = r.col("true_along_m");
    let t = r.t();
    let (a, b) = (rows[0], *rows.last().unwrap());
    let moved = along[b].unwrap() - along[a].unwrap();
    let nominal = r.cfg.control.forward_speed_m_s * (t[b] - t[a]);
    assert!(
        moved > 0.85 * nominal,
        "moved {moved} m, nominal {nominal} m"
    );
    assert!(r.summary.totals.max_abs_lateral_m < 0.5);
}

fn link_drops(r: &Run) -> u64 {
    r.counter("link.dropped.bad_checksum")
        + r.counter("link.dropped.truncated")
        + r.counter("link.dropped.bad_count")
        + r.counter("link.dropped.bad_sips")
}

#[test]
fn bit_flips_at_1e_3_both_ways_are_dropped_and_counted() {
    let r = run(config(
        "link-flips",
        30.0,
        &window("link-bit-flips", 5.0, 20.0, "both"),
        &[],
    ));
    assert_control_continued(&r, 5.0, 25.0);
    // About 10 kB cross the line in 20 s (SIPs at 10 Hz, commands at 5 Hz): some 80 flipped bits,
    // most in a different packet; each corrupted packet is dropped (checksum or resync).
    let flipped = r.counter("faults.link.bits_flipped");
    assert!(flipped > 40, "{flipped} bits flipped");
    let drops = link_drops(&r);
    assert!(
        drops > 15,
        "agvd dropped {drops} packets\n{}",
        r.summary.stats
    );
    // And the commands to the robot: its decoder dropped some too.
    assert!(
        r.counter("robot.dropped.packets") > 0,
        "{}",
        r.summary.stats
    );
    // Accounting: every SIP the robot sent was decoded, dropped, or in flight at a loss.
    let sent = r.counter("robot.sips_sent");
    let got = r.counter("link.sips");
    assert!(
        got + drops >= sent * 95 / 100,
        "sent {sent}, decoded {got}, dropped {drops}"
    );
    assert!(got >= sent * 50 / 100);
}

#[test]
fn inserted_garbage_is_skipped_and_counted() {
    let r = run(config(
        "link-garbage",
        30.0,
        &window("link-garbage", 5.0, 20.0, "from-robot"),
        &[],
    ));
    assert_control_continued(&r, 5.0, 25.0);
    let injected = r.counter("faults.link.garbage_bytes");
    let skipped = r.counter("link.garbage_bytes");
    assert!(injected > 200, "{injected}");
    // Garbage between packets is skipped byte by byte; garbage inside a packet costs that packet.
    assert!(skipped > 0 && link_drops(&r) > 0, "{}", r.summary.stats);
    assert_eq!(r.counter("robot.dropped.packets"), 0, "from-robot only");
    assert_eq!(r.counter("link.lost"), 0);
}

#[test]
fn truncated_packets_are_dropped_and_counted() {
    let r = run(config(
        "link-truncate",
        30.0,
        &window("link-truncate", 5.0, 20.0, "both"),
        &[],
    ));
    assert_control_continued(&r, 5.0, 25.0);
    assert!(r.counter("faults.link.truncated_bytes") > 500);
    assert!(r.counter("link.dropped.truncated") + r.counter("link.dropped.bad_checksum") > 10);
    assert!(r.counter("robot.dropped.packets") > 0);
}

/// After a loss at `start` lasting `duration`: detected within 1 s (the robot data is no longer taken
/// as fresh), reconnected with backoff after the window, stopped first on the reconnect, driving
/// again after it.
fn assert_lost_and_back(r: &Run, start: f64, duration: f64) {
    r.assert_clean_end();
    assert_eq!(r.counter("link.lost"), 1, "{}", r.summary.stats);
    assert_eq!(r.counter("link.restored"), 1, "{}", r.summary.stats);
    // The robot saw two connections, and after each OPEN the first VEL was zero.
    assert_eq!(r.counter("robot.opens"), 2);
    assert_eq!(r.counter("robot.opens_stopped_first"), 2);
    assert_eq!(r.counter("robot.opens_moved_first"), 0);
    let t = r.t();
    let fresh = r.flag("sonar_fresh");
    let stop = r.flag("stop");
    // Loss seen within 1 s: no robot sample is taken as fresh, and the robot is commanded to stop.
    let gone = (0..t.len()).find(|&i| t[i] >= start && !fresh[i]).unwrap();
    assert!(
        t[gone] - start <= 1.0,
        "robot data still fresh {} s after",
        t[gone] - start
    );
    assert!(stop[gone]);
    // Reconnected within the backoff that had grown during the outage (≤ link.timing.backoff_max_ms),
    // plus the handshake.
    let end = start + duration;
    let back = (0..t.len()).find(|&i| t[i] >= end && fresh[i]).unwrap();
    let max_backoff = r.cfg.link.timing.backoff_max_ms as f64 / 1000.0;
    assert!(
        t[back] <= end + max_backoff + 1.0,
        "back only at {}",
        t[back]
    );
    let speed = r.col("speed_meas_m_s");
    let later = r.rows(t[back] + 5.0, t[back] + 6.0)[0];
    assert!(
        speed[later].unwrap() > 0.1,
        "not driving again: {:?}",
        speed[later]
    );
}

#[test]
fn a_cut_link_is_detected_at_once_and_the_robot_is_stopped_before_it_moves_again() {
    let r = run(config(
        "link-cut",
        30.0,
        &window("link-cut", 10.0, 3.0, "both"),
        &[],
    ));
    assert_lost_and_back(&r, 10.0, 3.0);
    // Reopen attempts failed during the cut, spaced by the doubling backoff from 250 ms: at most
    // log2(3000/250)+1 ≈ 4 of them.
    let fails = r.counter("link.reopen_failures");
    assert!((2..=5).contains(&fails), "{fails} reopen failures");
    assert_eq!(r.counter("faults.link.reconnects"), 1);
}

#[test]
fn a_silent_link_is_lost_by_its_silence_within_1_s_and_comes_back() {
    let r = run(config(
        "link-silent",
        30.0,
        &window("link-silent", 10.0, 3.0, "both"),
        &[],
    ));
    assert_lost_and_back(&r, 10.0, 3.0);
    assert!(r.counter("faults.link.cut_bytes") > 0);
}
