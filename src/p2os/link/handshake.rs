//! The connection handshake of the link: listen, SYNC0–2, CLOSE for a robot left open, retries with
//! backoff, losses and failures, and OPEN once the robot has named itself.

use std::time::Duration;

use crate::clock::Time;
use crate::p2os::command::ClientCommand;
use crate::p2os::connect::{ConnectFailure, Heard, RobotId};
use crate::p2os::sip::is_sip_type;
use crate::p2os::transport::TransportError;

use super::{Link, LossReason, P2osEvent, Phase};

impl Link {
    /// A new connection attempt on an open transport: listen first.
    pub(super) fn start_attempt(&mut self, now: Time) {
        self.decoder.clear();
        self.attempt_timeouts = 0;
        self.listen(now);
    }

    pub(super) fn listen(&mut self, now: Time) {
        if self.params.listen_ms == 0 {
            self.send_sync(0, now);
        } else {
            self.phase = Phase::Listen {
                until: now + Duration::from_millis(self.params.listen_ms),
            };
        }
    }

    pub(super) fn send_sync(&mut self, step: u8, now: Time) {
        match self.write(&[sync_command(step)], now) {
            Ok(()) => {
                self.heard.syncs_sent += 1;
                self.phase = Phase::Sync { step, sent_at: now };
            }
            Err(e) => self.fail_attempt(now, &e),
        }
    }

    /// Sends CLOSE and waits `close_settle_ms` before listening again.
    pub(super) fn close_robot(&mut self, now: Time) {
        match self.write(&[ClientCommand::Close], now) {
            Ok(()) => {
                self.heard.closes_sent += 1;
                self.phase = Phase::Settle {
                    until: now + Duration::from_millis(self.params.close_settle_ms),
                };
            }
            Err(e) => self.fail_attempt(now, &e),
        }
    }

    pub(super) fn fail_attempt(&mut self, now: Time, e: &TransportError) {
        tracing::debug!(
            endpoint = self.transport.describe(),
            "connect attempt failed: {e}"
        );
        self.transport.close();
        self.schedule_retry(now);
    }

    pub(super) fn schedule_retry(&mut self, now: Time) {
        self.phase = Phase::Down {
            retry_at: now + self.backoff,
        };
        self.backoff = (self.backoff * 2).min(Duration::from_millis(self.params.backoff_max_ms));
    }

    pub(super) fn lose(&mut self, now: Time, reason: LossReason, events: &mut Vec<P2osEvent>) {
        let was_running = self.phase == Phase::Running;
        self.transport.close();
        self.motion = None;
        self.schedule_retry(now);
        if was_running {
            self.stats.losses += 1;
            tracing::warn!(
                endpoint = self.transport.describe(),
                ?reason,
                "robot link lost"
            );
            events.push(P2osEvent::Lost { reason, at: now });
        }
    }

    /// Shuts the link for good with `failure`, reported at the next event drain.
    pub(super) fn fail(&mut self, failure: ConnectFailure, events: &mut Vec<P2osEvent>) {
        tracing::error!("{failure}");
        self.transport.close();
        self.phase = Phase::Shut;
        self.motion = None;
        events.push(P2osEvent::Failed(failure));
    }

