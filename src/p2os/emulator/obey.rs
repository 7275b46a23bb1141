//! What the emulated robot does with each client command: the handshake before OPEN, then every
//! motion, sonar and configuration command, and the CONFIG packet it answers with.

use super::*;

impl<W: Environment> Emulator<W> {
    pub(super) fn obey(&mut self, now: Time, c: ClientCommand, out: &mut Vec<u8>) {
        self.stats.commands += 1;
        if let Some(log) = self.log.as_mut() {
            log.push((now, c));
        }
        if !self.open {
            self.obey_unopened(now, c, out);
            return;
        }
        let max_v = self.p.robot.max_velocity_mm_s;
        let max_w = self.p.robot.max_rot_velocity_deg_s;
        match c {
            ClientCommand::Close => {
                tracing::info!("emulator: closed by the client");
                self.close();
            }
            ClientCommand::Config(_) => self.send_config(out),
            ClientCommand::Enable(v) => {
                self.motors = v != 0;
                if !self.motors {
                    self.target_v = 0.0;
                    self.target_w = 0.0;
                }
            }
            ClientCommand::Sonar(v) => {
                self.sonar_on = v != 0;
                if !self.sonar_on {
                    self.pending = [None; SONAR_COUNT];
                }
            }
            ClientCommand::Vel(v) if self.motors => {
                self.target_v = f64::from(v).clamp(-max_v, max_v);
            }
            ClientCommand::RVel(w) if self.motors => {
                self.target_w = f64::from(w).clamp(-max_w, max_w);
            }
            ClientCommand::Stop => {
                self.target_v = 0.0;
                self.target_w = 0.0;
            }
            ClientCommand::EStop => {
                self.target_v = 0.0;
                self.target_w = 0.0;
                self.v = 0.0;
                self.w = 0.0;
            }
            ClientCommand::SetA(a) if a != 0 => {
                let a = f64::from(a);
                if a > 0.0 {
                    self.accel.0 = a;
                } else {
                    self.accel.1 = -a;
                }
            }
            ClientCommand::SetRa(a) if a != 0 => {
                let a = f64::from(a);
                if a > 0.0 {
                    self.accel.2 = a;
                } else {
                    self.accel.3 = -a;
                }
            }
            ClientCommand::SetO => {
                self.x = 0.0;
                self.y = 0.0;
                self.th = 0.0;
            }
            // PULSE, OPEN and everything else: nothing to do (the watchdog was fed above).
            _ => {}
        }
    }

    /// The handshake, as a P2OS robot keeps it: SYNC0, SYNC1, SYNC2 in order, each echoed (SYNC2 answered
    /// with name, class and subclass), then OPEN. A SYNC0 restarts the handshake from any step before
    /// the last; after SYNC2 the robot waits for OPEN and ignores a PULSE (the same bytes as SYNC0),
    /// while CLOSE returns it to waiting for SYNC0 (ARIA's recovery of a robot left synced). Anything
    /// else is ignored, never echoed.
    pub(super) fn obey_unopened(&mut self, now: Time, c: ClientCommand, out: &mut Vec<u8>) {
        match (self.sync_state, c.number()) {
            (0..=2, num::PULSE) => {
                Self::send(out, ClientCommand::Sync0.encode());
                self.sync_state = 1;
            }
            (1, num::OPEN) => {
                Self::send(out, ClientCommand::Sync1.encode());
                self.sync_state = 2;
            }
            (2, num::CLOSE) => {
                let mut data = [0u8; 128];
                let mut n = 0;
                for s in [&self.p.name, &self.p.class, &self.p.subclass] {
                    let b = s.as_bytes();
                    let b = b.get(..b.len().min(40)).unwrap_or(&[]);
                    if let Some(dst) = data.get_mut(n..n + b.len()) {
                        dst.copy_from_slice(b);
                    }
                    n += b.len() + 1;
                }
                if let Ok(f) = EncodedPacket::encode(num::CLOSE, data.get(..n).unwrap_or(&[])) {
                    Self::send(out, f);
                }
                self.sync_state = 3;
            }
            (3, num::OPEN) => {
                self.open = true;
                self.stats.opens += 1;
                self.sonar_on = true;
                self.motors = false;
                self.target_v = 0.0;
                self.target_w = 0.0;
                // Odometry starts again at (0, 0, 0) with every connection.
                self.x = 0.0;
                self.y = 0.0;
                self.th = 0.0;
                self.next_sip = now + Duration::from_millis(self.p.sip_period_ms);
                self.next_sonar = now + Duration::from_millis(self.p.sonar_period_ms);
                self.disc = [0, 8];
                tracing::info!("emulator: opened");
            }
            (3, num::CLOSE) => {
                tracing::debug!("emulator: CLOSE while synced: waiting for SYNC0 again");
                self.sync_state = 0;
            }
            (3, num::CONFIG) => self.send_config(out),
            _ => {
                self.stats.ignored_unopened += 1;
                tracing::debug!(
                    command = c.name(),
                    sync_state = self.sync_state,
                    "emulator: ignored before OPEN"
                );
            }
        }
    }

    /// Answers CONFIG with the robot's CONFIG packet (type 0x20), whatever its argument.
    pub(super) fn send_config(&mut self, out: &mut Vec<u8>) {
        let u = |x: f64| x.round().clamp(0.0, f64::from(u16::MAX)) as u16;
        let (a, d, ra, rd) = self.accel;
        let r = &self.p.robot;
        let config = ConfigPacket::p2dx(
            &self.p.name,
            &self.p.subclass,
            &self.p.name,
            u(self.p.watchdog_ms as f64),
            self.p.sip_period_ms.min(255) as u8,
            u(a),
            u(d),
            u(ra),
            u(rd),
            u(r.max_velocity_mm_s),
            u(r.max_rot_velocity_deg_s),
        );
        match config.encode(FIELD_COUNT) {
            Ok(f) => {
                Self::send(out, f);
                self.stats.configs_sent += 1;
            }
            Err(e) => tracing::warn!("emulator: cannot encode the CONFIG packet: {e}"),
        }
    }
}
