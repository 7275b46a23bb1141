//! Shared by the real-time link tests (`link_serial`, `link_tcp`): drive a [`Link`] on the real clock
//! and read back what it reported and what the emulator was told.
#![allow(dead_code)]

use std::time::Duration;

use agvd::clock::{Clock, Time};
use agvd::p2os::ClientCommand;
use agvd::p2os::link::{Link, P2osEvent, RobotUpdate};

/// Polls `link` until an event matches `pred` or `within` has passed; every event goes into `all`,
/// stamped when the caller saw it. The time of the matching event, if any.
pub fn poll_until(
    link: &mut Link,
    clock: &Clock,
    within: Duration,
    all: &mut Vec<(Time, P2osEvent)>,
    pred: impl Fn(&P2osEvent) -> bool,
) -> Option<Time> {
    let end = clock.now() + within;
    let mut ev = Vec::new();
    while clock.now() < end {
        ev.clear();
        let now = clock.now();
        link.poll(now, &mut ev);
        // Events are stamped when the caller sees them: after the poll returns.
        let seen = clock.now();
        let hit = ev.iter().any(&pred);
        all.extend(ev.drain(..).map(|e| (seen, e)));
        if hit {
            return Some(seen);
        }
    }
    None
}

/// Polls `link` for `d`, collecting its events into `all`.
pub fn poll_for(link: &mut Link, clock: &Clock, d: Duration, all: &mut Vec<(Time, P2osEvent)>) {
    poll_until(link, clock, d, all, |_| false);
}

/// The newest robot update among `all`.
pub fn last_robot_update(all: &[(Time, P2osEvent)]) -> Option<RobotUpdate> {
    all.iter().rev().find_map(|(_, e)| match e {
        P2osEvent::Robot(u) => Some(*u),
        _ => None,
    })
}

/// Where `log` has an ENABLE 1.
pub fn enable_positions(log: &[ClientCommand]) -> Vec<usize> {
    log.iter()
        .enumerate()
        .filter(|(_, c)| **c == ClientCommand::Enable(1))
        .map(|(i, _)| i)
        .collect()
}

/// The link's shutdown sequence, which must end the emulator's command log.
pub const SHUTDOWN: [ClientCommand; 4] = [
    ClientCommand::Vel(0),
    ClientCommand::RVel(0),
    ClientCommand::Enable(0),
    ClientCommand::Close,
];