    pub(super) fn handle(
        &mut self,
        now: Time,
        p: &crate::p2os::packet::Packet,
        events: &mut Vec<P2osEvent>,
    ) {
        let kind = p.kind();
        let waiting_for = match self.phase {
            Phase::Listen { .. } => None,
            Phase::Sync { step, .. } => Some(step),
            Phase::Running => {
                self.running_packet(now, p, events);
                return;
            }
            Phase::Settle { .. } | Phase::Down { .. } | Phase::Shut => {
                self.heard.packets += 1;
                return;
            }
        };
        self.heard.packets += 1;
        if is_sip_type(kind) {
            // The robot is still open from an earlier client: CLOSE stops and closes it. It is never
            // sent SYNC0, which it would take as a PULSE and resume its last motion.
            self.heard.sips += 1;
            self.stats.closes_during_sync += 1;
            tracing::info!(
                endpoint = self.transport.describe(),
                "SIPs before the handshake: the robot is open from an earlier client; closing it"
            );
            self.close_robot(now);
            return;
        }
        match waiting_for {
            Some(step) if kind == step => {
                self.heard.sync_replies += 1;
                if step < 2 {
                    self.send_sync(step + 1, now);
                } else {
                    let id = RobotId::parse(p.data());
                    self.open(now, id, events);
                }
            }
            _ if kind <= 2 => {
                // A late duplicate (the reply to a SYNC sent again) or a peer answering out of
                // sequence: not an answer to the step waited for.
                self.heard.out_of_sequence += 1;
                self.heard.last_out_of_sequence = Some((kind, waiting_for.unwrap_or(0)));
                self.stats.sync_out_of_sequence += 1;
                tracing::debug!(kind, ?waiting_for, "SYNC reply out of sequence: ignored");
            }
            _ => {
                self.heard.other_packets += 1;
                self.heard.last_other = Some(kind);
                tracing::debug!(kind, "packet before the handshake: ignored");
            }
        }
    }

    fn open(&mut self, now: Time, id: RobotId, events: &mut Vec<P2osEvent>) {
        let Some(resolved) = self.config.resolve(&id.subclass) else {
            let failure = ConnectFailure::UnknownModel {
                endpoint: self.transport.describe().to_string(),
                id,
                known: crate::p2os::model::known_names(),
            };
            // Leave the robot as it was found: synced, not open.
            self.fail(failure, events);
            return;
        };
        let r = self.write(
            &[
                ClientCommand::Open,
                ClientCommand::Enable(1),
                ClientCommand::Sonar(1),
                ClientCommand::Vel(0),
                ClientCommand::RVel(0),
                ClientCommand::Config(1),
            ],
            now,
        );
        if let Err(e) = r {
            self.fail_attempt(now, &e);
            return;
        }
        let model = resolved.model;
        let named = crate::p2os::model::find(&id.subclass);
        if self.config.fixed_model().is_some() && !named.is_some_and(|m| std::ptr::eq(m, model)) {
            tracing::warn!(
                robot = %id.subclass,
                model = model.name,
                "robot.model forces a sub-model other than the one the robot names"
            );
        }
        if self.ever_connected && !std::ptr::eq(model, self.model) {
            tracing::warn!(
                before = self.model.name,
                now = model.name,
                "the robot came back as another sub-model"
            );
        }
        let p = &resolved.params;
        tracing::info!(
            endpoint = self.transport.describe(),
            name = %id.name,
            class = %id.class,
            subclass = %id.subclass,
            model = model.name,
            source = model.source,
            dist_conv_factor = p.dist_conv_factor,
            angle_conv_factor = p.angle_conv_factor,
            range_conv_factor = p.range_conv_factor,
            diff_conv_factor = p.diff_conv_factor,
            vel_conv_factor = p.vel_conv_factor,
            from_config = %if resolved.overridden.is_empty() {
                "nothing".to_string()
            } else {
                resolved.overridden.join(", ")
            },
            "robot connected: sub-model {} ({})",
            model.name,
            model.description
        );
        self.model = model;
        self.robot = resolved.params;
        self.phase = Phase::Running;
        self.last_rx = now;
        self.motion = None;
        self.odometry.reset();
        self.sonar.clear();
        self.backoff = Duration::from_millis(self.params.backoff_min_ms);
        self.stats.connects += 1;
        self.config_seen = false;
        self.id = Some(id.clone());
        self.heard = Heard::default();
        self.heard_decode_base = self.decoder.stats();
        events.push(if self.ever_connected {
            P2osEvent::Reconnected(id)
        } else {
            P2osEvent::Connected(id)
        });
        self.ever_connected = true;
    }
}

fn sync_command(step: u8) -> ClientCommand {
    match step {
        0 => ClientCommand::Sync0,
        1 => ClientCommand::Sync1,
        _ => ClientCommand::Sync2,
    }
}
