//! The emulated robot's time: the drives ramped toward their targets under the acceleration limits,
//! the watchdog, odometry integrated from the motion its environment reports, the two sonar arrays
//! firing in turn, and the SIP that carries it all.

use super::*;

fn ramp(current: f64, target: f64, accel: f64, decel: f64, dt: f64) -> f64 {
    let speeding_up = target.abs() > current.abs() && target * current >= 0.0;
    let rate = if speeding_up { accel } else { decel };
    let max = rate * dt;
    current + (target - current).clamp(-max, max)
}

impl<W: Environment> Emulator<W> {
    pub(super) fn advance(&mut self, now: Time, out: &mut Vec<u8>) {
        let step = Duration::from_millis(self.p.physics_step_ms.max(1));
        while self.t < now {
            let next = (self.t + step)
                .min(now)
                .min(self.next_sip)
                .min(self.next_sonar);
            let dt = next.saturating_since(self.t).as_secs_f64();
            self.integrate(dt);
            self.t = next;
            if self.open
                && !self.tripped
                && self.t.saturating_since(self.last_client)
                    > Duration::from_millis(self.p.watchdog_ms)
            {
                self.tripped = true;
                self.stats.watchdog_trips += 1;
                tracing::warn!("emulator: watchdog expired: drives stopped");
            }
            if self.t >= self.next_sonar {
                self.fire_sonar();
                self.next_sonar += Duration::from_millis(self.p.sonar_period_ms);
            }
            if self.t >= self.next_sip {
                self.send_sip(out);
                self.next_sip += Duration::from_millis(self.p.sip_period_ms);
            }
        }
    }

    pub(super) fn integrate(&mut self, dt: f64) {
        if dt <= 0.0 {
            return;
        }
        let (tv, tw) = if self.motors && !self.tripped {
            (self.target_v, self.target_w)
        } else {
            (0.0, 0.0)
        };
        let (a, d, ra, rd) = self.accel;
        let v0 = self.v;
        let w0 = self.w;
        self.v = ramp(self.v, tv, a, d, dt);
        self.w = ramp(self.w, tw, ra, rd, dt);
        let v = (v0 + self.v) / 2.0;
        let w = ((w0 + self.w) / 2.0).to_radians();
        self.world
            .step(v / 1000.0, paper_omega_from_ccw_rad_s(w), dt);
        let (v, w) = match self.world.actual_motion() {
            Some((v_m_s, omega_paper)) => (v_m_s * 1000.0, ccw_rad_s_from_paper_omega(omega_paper)),
            None => (v, w),
        };
        self.measured = (v, w.to_degrees());
        let mid = self.th + w * dt / 2.0;
        self.x += v * mid.cos() * dt;
        self.y += v * mid.sin() * dt;
        self.th += w * dt;
    }

    pub(super) fn fire_sonar(&mut self) {
        if !(self.open && self.sonar_on) {
            return;
        }
        let conv = self.p.robot.range_conv_factor;
        let max = self.p.robot.sonar_max_range_mm;
        for a in 0..2 {
            let i = self.disc[a];
            let mm = self
                .world
                .sonar_range(i)
                .filter(|r| r.is_finite() && *r >= 0.0);
            let mm = mm.unwrap_or(max).min(max);
            let raw = (mm / conv).round().clamp(0.0, f64::from(u16::MAX)) as u16;
            if let Some(slot) = self.pending.get_mut(i) {
                *slot = Some(raw);
            }
            self.stats.sonar_fired += 1;
            self.disc[a] = if a == 0 {
                (i + 1) % 8
            } else {
                8 + (i + 1 - 8) % 8
            };
        }
    }

    pub(super) fn send_sip(&mut self, out: &mut Vec<u8>) {
        if !self.open {
            return;
        }
        let r = &self.p.robot;
        let pos = |mm: f64| -> u16 {
            let units = (mm / r.dist_conv_factor).round() as i64;
            (units & i64::from(POS_MASK)) as u16
        };
        // The heading modulo a turn, in units of AngleConvFactor (4096 units ≈ one turn).
        let th_units = (crate::p2os::sip::wrap_pi(self.th) / r.angle_conv_factor).round() as i64;
        let th_raw = th_units.rem_euclid(i64::from(HEADING_UNITS)) as i16;
        // Wheel speeds giving v and ω: ω = (R − L)/2 × DiffConvFactor.
        let (mv, mw) = self.measured;
        let w_rad = mw.to_radians();
        let half_diff = w_rad / r.diff_conv_factor;
        let wheel = |mm_s: f64| (mm_s / r.vel_conv_factor).round().clamp(-32768.0, 32767.0) as i16;
        let moving = mv != 0.0 || mw != 0.0;
        let mut sip = Sip {
            kind: if moving { SIP_MOVING } else { SIP_STOPPED },
            x_raw: pos(self.x),
            y_raw: pos(self.y),
            th_raw,
            left_vel_raw: wheel(mv - half_diff),
            right_vel_raw: wheel(mv + half_diff),
            battery_dv: self.p.battery_dv,
            flags: u16::from(self.motors) | if self.sonar_on { 0b110 } else { 0 },
            ..Sip::default()
        };
        for (i, slot) in self.pending.iter_mut().enumerate() {
            if let Some(raw) = slot.take() {
                sip.sonar.push(SonarReading {
                    number: i as u8,
                    range_raw: raw,
                });
            }
        }
        if self.p.trailing_fields {
            sip.trailing.battery_decivolts = Some(u16::from(self.p.battery_dv));
            sip.trailing.charge_state = Some(0);
            sip.trailing.rot_vel_raw = Some((mw * 10.0).round().clamp(-32768.0, 32767.0) as i16);
            sip.trailing.fault_flags = Some(0);
        }
        if let Ok(f) = sip.encode() {
            Self::send(out, f);
            self.stats.sips += 1;
        }
    }
}
