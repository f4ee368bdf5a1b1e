//! The loop's side of drive and battery health: asking a drive for the telemetry it does not
//! send by itself, telling the health machine's events, and publishing the health sample.
//! Fixed-size copies only, like the rest of the cycle.

use drivers::{CanBus, Message, Wheel};
use ipc_types::{Cause, DriveHealth, HealthSample, Mode, Text};

use super::{ControlLoop, Sink};
use crate::health::{HealthDecision, Telemetry};

impl<B: CanBus> ControlLoop<B> {
    /// While arming or running, at most one RTR request per period: the drives' version once,
    /// then any telemetry message that has not come for one and a half telemetry periods (a
    /// drive set to send it cyclically never needs asking), each at most once per period of it.
    pub(super) fn request_telemetry(&mut self, now: u64, mode: Mode) {
        if !matches!(mode, Mode::Arming | Mode::Running) {
            return;
        }
        let wheels = [Wheel::Right, Wheel::Left];
        if !self.version_asked {
            self.version_asked = true;
            for wheel in wheels {
                let node = self.setup.nodes.node(wheel);
                self.send(Message::GetVersion { node });
            }
            return;
        }
        let period = self.setup.health.telemetry_period_ns;
        let slots = wheels.len() * Telemetry::ALL.len();
        for k in 0..slots {
            let slot = (self.request_cursor + k) % slots;
            let (i, kind) = (slot / Telemetry::ALL.len(), Telemetry::ALL[slot % 4]);
            let age = self.telemetry[i]
                .get(kind)
                .map_or(u64::MAX, |r| now.saturating_sub(r.at_ns));
            let asked = now.saturating_sub(self.requested_ns[i][kind as usize]);
            if age > period + period / 2 && asked >= period {
                self.requested_ns[i][kind as usize] = now;
                self.request_cursor = slot + 1;
                let node = self.setup.nodes.node(wheels[i]);
                self.send(kind.request(node));
                return;
            }
        }
    }

    /// The health machine's event of this period, and the refusal of a velocity command that
    /// came while tracking is stopped.
    pub(super) fn health_events(
        &mut self,
        now: u64,
        health: &HealthDecision,
        refused_velocity: bool,
        sink: &mut impl Sink,
    ) {
        let mode = self.safety.mode();
        if let Some((cause, detail)) = health.event {
            self.event(now, mode, mode, cause, detail, sink);
        }
        if refused_velocity {
            let cause = health.tracking_blocked.unwrap_or(Cause::LowBattery);
            let detail =
                Text::new("velocity command refused: tracking stopped until health recovers");
            self.event(now, mode, mode, cause, detail, sink);
        }
    }

    /// The health sample, every `health.publish_interval_ms`.
    pub(super) fn publish_health(&mut self, now: u64, sink: &mut impl Sink) {
        let every = self.setup.health.publish_every_ns;
        if self
            .health_published_ns
            .is_some_and(|at| now.saturating_sub(at) < every)
        {
            return;
        }
        self.health_published_ns = Some(now);
        let (battery_v, battery_current_a, soc) = self.health.battery();
        let (battery, thermal, derate) = self.health.levels();
        let drive = |i: usize| {
            let t = &self.telemetry[i];
            let pair = |kind| t.get(kind).map_or([0.0; 2], |r| r.values);
            let oldest = Telemetry::ALL
                .iter()
                .map(|&kind| {
                    t.get(kind).map_or(u32::MAX, |r| {
                        let ms = now.saturating_sub(r.at_ns) / 1_000_000;
                        u32::try_from(ms).unwrap_or(u32::MAX - 1)
                    })
                })
                .max()
                .unwrap_or(u32::MAX);
            let [bus_voltage_v, bus_current_a] = pair(Telemetry::Bus);
            let [fet_temp_c, motor_temp_c] = pair(Telemetry::Temperature);
            let [iq_setpoint_a, iq_measured_a] = pair(Telemetry::Iq);
            let [torque_target_nm, torque_estimate_nm] = pair(Telemetry::Torques);
            DriveHealth {
                bus_voltage_v,
                bus_current_a,
                fet_temp_c,
                motor_temp_c,
                iq_setpoint_a,
                iq_measured_a,
                torque_target_nm,
                torque_estimate_nm,
                torque_command_nm: t.torque_command_nm,
                derate: derate[i] as f32,
                oldest_ms: oldest,
                fw: t.fw.unwrap_or_default(),
            }
        };
        sink.health(&HealthSample {
            seq: self.health_seq,
            t_ns: now,
            drives: [drive(0), drive(1)],
            battery_v: battery_v as f32,
            battery_current_a: battery_current_a as f32,
            soc: soc as f32,
            battery_level: battery.code(),
            thermal_level: thermal[0].max(thermal[1]).code(),
            level: self.health.level().code(),
            reserved: [0],
        });
        self.health_seq += 1;
    }
}
