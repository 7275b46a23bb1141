//! The link's timing parameters (`[link.timing]`) and its counters.

use crate::check::Checker;
use crate::p2os::packet::DecodeStats;

/// Timing of the link.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkParams {
    /// Before the first SYNC0 of every attempt, listen this long without sending, ms (in [0, 2000]; more
    /// than one SIP period, 100 ms, to hear a robot left open). Default 250.
    pub listen_ms: u64,
    /// How long to wait for each SYNC reply, ms (in [50, 5000]). Default 1000, as ARIA (ROS: 200). A
    /// simulator may take 200 ms to answer; at 9600 baud the SYNC2 reply alone takes 30 ms.
    pub sync_timeout_ms: u64,
    /// Timeouts in one connection attempt before it fails and the transport is reopened (in [1, 20]).
    /// Default 3.
    pub sync_retries: u32,
    /// After a CLOSE sent during the connection (a robot left open), input is discarded this long before
    /// listening again, ms (in [0, 5000]). Default 300.
    pub close_settle_ms: u64,
    /// The longest gap between two writes while running, ms (in [50, 1000]; below the robot's 2 s
    /// watchdog with margin). Default 400.
    pub keepalive_ms: u64,
    /// No valid packet for this long is a lost link, ms (in [150, 1000]: SIPs come every 100 ms, loss must
    /// be seen within 1 s). Default 600.
    pub loss_timeout_ms: u64,
    /// First reconnect delay after a loss, ms (in [10, 10000]). Default 250.
    pub backoff_min_ms: u64,
    /// Largest reconnect delay, ms (≥ `backoff_min_ms`, ≤ 60000). Default 4000.
    pub backoff_max_ms: u64,
    /// The transport read timeout of one poll, ms (in [0, 100]; 0: never wait). Default 10.
    pub read_timeout_ms: u64,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            listen_ms: 250,
            sync_timeout_ms: 1000,
            sync_retries: 3,
            close_settle_ms: 300,
            keepalive_ms: 400,
            loss_timeout_ms: 600,
            backoff_min_ms: 250,
            backoff_max_ms: 4000,
            read_timeout_ms: 10,
        }
    }
}

impl LinkParams {
    /// Pushes a violation for every bad range or relation, keys prefixed by `prefix`.
    pub fn check(&self, prefix: &str, c: &mut Checker) {
        let k = |f: &str| format!("{prefix}.{f}");
        c.within_u64(&k("listen_ms"), self.listen_ms, 0, 2000);
        c.within_u64(&k("sync_timeout_ms"), self.sync_timeout_ms, 50, 5000);
        c.within_u64(&k("sync_retries"), u64::from(self.sync_retries), 1, 20);
        c.within_u64(&k("close_settle_ms"), self.close_settle_ms, 0, 5000);
        c.within_u64(&k("keepalive_ms"), self.keepalive_ms, 50, 1000);
        c.within_u64(&k("loss_timeout_ms"), self.loss_timeout_ms, 150, 1000);
        c.within_u64(&k("backoff_min_ms"), self.backoff_min_ms, 10, 10_000);
        c.check(
            self.backoff_max_ms >= self.backoff_min_ms && self.backoff_max_ms <= 60_000,
            &k("backoff_max_ms"),
            self.backoff_max_ms,
            "must be >= backoff_min_ms and <= 60000",
        );
        c.within_u64(&k("read_timeout_ms"), self.read_timeout_ms, 0, 100);
    }
}

/// The link's counters.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct LinkStats {
    /// The packet decoder's counters (all connections).
    pub decode: DecodeStats,
    /// SIPs decoded.
    pub sips: u64,
    /// SIP-typed packets too short for their fields (dropped).
    pub bad_sips: u64,
    /// Other robot packets, skipped.
    pub skipped_packets: u64,
    /// Connections completed (the first and every reconnect).
    pub connects: u64,
    /// Losses of a running link.
    pub losses: u64,
    /// SYNC replies that did not come in time.
    pub sync_timeouts: u64,
    /// SYNC replies for another step than the one waited for (ignored).
    pub sync_out_of_sequence: u64,
    /// Connection attempts abandoned after `sync_retries` timeouts.
    pub sync_failures: u64,
    /// CLOSEs sent because SIPs arrived before the handshake.
    pub closes_during_sync: u64,
    /// CLOSEs sent to a robot that did not answer SYNC (one left synced but not open).
    pub closes_on_silence: u64,
    /// Failed transport reopen attempts.
    pub reopen_failures: u64,
    /// Motion commands sent (VEL + RVEL pairs), keep-alive re-sends not included.
    pub commands_sent: u64,
    /// Motion commands dropped because the link was not running.
    pub commands_dropped: u64,
    /// Motion commands clipped to the velocity limits.
    pub commands_saturated: u64,
    /// Motion commands with a non-finite value, sent as zero.
    pub commands_nonfinite: u64,
    /// Keep-alive writes (motion re-sends or PULSE).
    pub keepalives: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn params_check() {
        let mut c = Checker::default();
        LinkParams::default().check("link", &mut c);
        assert!(c.violations.is_empty());
        let bad = LinkParams {
            loss_timeout_ms: 1500,
            backoff_min_ms: 500,
            backoff_max_ms: 100,
            ..LinkParams::default()
        };
        bad.check("link", &mut c);
        let keys: Vec<_> = c.violations.iter().map(|v| v.key.as_str()).collect();
        assert_eq!(keys, ["link.loss_timeout_ms", "link.backoff_max_ms"]);
    }
}
