//! What the link does with the robot's packets while it runs: SIPs to odometry and the sonar table,
//! and the robot's CONFIG packet logged once per connection.

use crate::clock::Time;
use crate::p2os::config_packet::ConfigPacket;
use crate::p2os::sip::{Sip, is_sip_type, sonar_range_mm};

use super::{Link, P2osEvent, RobotUpdate};

impl Link {
    pub(super) fn running_packet(
        &mut self,
        now: Time,
        p: &crate::p2os::packet::Packet,
        events: &mut Vec<P2osEvent>,
    ) {
        self.last_rx = now;
        if p.kind() == crate::p2os::sip::TYPE_CONFIG {
            self.robot_config(p);
            return;
        }
        if !is_sip_type(p.kind()) {
            self.stats.skipped_packets += 1;
            return;
        }
        match Sip::decode(p) {
            Ok(sip) => {
                self.stats.sips += 1;
                let state = self.odometry.update(&sip, &self.robot);
                for r in sip.sonar.as_slice() {
                    let mm = sonar_range_mm(r, &self.robot);
                    self.sonar.record(
                        usize::from(r.number),
                        mm,
                        self.robot.sonar_max_range_mm,
                        now,
                    );
                }
                events.push(P2osEvent::Robot(RobotUpdate {
                    at: now,
                    sip,
                    state,
                    sonar: self.sonar,
                }));
            }
            Err(e) => {
                self.stats.bad_sips += 1;
                tracing::debug!("bad SIP dropped: {e}");
            }
        }
    }

    /// The robot's answer to the CONFIG request sent on OPEN: logged once per connection (firmware,
    /// SIP cycle, watchdog, limits), with a warning when its watchdog is shorter than the keep-alive.
    fn robot_config(&mut self, p: &crate::p2os::packet::Packet) {
        match ConfigPacket::decode(p) {
            Ok(c) => {
                if self.config_seen {
                    return;
                }
                self.config_seen = true;
                tracing::info!(
                    firmware = %c.firmware_version,
                    serial = %c.serial_number,
                    sip_cycle_ms = c.sip_cycle_time,
                    watchdog_ms = c.watchdog,
                    trans_vel_top_mm_s = c.trans_vel_top,
                    rot_vel_top_deg_s = c.rot_vel_top,
                    trans_vel_max_mm_s = c.trans_vel_max,
                    rot_vel_max_deg_s = c.rot_vel_max,
                    trans_accel_mm_s2 = c.trans_accel,
                    rot_accel_deg_s2 = c.rot_accel,
                    "robot configuration (CONFIG packet)"
                );
                if c.watchdog != 0 && u64::from(c.watchdog) <= self.params.keepalive_ms {
                    tracing::warn!(
                        watchdog_ms = c.watchdog,
                        keepalive_ms = self.params.keepalive_ms,
                        "the robot's watchdog is not longer than the link's keep-alive: it may stop the drives"
                    );
                }
            }
            Err(e) => {
                self.stats.skipped_packets += 1;
                tracing::debug!("bad CONFIG packet: {e}");
            }
        }
    }
}
